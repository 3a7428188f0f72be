"""The design model's zero-shot table: ``design-for`` answers on clips, base body against the
best of the K designs, and the issue's two bars over the clips the model never trained on.

Each folder is one ``evo-design design-for --clip NAME`` answer. Per clip: the base body's and
the best design's success and MPJPE (mm; the mean-distance rule), how many of the K designs
succeed and the control steps to the first that does (K's order: the components' means first),
the best body's height and mass, and whether the model trained on the clip (``seen``, from the
folder's ``result.json``). The bars count unseen clips only:

- of the clips the base body fails, the fraction the best design turns into successes
  (issue 26: at least half);
- over the clips the base body passes, the best designs' summed success as a fraction of the
  base body's (issue 26: at least 95% kept).

    python scripts/zero_shot.py runs/df_* [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from evo_design.amortised.folders import DesignForAnswer, read_design_for  # noqa: E402


def bars(answers: list[DesignForAnswer]) -> dict:
    """The two zero-shot figures over the unseen clips (None where a group is empty)."""
    unseen = [a for a in answers if a.seen is not True]
    failed = [a for a in unseen if a.base_success < 1.0]
    passed = [a for a in unseen if a.base_success >= 1.0]
    turned = sum(a.success >= 1.0 for a in failed)
    base_sum = sum(a.base_success for a in passed)
    return {"unseen": len(unseen), "seen": len(answers) - len(unseen),
            "base_failed": len(failed), "turned": turned,
            "turned_fraction": turned / len(failed) if failed else None,
            "base_passed": len(passed),
            "kept_fraction": sum(a.success for a in passed) / base_sum if base_sum else None,
            "turned_clips": sorted(a.clip for a in failed if a.success >= 1.0),
            "lost_clips": sorted(a.clip for a in passed if a.success < a.base_success)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path, help="design-for folders, one clip each")
    p.add_argument("--json", action="store_true", help="print the rows and bars as JSON")
    args = p.parse_args(argv)
    try:
        answers = sorted(map(read_design_for, args.folders), key=lambda a: a.clip)
    except (OSError, ValueError, KeyError) as err:
        print(f"zero_shot: {err}", file=sys.stderr)
        return 2
    clips = [a.clip for a in answers]
    twice = sorted({c for c in clips if clips.count(c) > 1})
    if twice:
        print(f"zero_shot: more than one folder for {', '.join(twice)}", file=sys.stderr)
        return 2
    figures = bars(answers)
    if args.json:
        rows = [{**asdict(a), "folder": str(a.folder)} for a in answers]
        print(json.dumps({"rows": rows, "bars": figures}, indent=1))
        return 0
    print("| clip | seen | base: success, MPJPE | design-for best: success, MPJPE | "
          "succeeding of K | steps to first success | best body |")
    print("|---|---|---|---|---|---|---|")
    for a in answers:
        seen = {True: "yes", False: "no", None: "?"}[a.seen]
        first = "-" if a.first_success_steps is None else str(a.first_success_steps)
        print(f"| {a.clip} | {seen} | {a.base_success:.0%}, {a.base_mpjpe:.1f} | "
              f"{a.success:.0%}, {a.mpjpe:.1f} | {a.succeeding} of {a.samples} | {first} | "
              f"{a.height_m:.2f} m, {a.mass_kg:.1f} kg |")
    f = figures
    print(f"\nunseen clips: {f['unseen']} ({f['seen']} seen, left out of the bars)")
    if f["turned_fraction"] is not None:
        print(f"base body fails {f['base_failed']}: the best design succeeds on {f['turned']} "
              f"({f['turned_fraction']:.0%}): {', '.join(f['turned_clips']) or '-'}")
    if f["kept_fraction"] is not None:
        print(f"base body passes {f['base_passed']}: success kept {f['kept_fraction']:.1%}"
              f"{'; lost: ' + ', '.join(f['lost_clips']) if f['lost_clips'] else ''}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
