"""What rfc ``relay`` asks of the feet and the motors: per control step of the frozen
controller's rollouts (base body, mean action), whether a foot geom touches the floor (no
touch: no residual force at all), the wrench passed through the feet (force in body weights,
torque in body weights x 1 m), and the motor torques that pass it up the legs against each
motor's limit (its gear).

    python scripts/relay_stats.py [--checkpoint FILE] [--split test|train] [--max-clips N]
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from controller.checkpoint import SHIPPED, Controller  # noqa: E402
from controller.env import ImitationEnv, action_dim  # noqa: E402
from controller.library import MotionLibrary, default_motion_paths  # noqa: E402


def clip_stats(ctrl: Controller, clip) -> dict[str, list]:
    config = replace(ctrl.env, rfc="relay", random_start=False, window=clip.n_frames, fail_on="mean")
    env = ImitationEnv([clip], config=config)
    obs, _ = env.reset(options={"start": 0})
    rfc, m, d = env.body.rfc, env.body.model, env.body.data
    out: dict[str, list] = {"touch": [], "force_bw": [], "torque_bw": [], "motor_frac": []}
    for t in range(1, env.ref.n_frames):
        touching = np.array(rfc.touching(d))
        obs, _, failed, _, _ = env.step(ctrl.act(obs))
        w = rfc.magnitudes
        out["touch"].append(bool(touching.any()))
        out["force_bw"].append(float(np.linalg.norm(w[:3])) if touching.any() else 0.0)
        out["torque_bw"].append(float(np.linalg.norm(w[3:])) if touching.any() else 0.0)
        if touching.any():
            share = touching / touching.sum()
            kp = m.actuator_gear[:, 0] * m.actuator_gainprm[:, 0]
            tau = np.abs(share @ rfc._relay_ctrl * kp)          # N*m per motor
            out["motor_frac"].append(float((tau / m.actuator_gear[:, 0]).max()))
        if failed:
            obs = env.set_state_to_reference(t)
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
    lib, _ = MotionLibrary.load(ctrl.info.get("motions") or default_motion_paths(), mirrored=False)
    split = ctrl.info.get("split") or lib.split             # the checkpoint's, as controller eval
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
