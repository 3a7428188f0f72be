"""Tabulate the CMU trials' facts the project needs: id, true capture rate, category.

Reads ``../shared/motions/cmu_bvh/cmu_index_with_fps.csv`` (every CMU trial with its description
and capture rate) and writes ``data/cmu_trials.csv`` (id as ``SS_TT``, fps, category). The
category comes from keywords of the description, first match wins (``CATEGORY_KEYWORDS``).
Descriptions themselves are not copied. Run it again if the index or the rules change:

    python scripts/make_cmu_table.py [--index PATH] [--out data/cmu_trials.csv]
"""
from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CATEGORY_KEYWORDS: list[tuple[str, tuple[str, ...]]] = [
    ("dance", ("dance", "salsa", "ballet", "waltz", "tango", "charleston", "pirouette", "arabesque")),
    ("cartwheel", ("cartwheel",)),
    ("handspring", ("handspring", "hand spring")),
    ("flip", ("flip", "summersault", "summersult", "somersault")),
    ("kick", ("kick",)),
    ("punch", ("punch", "box", "strike", "karate")),
    ("run", ("run", "jog", "sprint")),
    ("walk", ("walk", "stride", "march", "sneak", "tiptoe")),
    ("jump", ("jump", "hop", "leap", "bounce")),
    ("crawl", ("crawl",)),
    ("roll", ("roll",)),
    ("climb", ("climb", "ladder")),
    ("sit", ("sit", "chair", "stool")),
]


def categorize(description: str) -> str:
    text = description.lower()
    for category, words in CATEGORY_KEYWORDS:
        # a word start, or anywhere for "flip" (backflip, sideflip)
        if any(re.search(rf"\b{re.escape(w)}" if w != "flip" else "flip", text) for w in words):
            return category
    return "other"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--index", type=Path,
                        default=ROOT.parent / "shared" / "motions" / "cmu_bvh" / "cmu_index_with_fps.csv")
    parser.add_argument("--out", type=Path, default=ROOT / "data" / "cmu_trials.csv")
    args = parser.parse_args()
    rows = []
    with open(args.index, newline="", encoding="utf-8", errors="replace") as fh:
        for row in csv.DictReader(fh):
            try:
                trial = f"{int(row['Subject']):02d}_{int(row['Trial #']):02d}"
                fps = int(float(row["framerate"]))
            except (KeyError, ValueError):
                continue
            rows.append((trial, fps, categorize(row.get("Motion Description", ""))))
    with open(args.out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "fps", "category"])
        w.writerows(sorted(set(rows)))
    print(f"wrote {len(rows)} trials to {args.out}")


if __name__ == "__main__":
    main()
