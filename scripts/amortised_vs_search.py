"""One amortised design model for all test clips against one CMA-ES search per clip, at equal
total control steps: the comparison users run between the two kinds of answer.

The model's cost is every control step its training simulated (``info["steps"]`` of the model
file) plus the K evaluations of each ``design-for`` folder; the searches' cost is the sum of
their control steps. Give each clip a search whose budget is the model's training steps over
the number of clips (``--budget`` of ``evo-design search``) and a ``design-for`` folder; this
prints, per clip, success and MPJPE of the design-for answer and of the search's best, the
totals, and writes a plot: the fraction of the clips succeeding against the total control
steps spent, for the searches (each search's best-so-far, all of them spending alike) and for
the model (one point: training + design-for); and beside it (``PLOT_mpjpe.png``) the mean MPJPE
of the answers the same way (a search's best-so-far by its own score).

    python scripts/amortised_vs_search.py --model data/design_model/model.pt \
        --design-for out/df_* --search out/cma_* --plot out/amortised_vs_search.png
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from evo_design.amortised.folders import read_design_for, read_search  # noqa: E402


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
    try:
        dfor = {a.clip: a for a in map(read_design_for, args.design_for)}
        cma = {a.clip: a for a in map(read_search, args.search)}
    except (OSError, ValueError, KeyError) as err:
        print(f"amortised_vs_search: {err}", file=sys.stderr)
        return 2
    clips = sorted(set(dfor) & set(cma))
    missing = sorted(set(dfor) ^ set(cma))
    if missing:
        print(f"left out (only one side): {', '.join(missing)}", file=sys.stderr)
    print("| clip | base: success, MPJPE | design-for: success, MPJPE | CMA-ES: success, MPJPE (budget) |")
    print("|---|---|---|---|")
    for c in clips:
        d, s = dfor[c], cma[c]
        print(f"| {c} | {d.base_success:.0%}, {d.base_mpjpe:.1f} | {d.success:.0%}, "
              f"{d.mpjpe:.1f} | {s.success:.0%}, {s.mpjpe:.1f} ({s.steps}) |")
    n = len(clips)
    model_steps = train_steps + sum(dfor[c].steps for c in clips)
    search_steps = sum(cma[c].steps for c in clips)
    ok_model = sum(dfor[c].success >= 1.0 for c in clips)
    ok_search = sum(cma[c].success >= 1.0 for c in clips)
    mean = lambda xs: float(np.mean(xs)) if xs else float("nan")
    print(f"\n{n} clips: design model {ok_model}/{n} succeed for {model_steps} control steps "
          f"({train_steps} of training); CMA-ES {ok_search}/{n} for {search_steps}")
    print(f"mean MPJPE (mm): base {mean([dfor[c].base_mpjpe for c in clips]):.1f}, design model "
          f"{mean([dfor[c].mpjpe for c in clips]):.1f}, CMA-ES {mean([cma[c].mpjpe for c in clips]):.1f}")
    if args.plot and n:
        from evo_design.plots import save_curves
        per = max(max(h[-1][0] for h in (cma[c].history for c in clips)), 1)
        xs = np.array([per * k / 100 for k in range(0, 101)])   # 0: nothing spent, nothing found
        ys = np.array([sum(any(ok for st, ok in cma[c].history if 0 < st <= x) for c in clips) / n
                       for x in xs])
        save_curves(args.plot, [("CMA-ES, one search per clip", xs * n, ys),
                                ("design model: training + design-for", np.array([model_steps]),
                                 np.array([ok_model / n]))],
                    title=f"{n} clips: one design model against one search per clip",
                    xlabel="total control steps", ylabel="fraction of the clips succeeding")
        print(f"wrote {args.plot}")
        # the same spending, judged by tracking: each search's best-so-far MPJPE, clips averaged
        # (a clip counts from its first scored design on)
        first = max(c_[0][0] for c_ in (cma[c].best_mpjpe for c in clips) if c_)
        xs_m = xs[xs >= first]
        ys_m = np.array([mean([next(m for st, m in reversed(cma[c].best_mpjpe) if st <= x)
                               for c in clips if cma[c].best_mpjpe]) for x in xs_m])
        mpjpe_plot = args.plot.with_name(args.plot.stem + "_mpjpe" + args.plot.suffix)
        save_curves(mpjpe_plot, [("CMA-ES, one search per clip", xs_m * n, ys_m),
                                 ("design model: training + design-for", np.array([model_steps]),
                                  np.array([mean([dfor[c].mpjpe for c in clips])]))],
                    title=f"{n} clips: mean MPJPE of the answers against the total steps spent",
                    xlabel="total control steps", ylabel="mean MPJPE (mm), best so far")
        print(f"wrote {mpjpe_plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
