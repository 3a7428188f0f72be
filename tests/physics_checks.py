"""Shared physics checks for the bodies tests: hold a humanoid with PD and watch it."""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from bodies import Humanoid


@dataclass
class HoldResult:
    finite: bool
    warnings: dict[str, int]
    max_speed: float          # fastest body COM speed seen, m/s
    feet_touch_s: dict[str, float | None]  # first time each foot touches the floor, s
    start_penetrations: list[tuple[str, str, float]]  # body pairs inside each other at t = 0
    pelvis_start_m: float     # pelvis height at t = 0
    pelvis_end_m: float       # pelvis height at the end


def hold_with_pd(humanoid: Humanoid, *, lift_m: float = 0.02, seconds: float = 2.0) -> HoldResult:
    """Drop the T-posed body from ``lift_m`` above the floor and hold every hinge at 0 with PD
    for ``seconds``: kp = gear / 0.1 rad (full torque at 6 deg), kd = kp / 10 but at most
    0.5 armature / dt (explicit damping stays stable), torques clipped to the motor range."""
    m = humanoid.model
    d = mujoco.MjData(m)
    d.qpos[2] += lift_m
    mujoco.mj_forward(m, d)
    pelvis_start = float(d.qpos[2])
    floor = m.geom("floor").id
    pens = []
    for c in d.contact[: d.ncon]:
        if c.dist < 0:
            pens.append((m.body(m.geom_bodyid[c.geom1]).name, m.body(m.geom_bodyid[c.geom2]).name,
                         float(c.dist)))
    gear = m.actuator_gear[:, 0]
    qadr = m.jnt_qposadr[m.actuator_trnid[:, 0]]
    vadr = m.jnt_dofadr[m.actuator_trnid[:, 0]]
    kp = gear / 0.1
    kd = np.minimum(kp / 10.0, 0.5 * m.dof_armature[vadr] / m.opt.timestep)
    feet = {n: m.body(n).id for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")}
    touch: dict[str, float | None] = {"L": None, "R": None}
    prev = d.xipos.copy()
    max_speed = 0.0
    finite = True
    for _ in range(int(round(seconds / m.opt.timestep))):
        d.ctrl[:] = np.clip(-(kp * d.qpos[qadr] + kd * d.qvel[vadr]) / gear, -1.0, 1.0)
        mujoco.mj_step(m, d)
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            finite = False
            break
        max_speed = max(max_speed, float(np.linalg.norm(d.xipos - prev, axis=1).max() / m.opt.timestep))
        prev = d.xipos.copy()
        for c in d.contact[: d.ncon]:
            if floor not in (c.geom1, c.geom2):
                continue
            body = int(m.geom_bodyid[c.geom2 if c.geom1 == floor else c.geom1])
            for name, bid in feet.items():
                if bid == body and touch[name[0]] is None:
                    touch[name[0]] = float(d.time)
    warnings = {mujoco.mjtWarning(i).name: int(d.warning[i].number)
                for i in range(len(d.warning)) if d.warning[i].number}
    return HoldResult(finite, warnings, max_speed, touch, pens, pelvis_start, float(d.qpos[2]))
