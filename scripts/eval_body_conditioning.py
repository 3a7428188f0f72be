"""Body conditioning: the frozen controller on random adult bodies, walk/jog/run clips.

Designs are drawn from the training distribution (``controller.train.design_distribution``) and kept when
the body is an adult of 1.5-2.0 m and 50-110 kg (rejection sampling, seeded), until ``--designs``
of them; the draws are forced to span that range (the shortest, tallest, lightest and heaviest
kept must lie within 5 cm / 10 kg of its ends, else more are drawn; fewer than 8 bodies are
taken as drawn). Every locomotion clip of the
checkpoint's library (categories walk, jog, run) is played on every body.

    python scripts/eval_body_conditioning.py [--checkpoint FILE] [--designs 20] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodies import build_humanoid  # noqa: E402
from controller.checkpoint import SHIPPED, Controller  # noqa: E402
from controller.train.design_distribution import DesignDistribution  # noqa: E402
from controller.rollouts import evaluate, summarize  # noqa: E402
from controller.checkpoint import reference_options  # noqa: E402
from controller.motion.library import MotionLibrary, default_motion_paths  # noqa: E402

LOCOMOTION = ("walk", "jog", "run")
HEIGHT_M = (1.5, 2.0)
MASS_KG = (50.0, 110.0)


def adult_designs(n: int, seed: int) -> list[tuple]:
    """``n`` (design, height m, mass kg) drawn from the training distribution inside the
    adult range, spanning it."""
    rng = np.random.default_rng(seed)
    dist = DesignDistribution()
    kept: list[tuple] = []
    for _ in range(20000):
        d = dist.sample(rng)
        h = build_humanoid(d)
        if HEIGHT_M[0] <= h.height_m <= HEIGHT_M[1] and MASS_KG[0] <= h.mass_kg <= MASS_KG[1]:
            kept.append((d, h.height_m, h.mass_kg))
        if len(kept) >= n and n < 8:      # too few to span the range: take them as drawn
            return kept
        if len(kept) >= n:
            heights, masses = [k[1] for k in kept], [k[2] for k in kept]
            spans = (min(heights) <= HEIGHT_M[0] + 0.05 and max(heights) >= HEIGHT_M[1] - 0.05
                     and min(masses) <= MASS_KG[0] + 10 and max(masses) >= MASS_KG[1] - 10)
            if spans:
                return kept
            # replace the most central body by the next draws until the ends are covered
            centre = np.argmin([abs(k[1] - 1.75) / 0.25 + abs(k[2] - 80) / 30 for k in kept])
            kept.pop(int(centre))
    raise RuntimeError("could not draw adult designs spanning the range")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=str(SHIPPED))
    p.add_argument("--designs", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--max-clips", type=int, default=None, help="only the first N locomotion clips")
    p.add_argument("--rfc", default=None, help="residual-force mode (default: the checkpoint's; "
                   "another mode with the same action layout, e.g. root -> relay)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    ctrl = Controller.load(args.checkpoint)
    motions = ctrl.info.get("motions") or default_motion_paths()
    lib, _ = MotionLibrary.load(motions, mirrored=False, jobs=args.jobs,
                                options=reference_options(ctrl.info))   # as it trained on them
    clips = [c for cat in LOCOMOTION if cat in lib.categories() for c in lib.category(cat)]
    clips = clips[:args.max_clips] if args.max_clips else clips
    rows, outcomes = [], []
    for k, (design, height, mass) in enumerate(adult_designs(args.designs, args.seed)):
        s = summarize(evaluate(args.checkpoint, clips, design=design, rfc=args.rfc, jobs=args.jobs))
        outcomes += [r["success"] for r in s["per_clip"]]
        rows.append({"design": k, "height_m": round(height, 3), "mass_kg": round(mass, 1),
                     "success_rate": s["success_rate"], "mpjpe": s["mpjpe"]})
        print(f"body {k:2d}: {height:.2f} m {mass:6.1f} kg  success {s['success_rate']:.2f}  "
              f"MPJPE {s['mpjpe']:.1f} mm", flush=True)
    total = float(np.mean(outcomes)) if outcomes else 0.0
    print(f"locomotion success over {len(rows)} bodies x {len(clips)} clips: {total:.3f}")
    if args.json:
        print(json.dumps({"success_rate": total, "clips": [c.name for c in clips], "bodies": rows}))


if __name__ == "__main__":
    main()
