"""What rfc ``relay`` asks of the feet and the motors: per control step of the frozen
controller's rollouts (``evaluate.rollout``: base body, mean action), whether a foot geom
touches the floor at its last substep (no touch: no residual force at all), the wrench passed
through the feet (force in body weights, torque in body weights x 1 m), and the motor torques
that pass it up the legs against each motor's limit (its gear).

    python scripts/relay_stats.py [--checkpoint FILE] [--split test|train] [--max-clips N]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from controller.checkpoint import SHIPPED, Controller  # noqa: E402
from controller.sim.env import action_dim  # noqa: E402
from controller.rollouts import rollout  # noqa: E402
from controller.checkpoint import reference_options  # noqa: E402
from controller.motion.library import MotionLibrary, default_motion_paths  # noqa: E402


def clip_stats(ctrl: Controller, clip) -> dict[str, list]:
    """Per control step of ``clip``'s rollout: whether a foot geom touched at the step's last
    substep, the wrench passed through the feet then, and the relay's largest motor torque as a
    fraction of that motor's limit."""
    out: dict[str, list] = {"touch": [], "force_bw": [], "torque_bw": [], "motor_frac": []}

    def record(env) -> None:
        rfc, gear = env.body.rfc, env.body.model.actuator_gear[:, 0]
        down = any(rfc.last_touching or ())
        w = rfc.magnitudes
        out["touch"].append(down)
        out["force_bw"].append(float(np.linalg.norm(w[:3])) if down else 0.0)
        out["torque_bw"].append(float(np.linalg.norm(w[3:])) if down else 0.0)
        if down:
            out["motor_frac"].append(float((np.abs(rfc.relay_torques()) / gear).max()))

    rollout(ctrl, clip, rfc="relay", on_step=record)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=str(SHIPPED))
    p.add_argument("--split", default="test", choices=("train", "test"))
    p.add_argument("--max-clips", type=int, default=None)
    args = p.parse_args()
    ctrl = Controller.load(args.checkpoint)
    if ctrl.net.act_dim != action_dim("relay"):
        raise SystemExit(f"{args.checkpoint}: rfc {ctrl.rfc!r}; relay needs a 6-number wrench head")
    lib, _ = MotionLibrary.load(ctrl.info.get("motions") or default_motion_paths(), mirrored=False,
                                options=reference_options(ctrl.info))   # as it trained on them
    split = lib.stored_split(ctrl.info.get("split") or lib.split)  # the checkpoint's, as controller eval
    clips = [lib[n] for n in lib.names() if split.get(n) == args.split][:args.max_clips]
    total: dict[str, list] = {}
    for clip in clips:
        for k, v in clip_stats(ctrl, clip).items():
            total.setdefault(k, []).extend(v)
    touch = np.array(total["touch"])
    f, tq, mf = (np.array(total[k]) for k in ("force_bw", "torque_bw", "motor_frac"))
    row = {"clips": len(clips), "steps": len(touch), "foot_on_floor": float(touch.mean()),
           "force_bw_mean": float(f[touch].mean()), "force_bw_p99": float(np.percentile(f[touch], 99)),
           "torque_bw_mean": float(tq[touch].mean()),
           "relay_motor_frac_median": float(np.median(mf)), "relay_motor_frac_p99": float(np.percentile(mf, 99)),
           "relay_motor_over_limit": float((mf >= 1.0).mean())}
    print(json.dumps(row))


if __name__ == "__main__":
    main()
