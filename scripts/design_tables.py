"""The paper's Table 1 and Table 3 analogues from finished ``evo-design search`` folders.

Each folder's ``result.json`` holds the base and the found body on the target clips and on the
general test split. Table 1: the paper's four metrics on the targets, before -> after (success,
MPJPE, MPJPE-g in mm, acceleration error in mm/frame^2; mean-distance success rule), the MPJPE
drop, MPJPE in each body's own height (percent: a smaller body's errors shrink with it, so this
is the like-for-like figure; "at base height" is the same in millimetres of the base body), the
return; for the PPO design policy also its own final mean design (the D Algorithm 1 returns)
beside the best sample, read from the folder's ``evaluations.jsonl`` (the search scores it after
every update; "-" when the budget ended before its last one was scored). Table 3: the found
body's success on the test split as a fraction of the base body's (the issue's bar: >= 90%).
The bodies' height and mass are measured on their MuJoCo models.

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
from evo_design.evaluator import PairResult, design_key, summarize_pairs  # noqa: E402
from evo_design.report import search_checks  # noqa: E402


def mean_design_scores(folder: Path, doc: dict) -> dict | None:
    """The PPO design policy's final mean design on the targets (``summarize_pairs``), from
    the folder's result store; None for other methods or when it was not scored."""
    mean = doc.get("policy_mean_design")
    store = folder / "evaluations.jsonl"
    if not mean or not store.exists():
        return None
    key, clips = design_key(Design(mean)), doc["search"]["clips"]
    found = {}
    with open(store) as fh:
        for line in fh:
            row = json.loads(line)
            if row.get("design") == key:
                found[row["clip"]] = PairResult.from_row(row)
    if not all(c in found for c in clips):
        return None
    return summarize_pairs([found[c] for c in clips], objective=doc["search"].get("objective", "episode"))


def row(folder: Path) -> dict:
    """One search folder as a table row (raises ValueError naming the file when it is not one)."""
    path = folder / "result.json"
    try:
        doc = json.loads(path.read_text())
        base, best, search = doc["base"], doc["best"], doc["search"]
    except (OSError, json.JSONDecodeError, KeyError) as err:
        raise ValueError(f"{path}: not a finished search's result ({err})") from None
    body = build_humanoid(Design(doc["best_design"]))
    base_h = base_height()
    b, f = base["target"], best["target"]
    mean = mean_design_scores(folder, doc)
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
            "best_mpjpe_base_scale": f["mpjpe"] * base_h / body.height_m,
            "base_mpjpe_g": b["mpjpe_g"], "best_mpjpe_g": f["mpjpe_g"],
            "base_accel": b["accel"], "best_accel": f["accel"],
            "base_mpjpe_pct_height": b["mpjpe"] / (10 * base_h),     # mm over (m x 1000) x 100
            "best_mpjpe_pct_height": f["mpjpe"] / (10 * body.height_m),
            "test_base_mpjpe": base["test_split"]["mpjpe"], "test_best_mpjpe": best["test_split"]["mpjpe"],
            "policy_mean": None if mean is None else {
                k: mean[k] for k in ("success_rate", "mpjpe", "mpjpe_g", "accel", "return")}}


def _num(v, fmt: str) -> str:
    return "-" if v is None or v != v else format(v, fmt)


def markdown(rows: list[dict]) -> str:
    """Table 1 (the targets) and Table 3 (the test split), one row per search folder."""
    out = ["| target | method | success base -> found | MPJPE base -> found (mm) | MPJPE drop | "
           "MPJPE, % of own height | found MPJPE at base height | MPJPE-g (mm) | accel (mm/frame^2) | "
           "return base -> found | PPO mean design: success, MPJPE | found body | steps | s |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        clips = r["clips"]
        target = clips[0] if len(clips) == 1 else f"{len(clips)} clips ({', '.join(clips[:2])} ...)"
        method = r["method"] + (f" ({r['objective']})" if r["objective"] != "episode" else "")
        pm = r["policy_mean"]
        mean = ("" if r["method"] != "ppo" else "-" if pm is None else
                f"{pm['success_rate']:.0%}, {_num(pm['mpjpe'], '.1f')}")
        out.append(f"| {target} | {method} | {r['base_success']:.0%} -> {r['best_success']:.0%} | "
                   f"{r['base_mpjpe']:.1f} -> {r['best_mpjpe']:.1f} | {r['mpjpe_drop']:.0%} | "
                   f"{r['base_mpjpe_pct_height']:.2f} -> {r['best_mpjpe_pct_height']:.2f} | "
                   f"{r['best_mpjpe_base_scale']:.1f} | "
                   f"{_num(r['base_mpjpe_g'], '.1f')} -> {_num(r['best_mpjpe_g'], '.1f')} | "
                   f"{_num(r['base_accel'], '.1f')} -> {_num(r['best_accel'], '.1f')} | "
                   f"{r['base_return']:.1f} -> {r['best_return']:.1f} | {mean} | "
                   f"{r['height_m']:.2f} m, {r['mass_kg']:.1f} kg | {r['steps']} | {r['seconds']:.0f} |")
    out += ["", "| target | method | test split success base -> found (kept) | test split MPJPE base -> found (mm) |",
            "|---|---|---|---|"]
    for r in rows:
        clips = r["clips"]
        target = clips[0] if len(clips) == 1 else f"{len(clips)} clips ({', '.join(clips[:2])} ...)"
        out.append(f"| {target} | {r['method']} | {r['test_base_success']:.0%} -> "
                   f"{r['test_best_success']:.0%} ({r['test_kept']:.0%}) | "
                   f"{_num(r['test_base_mpjpe'], '.1f')} -> {_num(r['test_best_mpjpe'], '.1f')} |")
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
