"""The paper's Table 1 and Table 3 analogues from finished ``evo-design search`` folders.

Each folder's ``result.json`` holds the base and the found body on the target clips and on the
general test split. Table 1: success and MPJPE on the targets, before -> after, and the MPJPE
drop (and the found MPJPE scaled to the base body's height, since a smaller body's errors
shrink with it); Table 3: the found body's success on the test split as a fraction of the base body's
(the issue's bar: >= 90%). The found body's height and mass are measured on its MuJoCo model.

    python scripts/design_tables.py out/search_* [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodies import Design, build_humanoid  # noqa: E402
from controller.sim.env import base_height  # noqa: E402
from evo_design.report import search_checks  # noqa: E402


def row(folder: Path) -> dict:
    """One search folder as a table row (raises ValueError naming the file when it is not one)."""
    path = folder / "result.json"
    try:
        doc = json.loads(path.read_text())
        base, best, search = doc["base"], doc["best"], doc["search"]
    except (OSError, json.JSONDecodeError, KeyError) as err:
        raise ValueError(f"{path}: not a finished search's result ({err})") from None
    body = build_humanoid(Design(doc["best_design"]))
    b, f = base["target"], best["target"]
    checks = search_checks({"base": base, "best": best})
    bt, ft = base["test_split"]["success_rate"], best["test_split"]["success_rate"]
    return {"folder": str(folder), "method": search["method"], "clips": search["clips"],
            "budget": search["budget"], "steps": search["steps"], "seconds": search["search_seconds"],
            "base_success": b["success_rate"], "best_success": f["success_rate"],
            "base_mpjpe": b["mpjpe"], "best_mpjpe": f["mpjpe"], "mpjpe_drop": checks["mpjpe_drop"],
            "base_return": b["return"], "best_return": f["return"],   # the targets' imitation return
            "objective": search.get("objective", "episode"),
            "base_objective": search["base_objective"], "best_objective": search["best_objective"],
            "test_base_success": bt, "test_best_success": ft,
            "test_kept": checks["test_kept"], "warnings": checks["warnings"],
            "height_m": body.height_m, "mass_kg": body.mass_kg,
            "best_mpjpe_base_scale": f["mpjpe"] * base_height() / body.height_m}


def markdown(rows: list[dict]) -> str:
    out = ["| target | method | success base -> found | MPJPE base -> found (mm) | MPJPE drop | "
           "found MPJPE at base height | return base -> found | test split success base -> found "
           "(kept) | found body | steps | s |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        clips = r["clips"]
        target = clips[0] if len(clips) == 1 else f"{len(clips)} clips ({', '.join(clips[:2])} ...)"
        method = r["method"] + (f" ({r['objective']})" if r["objective"] != "episode" else "")
        out.append(f"| {target} | {method} | {r['base_success']:.0%} -> {r['best_success']:.0%} | "
                   f"{r['base_mpjpe']:.1f} -> {r['best_mpjpe']:.1f} | {r['mpjpe_drop']:.0%} | "
                   f"{r['best_mpjpe_base_scale']:.1f} | "
                   f"{r['base_return']:.1f} -> {r['best_return']:.1f} | "
                   f"{r['test_base_success']:.0%} -> {r['test_best_success']:.0%} "
                   f"({r['test_kept']:.0%}) | {r['height_m']:.2f} m, {r['mass_kg']:.1f} kg | "
                   f"{r['steps']} | {r['seconds']:.0f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path, help="evo-design search --out folders")
    p.add_argument("--json", action="store_true", help="also print the rows as one JSON line")
    args = p.parse_args(argv)
    rows, bad = [], 0
    for folder in args.folders:
        try:
            rows.append(row(folder))
        except ValueError as err:
            print(f"skipping: {err}", file=sys.stderr)
            bad += 1
    print(markdown(rows))
    if args.json:
        print(json.dumps(rows))
    return 1 if bad and not rows else 0


if __name__ == "__main__":
    raise SystemExit(main())
