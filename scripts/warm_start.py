"""Warm start against cold start: control steps to a search's first succeeding design.

For each clip, a cold search folder (``evo-design search``, from the base body) and a warm one
(``search --init DESIGN_FOR_DIR``, the same method and seed) with the ``design-for`` folder it
started from. The warm figure charges the design-for folder's K evaluations too (each costs
the clip's frames - 1 steps): a design-for design that already succeeds is reached after the
evaluations before it; else the warm search's first success comes after all K. Prints the
per-clip table and the median ratio warm / cold over the clips both reach (the issue's bar:
<= 1/3). A search that never succeeds counts its whole budget and is marked.

    python scripts/warm_start.py --cold out/cold_* --warm out/warm_* --design-for out/df_*
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from evo_design.amortised.folders import read_design_for, read_search  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cold", nargs="+", type=Path, required=True)
    p.add_argument("--warm", nargs="*", type=Path, default=[],
                   help="warm searches (none needed for a clip whose design-for already succeeds)")
    p.add_argument("--design-for", nargs="+", type=Path, required=True, dest="design_for")
    args = p.parse_args(argv)
    try:
        cold = {a.clip: a for a in map(read_search, args.cold)}
        warm = {a.clip: a for a in map(read_search, args.warm)}
        dfor = {a.clip: a for a in map(read_design_for, args.design_for)}
    except (OSError, ValueError, KeyError) as err:
        print(f"warm_start: {err}", file=sys.stderr)
        return 2
    print("| clip | cold: steps to first success | design-for: first success (of K) | "
          "warm (design-for + search) | warm / cold |")
    print("|---|---|---|---|---|")
    ratios = []
    for clip in sorted(cold):
        if clip not in dfor:
            print(f"skipping {clip}: no design-for folder", file=sys.stderr)
            continue
        c = cold[clip].first_success_steps
        d = dfor[clip]
        if d.first_success_steps is not None:
            w = d.first_success_steps
        elif clip in warm and warm[clip].first_success_steps is not None:
            w = d.steps + warm[clip].first_success_steps
        else:
            w = None
        spent_w = d.steps + (warm[clip].steps if clip in warm else 0)
        ratio = w / c if c is not None and w is not None else None
        if ratio is not None:
            ratios.append(ratio)
        found = "-" if d.first_success_steps is None else f"{d.first_success_steps} steps"
        print(f"| {clip} | {cold[clip].steps if c is None else c}{' (none)' if c is None else ''} "
              f"| {found} ({d.succeeding} of {d.samples}) | "
              f"{spent_w if w is None else w}{' (none)' if w is None else ''} | "
              f"{'-' if ratio is None else f'{ratio:.2f}'} |")
    if ratios:
        print(f"\nmedian warm / cold over {len(ratios)} clips both reach: "
              f"{statistics.median(ratios):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
