"""``evo-design evaluate`` (a CSV of designs scored on clips) and ``evo-design categories``
(the categories of the library a search looks clips up in)."""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from bodies import DesignError
from evo_design import targets as clip_choice
from evo_design.cli.errors import OptionError
from evo_design.cli.search_cmd import evaluator_config
from evo_design.report import METRICS, finite

PAIR_COLUMNS = ("line", "clip", "category", "frames", "success", "mpjpe", "mpjpe_g", "accel",
                "resets", "first_failure", "ret", "episode_return", "diverged", "error")
"""The columns of ``evaluate --out``: one row per (design, clip) pair."""


def cmd_evaluate(args: argparse.Namespace) -> int:
    from bodies import read_designs_csv
    from evo_design.evaluator import Evaluator, summarize_pairs

    rows = list(read_designs_csv(args.designs))          # a bad header raises, naming the file
    if not rows:
        raise DesignError(f"{args.designs}: no design rows")
    with Evaluator(evaluator_config(args)) as ev:
        info = ev.controller_info
        if args.clips:
            clips = clip_choice.clip_specs(args.clips, clip_choice.lazy_library(info, args.library))
        else:
            clips = clip_choice.test_split(info, None)
        if not clips:
            raise OptionError("no clips to evaluate on (the checkpoint records no test split: "
                              "give --clips)")
        good = [r for r in rows if r.design is not None]
        grid = ev.evaluate([r.design for r in good], clips)
    results = dict(zip((r.line for r in good), grid))
    table, summary_rows = [], []
    for r in rows:
        if r.design is None:
            print(f"line {r.line}: error: {r.error}", file=sys.stderr)
            table.append({"line": r.line, "error": r.error})
            summary_rows.append({"line": r.line, "error": r.error})
            continue
        pairs = results[r.line]
        s = summarize_pairs(pairs)
        summary_rows.append({"line": r.line, **{k: s[k] for k in METRICS + ("return",)},
                             "errors": s["errors"] + s["diverged"]})
        for p in pairs:
            table.append({"line": r.line, **{k: getattr(p, k) for k in PAIR_COLUMNS[1:]}})
    print(f"{'line':>5s} {'success':>8s} {'mpjpe':>7s} {'mpjpe_g':>8s} {'accel':>6s} {'return':>8s}")
    for s in summary_rows:
        if "error" in s:
            print(f"{s['line']:5d}  error: {s['error']}")
        else:
            print(f"{s['line']:5d} {s['success_rate']:8.3f} {s['mpjpe']:7.1f} {s['mpjpe_g']:8.1f} "
                  f"{s['accel']:6.1f} {s['return']:8.2f}" + (f"  ({s['errors']} failed pairs)"
                                                             if s["errors"] else ""))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=PAIR_COLUMNS)
            w.writeheader()
            for row in table:
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
        print(f"wrote {args.out}", file=sys.stderr)
    print(json.dumps(finite({"designs": len(rows), "bad_rows": len(rows) - len(good),
                             "clips": [c.name for c in clips], "pairs": len(good) * len(clips),
                             "out": args.out, "rows": summary_rows})))
    return 0


def cmd_categories(args: argparse.Namespace) -> int:
    from controller.checkpoint import Controller
    info = Controller.load(args.checkpoint).info if args.library is None else {}
    library = clip_choice.search_library(info, args.library)
    cats = {}
    for name, members in library.categories().items():
        members = [n for n in members if args.mirrored or not library[n].mirrored]
        if members:
            cats[name] = members
    for name, members in cats.items():
        shown = ", ".join(members[:8]) + (f" ... (+{len(members) - 8})" if len(members) > 8 else "")
        print(f"{name:12s} {len(members):4d}  {shown}")
    print(json.dumps(cats))
    return 0
