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
import csv
import json
import statistics
import sys
from pathlib import Path


def clip_of(folder: Path) -> str:
    """The (single) target clip a search or design-for folder was run on."""
    doc = json.loads((folder / "result.json").read_text())
    clips = (doc.get("search") or doc.get("design_for"))["clips"]
    if len(clips) != 1:
        raise ValueError(f"{folder}: {len(clips)} target clips; one per folder expected")
    return clips[0]


def search_first_success(folder: Path) -> tuple[int, bool]:
    """(control steps at the first design that succeeds on every target, found) from
    ``history.csv``; (the steps spent, False) when none does."""
    with open(folder / "history.csv") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        if float(r["success_rate"]) >= 1.0:
            return int(r["steps"]), True
    return (int(rows[-1]["steps"]) if rows else 0), False


def design_for_first_success(folder: Path) -> tuple[int, bool, int]:
    """(steps to the first succeeding design, found, steps of all K) of a design-for folder;
    a design costs the target's frames - 1 steps (read off its result store)."""
    clip = clip_of(folder)
    cost = None
    with open(folder / "evaluations.jsonl") as fh:
        for line in fh:
            row = json.loads(line)
            if row["clip"] == clip:
                cost = int(row["steps"])
                break
    if cost is None:
        raise ValueError(f"{folder}: no evaluation of {clip} in evaluations.jsonl")
    with open(folder / "designs.csv") as fh:
        rows = list(csv.DictReader(fh))
    ran = 0                                   # infeasible designs are not simulated: free
    for r in rows:
        if r["error"]:
            continue
        ran += 1
        if float(r["success_rate"]) >= 1.0:
            return ran * cost, True, sum(1 for q in rows if not q["error"]) * cost
    return ran * cost, False, ran * cost


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cold", nargs="+", type=Path, required=True)
    p.add_argument("--warm", nargs="+", type=Path, required=True)
    p.add_argument("--design-for", nargs="+", type=Path, required=True, dest="design_for")
    args = p.parse_args(argv)
    cold = {clip_of(f): f for f in args.cold}
    warm = {clip_of(f): f for f in args.warm}
    dfor = {clip_of(f): f for f in args.design_for}
    print("| clip | cold: steps to first success | design-for: first success | warm (design-for + search) | warm / cold |")
    print("|---|---|---|---|---|")
    ratios = []
    for clip in sorted(cold):
        if clip not in dfor:
            print(f"skipping {clip}: no design-for folder", file=sys.stderr)
            continue
        c, c_ok = search_first_success(cold[clip])
        d, d_ok, d_all = design_for_first_success(dfor[clip])
        if d_ok:
            w, w_ok = d, True
        elif clip in warm:
            s, w_ok = search_first_success(warm[clip])
            w = d_all + s
        else:
            w, w_ok = d_all, False
        ratio = w / c if c_ok and w_ok else None
        if ratio is not None:
            ratios.append(ratio)
        print(f"| {clip} | {c}{'' if c_ok else ' (none)'} | {'yes' if d_ok else 'no'} | "
              f"{w}{'' if w_ok else ' (none)'} | {'-' if ratio is None else f'{ratio:.2f}'} |")
    if ratios:
        print(f"\nmedian warm / cold over {len(ratios)} clips both reach: "
              f"{statistics.median(ratios):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
