"""Average the actor weights of several controller checkpoints of one training lineage
(``controller.train.averaging``) and write one shipped-format controller.

    python scripts/average_controllers.py OUT.pt A.pt B.pt ... [--samples-total N --hours-total H]

The last checkpoint gives the observation statistics, the environment config and the rest of
the recorded info; ``--samples-total``/``--hours-total`` record what the members cost together
when they branch from one run (see ``average_controllers``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from controller.train.averaging import average_controllers  # noqa: E402
from controller.checkpoint import CheckpointError, Controller  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path, help="the averaged controller to write")
    ap.add_argument("checkpoints", nargs="+", help="controller or training checkpoints, the last one's "
                    "statistics and config are kept")
    ap.add_argument("--samples-total", type=int, default=None, help="samples the members took together")
    ap.add_argument("--hours-total", type=float, default=None, help="hours the members took together")
    args = ap.parse_args(argv)
    try:
        ctrls = [Controller.load(p) for p in args.checkpoints]
        avg = average_controllers(ctrls, sources=args.checkpoints, samples_total=args.samples_total,
                                  hours_total=args.hours_total)
    except (CheckpointError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    avg.save(args.out)
    print(f"{args.out}: mean of {len(ctrls)} actors, {avg.info['samples_total']:,} samples, "
          f"{avg.info['hours_total']:.2f} h in all")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
