"""``evo-design compare``: the PPO design policy against CMA-ES on the same targets and budget,
seeds 0..K-1 each, every run a resumable search folder."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from evo_design import targets as clip_choice
from evo_design.errors import OptionError
from evo_design.cli.search_cmd import (choose_targets, evaluator_config, make_parsimonious,
                                       method_config, run_search, start_over, state_path,
                                       write_updates)
from evo_design.report import finite, write_json


def cmd_compare(args: argparse.Namespace) -> int:
    from evo_design import compare
    from evo_design.evaluator import Evaluator, ResultStore
    from evo_design.plots import save_bands

    if args.seeds < 1:
        raise OptionError(f"--seeds must be >= 1, got {args.seeds}")
    if args.budget < 1:
        raise OptionError(f"--budget must be >= 1 control step, got {args.budget}")
    out = Path(args.out)
    start_over(out, args.rescore)
    resume = args.resume and not args.rescore
    runs = [(method, seed) for seed in range(args.seeds) for method in compare.COMPARED]
    folders = {run: out / f"{run[0]}_seed{run[1]}" for run in runs}
    states = {run: state_path(folders[run], run[0], resume, quiet=True) for run in runs}
    configs = {run: method_config(args, *run) for run in runs}        # bad settings fail here
    t0 = time.perf_counter()
    ev_config = evaluator_config(args)
    with Evaluator(ev_config) as ev:
        targets = choose_targets(args, ev.controller_info)
        keep = clip_choice.keep_clips(ev.controller_info, keep_weight=args.keep_weight,
                                      count=args.keep_clips, targets=targets,
                                      include_scene=args.include_scene)
    print(f"comparing {', '.join(compare.COMPARED)} on {len(targets)} clip(s): "
          f"{', '.join(c.name for c in targets[:6])}{' ...' if len(targets) > 6 else ''}; "
          f"{args.seeds} seed(s), budget {args.budget} control steps each", file=sys.stderr)
    rows, curves = [], {m: [] for m in compare.COMPARED}
    for run in runs:
        method, seed = run
        folder = folders[run]
        folder.mkdir(parents=True, exist_ok=True)
        with Evaluator(ev_config, store=ResultStore(folder / "evaluations.jsonl")) as ev:
            result = run_search(method, targets, configs[run], evaluator=ev,
                                state_path=states[run], resume=resume,
                                history_csv=folder / "history.csv",
                                progress=not args.no_progress, desc=f"{method} seed {seed}",
                                keep=keep)
            parsimony = make_parsimonious(args, result, configs[run], targets, evaluator=ev,
                                          keep=keep, label=f"{method} seed {seed}: ")
        result.best.save(folder / "best_design.json")
        write_updates(folder, result)
        row = {**compare.run_row(method, seed, result), "parsimony": parsimony}
        write_json(folder / "run.json", row)
        rows.append(row)
        curves[method].append(result.best_curve())
        print(f"{method} seed {seed}: return {result.base_objective:.2f} (base) -> "
              f"{result.best_objective:.2f}, {result.seconds:.0f} s", file=sys.stderr)
    summary = compare.summarize_runs(rows)
    text = compare.table(summary)
    base = rows[0]["base_return"]
    names = ", ".join(c.name for c in targets[:3]) + (" ..." if len(targets) > 3 else "")
    footer = (f"{names}: base design return {base:.2f}; budget {args.budget} control steps per "
              f"run; mean ± std over seeds 0..{args.seeds - 1}")
    document = {"clips": [c.name for c in targets], "budget": args.budget, "seeds": args.seeds,
                "objective": args.objective, "symmetric": args.symmetric,
                "fixed": dict(configs[runs[0]].fixed),
                "constraints": [list(c) for c in configs[runs[0]].constraints],
                "preset": args.preset,
                "keep_clips": [c.name for c in keep], "keep_weight": args.keep_weight,
                "checkpoint": str(args.checkpoint), "base_return": base, "summary": summary,
                "runs": rows, "seconds": time.perf_counter() - t0}
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "compare.json", document)
    per_seed = ["", "| method | seed | best return | success | MPJPE (mm) | wall-clock (s) | "
                    "evaluations |", "|---|---|---|---|---|---|---|"]
    per_seed += [f"| {r['method']} | {r['seed']} | {r['best_return']:.2f} | "
                 f"{r['success_rate']:.3f} | {r['mpjpe']:.1f} | {r['seconds']:.0f} | "
                 f"{r['evaluations']} |" for r in rows]
    (out / "compare.md").write_text(f"# PPO vs CMA-ES: {names}\n\n{compare.table(summary, markdown=True)}"
                                    f"\n\n{footer}\n" + "\n".join(per_seed) + "\n")
    bands = [(f"{m}: mean, min-max over {len(curves[m])} seed(s)", *b[1:])
             for m, b in zip(curves, compare.curve_bands(curves))]
    save_bands(out / "compare.png", bands, title=f"PPO vs CMA-ES: {names}")
    print(text)
    print(footer)
    print(json.dumps(finite({"out": str(out), "compare": str(out / "compare.json"),
                             "plot": str(out / "compare.png"), "summary": summary,
                             "seconds": document["seconds"]})))
    return 0
