"""Where and how a clip fails: the frozen controller's rollout beside its reference, frame by
frame, until the first failure (or the clip's end).

Per control step (1/30 s): the mean joint distance that judges failure (m, in base-body
heights), the pelvis height of the simulation and the reference (m), the pelvis orientation
error (deg), the pelvis's horizontal offset from the reference (m) and which foot geoms touch
the floor (L_Ankle, L_Toe, R_Ankle, R_Toe).

    python scripts/trace_rollout.py humanoid3d_backflip [--checkpoint F] [--design FILE] [--every 2]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodies import Design  # noqa: E402
from controller.checkpoint import SHIPPED, Controller  # noqa: E402
from controller.rollouts import rollout_env  # noqa: E402
from controller.motion.library import MotionLibrary, default_motion_paths  # noqa: E402


def trace(ctrl: Controller, clip, design: Design) -> list[dict]:
    """One row per control step of ``clip`` played from its first frame with the mean action."""
    env = rollout_env(ctrl, clip, design)
    obs, _ = env.reset(options={"start": 0})
    rows = []
    for _ in range(1, env.ref.n_frames):
        obs, _, failed, truncated, info = env.step(ctrl.act(obs))
        ref_rot = Rotation.from_matrix(env.ref.xmat[env.t][0])
        rot = Rotation.from_matrix(env.xmat[0])
        rows.append({"frame": env.t, "distance_m": info.get("distance_m", float("nan")),
                     "pelvis_z": float(env.xpos[0, 2]), "ref_pelvis_z": float(env.ref.xpos[env.t][0, 2]),
                     "pelvis_err_deg": float(np.degrees((ref_rot.inv() * rot).magnitude())),
                     "pelvis_xy_off_m": float(np.linalg.norm(env.xpos[0, :2] - env.ref.xpos[env.t][0, :2])),
                     "touch": "".join("x" if k else "." for k in env.body.rfc.touching(env.body.data)),
                     "failed": bool(failed)})
        if failed or truncated:
            break
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("clip", help="a clip name as `evo-design motion list` shows it")
    p.add_argument("--checkpoint", default=str(SHIPPED))
    p.add_argument("--design", help="a design JSON (e.g. a search's best_design.json); default: the base body")
    p.add_argument("--every", type=int, default=1, help="print every Nth frame (and the last)")
    args = p.parse_args(argv)
    if args.every < 1:
        raise SystemExit(f"--every must be >= 1, got {args.every}")
    ctrl = Controller.load(args.checkpoint)
    library, _ = MotionLibrary.load(ctrl.info.get("motions") or default_motion_paths(), jobs=2)
    if args.clip not in library.names():
        raise SystemExit(f"no clip {args.clip!r} in the controller's library "
                         f"({len(library.names())} clips; `evo-design motion list` shows them)")
    design = Design.load(args.design) if args.design else Design.default()
    rows = trace(ctrl, library[args.clip], design)
    print(f"{args.clip}: {len(rows)} control steps, "
          + (f"failed at frame {rows[-1]['frame']}" if rows and rows[-1]["failed"] else "no failure"))
    print("frame  dist_m  pelvis_z  ref_z  pelvis_err_deg  xy_off_m  touch(LA LT RA RT)")
    for i, r in enumerate(rows):
        if i % args.every == 0 or i == len(rows) - 1:
            print(f"{r['frame']:5d}  {r['distance_m']:6.3f}  {r['pelvis_z']:8.2f}  {r['ref_pelvis_z']:5.2f}  "
                  f"{r['pelvis_err_deg']:14.1f}  {r['pelvis_xy_off_m']:8.2f}  {r['touch']}")


if __name__ == "__main__":
    main()
