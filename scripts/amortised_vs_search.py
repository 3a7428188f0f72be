"""One amortised design model for all test clips against one CMA-ES search per clip, at equal
total control steps: the comparison users run between the two kinds of answer.

The model's cost is every control step its training simulated (``info["steps"]`` of the model
file) plus the K evaluations of each ``design-for`` folder; the searches' cost is the sum of
their control steps. Give each clip a search whose budget is the model's training steps over
the number of clips (``--budget`` of ``evo-design search``) and a ``design-for`` folder; this
prints, per clip, success and MPJPE of the design-for answer and of the search's best, the
totals, and writes a plot: the fraction of the clips succeeding against the total control
steps spent, for the searches (each search's best-so-far, all of them spending alike) and for
the model (one point: training + design-for).

    python scripts/amortised_vs_search.py --model data/design_model/model.pt \
        --design-for out/df_* --search out/cma_* --plot out/amortised_vs_search.png
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _clip(doc: dict) -> str:
    clips = (doc.get("search") or doc.get("design_for"))["clips"]
    if len(clips) != 1:
        raise ValueError(f"{len(clips)} target clips; one per folder expected")
    return clips[0]


def design_for_row(folder: Path) -> dict:
    doc = json.loads((folder / "result.json").read_text())
    with open(folder / "designs.csv") as fh:
        ran = [r for r in csv.DictReader(fh) if not r["error"]]
    best = doc["best"]["target"]
    frames = _frames(folder, _clip(doc))
    return {"clip": _clip(doc), "success": best["success_rate"], "mpjpe": best["mpjpe"],
            "base_success": doc["base"]["target"]["success_rate"],
            "base_mpjpe": doc["base"]["target"]["mpjpe"], "steps": len(ran) * frames}


def _frames(folder: Path, clip: str) -> int:
    """A design's cost on ``clip`` (frames - 1), read off the folder's result store."""
    with open(folder / "evaluations.jsonl") as fh:
        for line in fh:
            row = json.loads(line)
            if row["clip"] == clip:
                return int(row["steps"])
    raise ValueError(f"{folder}: no evaluation of {clip}")


def search_row(folder: Path) -> dict:
    doc = json.loads((folder / "result.json").read_text())
    with open(folder / "history.csv") as fh:
        history = [(int(r["steps"]), float(r["success_rate"]) >= 1.0) for r in csv.DictReader(fh)]
    best = doc["best"]["target"]
    return {"clip": _clip(doc), "success": best["success_rate"], "mpjpe": best["mpjpe"],
            "steps": doc["search"]["steps"], "history": history}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, required=True)
    p.add_argument("--design-for", nargs="+", type=Path, required=True, dest="design_for")
    p.add_argument("--search", nargs="+", type=Path, required=True)
    p.add_argument("--plot", type=Path, default=None)
    args = p.parse_args(argv)
    from evo_design.amortised.model import load_model
    _, info = load_model(args.model)
    train_steps = int(info.get("steps", 0))
    dfor = {r["clip"]: r for r in map(design_for_row, args.design_for)}
    cma = {r["clip"]: r for r in map(search_row, args.search)}
    clips = sorted(set(dfor) & set(cma))
    missing = sorted(set(dfor) ^ set(cma))
    if missing:
        print(f"left out (only one side): {', '.join(missing)}", file=sys.stderr)
    print("| clip | base: success, MPJPE | design-for: success, MPJPE | CMA-ES: success, MPJPE (budget) |")
    print("|---|---|---|---|")
    for c in clips:
        d, s = dfor[c], cma[c]
        print(f"| {c} | {d['base_success']:.0%}, {d['base_mpjpe']:.1f} | {d['success']:.0%}, "
              f"{d['mpjpe']:.1f} | {s['success']:.0%}, {s['mpjpe']:.1f} ({s['steps']}) |")
    n = len(clips)
    model_steps = train_steps + sum(dfor[c]["steps"] for c in clips)
    search_steps = sum(cma[c]["steps"] for c in clips)
    ok_model = sum(dfor[c]["success"] >= 1.0 for c in clips)
    ok_search = sum(cma[c]["success"] >= 1.0 for c in clips)
    print(f"\n{n} clips: design model {ok_model}/{n} succeed for {model_steps} control steps "
          f"({train_steps} of training); CMA-ES {ok_search}/{n} for {search_steps}")
    if args.plot and n:
        from evo_design.plots import save_curves
        per = max(max(h[-1][0] for h in (cma[c]["history"] for c in clips)), 1)
        xs = np.array([per * k / 100 for k in range(0, 101)])   # 0: nothing spent, nothing found
        ys = np.array([sum(any(ok for st, ok in cma[c]["history"] if 0 < st <= x) for c in clips) / n
                       for x in xs])
        save_curves(args.plot, [("CMA-ES, one search per clip", xs * n, ys),
                                ("design model: training + design-for", np.array([model_steps]),
                                 np.array([ok_model / n]))],
                    title=f"{n} clips: one design model against one search per clip",
                    xlabel="total control steps", ylabel="fraction of the clips succeeding")
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
