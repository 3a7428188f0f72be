"""Stable PD servos on a ``bodies`` humanoid's motors, with meta-PD gain scales.

The body's motors (torque = gear * ctrl, |ctrl| <= 1, so gear is the torque limit) are turned
into PD servos in place: ctrl becomes the target angle (rad) and the actuator force is
``(kp (target - q) - kv q') / gear`` clamped to [-1, 1] (torque = gear * force). With ``kv = kd + kp * dt`` and MuJoCo's
``implicitfast`` integrator, which treats the actuator's velocity term implicitly, each
substep solves ``(M + dt kv) q'' = kp (target - q) - (kd + kp dt) q' - c``: the stable-PD
torque of Tan et al. (2011), ``kp (target - q - dt q') - kd (q' + dt q'')``, with its
next-step acceleration solved for, plus an extra ``dt^2 kp`` on the diagonal that makes it
implicit in the position error too (more damped, never less stable). ``spd_reference`` is
the slow numpy version of the same equation that the tests compare MuJoCo against.
"""
from __future__ import annotations

import mujoco
import numpy as np

from bodies.skeleton import HINGE_ORDER, JOINTS, hinge_names

BASE_KP = {
    "Hip": 500.0, "Knee": 500.0, "Ankle": 400.0, "Toe": 100.0,
    "Spine1": 1000.0, "Spine2": 1000.0, "Spine3": 1000.0, "Neck": 200.0, "Head": 100.0,
    "Collar": 300.0, "Shoulder": 300.0, "Elbow": 200.0, "Wrist": 100.0, "Hand": 50.0,
}
"""PD stiffness of the base body (80 kg), N*m/rad, UHC's values for the SMPL humanoid scaled
to our torque limits; kd = kp / 10. Both scale with the body's mass over the base mass."""
KD_RATIO = 0.1
BASE_MASS_KG = 80.35
ACTUATED = JOINTS[1:]
META_PD_RANGE = (0.5, 2.0)
"""Meta-PD scales are 1 + action, clipped to this range: kd below half its base lets
full-strength random targets make the simulation diverge."""


def _group(joint: str) -> str:
    return joint[2:] if joint[:2] in ("L_", "R_") else joint


def hinge_joint_index() -> np.ndarray:
    """(69,) for each actuator (hinge, in the body's actuator order), its joint among the 23
    actuated SMPL joints."""
    return np.array([j for j, name in enumerate(ACTUATED) for _ in HINGE_ORDER[name]])


class PDServos:
    """The PD servos of one model: ``set_gains(kp_scale, kd_scale)`` per control step (per
    actuated joint, (23,) each), then ``ctrl = targets`` (rad, one per hinge)."""

    def __init__(self, model: mujoco.MjModel, *, mass_kg: float | None = None) -> None:
        names = [h for j in ACTUATED for h in hinge_names(j)]
        if model.nu != len(names) or any(model.actuator(i).name != n for i, n in enumerate(names)):
            raise ValueError(f"expected the {len(names)} hinge motors of a bodies humanoid in SMPL "
                             f"order, got {model.nu} actuators")
        self.model = model
        self.dt = float(model.opt.timestep)
        if model.opt.integrator != mujoco.mjtIntegrator.mjINT_IMPLICITFAST:
            raise ValueError("stable PD needs integrator='implicitfast' (the velocity term is implicit)")
        mass = float(model.body_mass.sum()) if mass_kg is None else mass_kg
        self.joint_of_hinge = hinge_joint_index()
        kp_joint = np.array([BASE_KP[_group(j)] for j in ACTUATED]) * mass / BASE_MASS_KG
        self.base_kp = kp_joint[self.joint_of_hinge]
        self.base_kd = KD_RATIO * self.base_kp
        self.gear = model.actuator_gear[:, 0].copy()
        self.qpos_adr = model.jnt_qposadr[model.actuator_trnid[:, 0]]
        self.dof_adr = model.jnt_dofadr[model.actuator_trnid[:, 0]]
        model.actuator_gaintype[:] = mujoco.mjtGain.mjGAIN_FIXED
        model.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_AFFINE
        model.actuator_ctrllimited[:] = 0
        model.actuator_forcelimited[:] = 1
        model.actuator_forcerange[:] = (-1.0, 1.0)
        model.actuator_biasprm[:] = 0.0
        # views into the model, written every control step; the actuator's length and
        # velocity are gear * q and gear * q', hence 1/gear^2 on the bias terms
        self._gain, self._bias = model.actuator_gainprm, model.actuator_biasprm
        self._inv_gear, self._neg_inv_gear2 = 1.0 / self.gear, -1.0 / self.gear ** 2
        self._both = np.concatenate([self.joint_of_hinge, self.joint_of_hinge + len(ACTUATED)])
        self.set_gains()

    def set_gains(self, kp_scale: np.ndarray | None = None, kd_scale: np.ndarray | None = None) -> None:
        """Scale each joint's kp and kd (``None``: 1)."""
        self._write(*self.gains(kp_scale, kd_scale))

    def set_gains_from_action(self, a: np.ndarray) -> None:
        """Meta-PD: per joint, kp scale 1 + a[:23] and kd scale 1 + a[23:46], clipped to
        ``META_PD_RANGE`` (the environment's fast path of ``set_gains``)."""
        set_gains_from_actions([self], a[None])

    def targets(self, q_target: np.ndarray, qvel_target: np.ndarray | None = None) -> np.ndarray:
        """(69,) ``ctrl`` for hinge targets (rad) at the current gains; with ``qvel_target``
        (rad/s) the servo damps towards that velocity instead of towards rest, force =
        kp (q^ - q) + kv (q^' - q'): a moving reference is tracked without the lag that
        damping towards zero velocity costs (kv q^', ~150 N*m at a hip swinging at 3 rad/s)."""
        if qvel_target is None:
            return q_target
        return q_target + self.kv_over_kp * qvel_target

    def _write(self, kp: np.ndarray, kd: np.ndarray) -> None:
        self.kv_over_kp = kd / kp + self.dt
        self._gain[:, 0] = kp * self._inv_gear
        self._bias[:, 1] = kp * self._neg_inv_gear2
        self._bias[:, 2] = (kd + kp * self.dt) * self._neg_inv_gear2

    def gains(self, kp_scale: np.ndarray | None = None,
              kd_scale: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(69,) kp (N*m/rad) and kd (N*m*s/rad) per hinge for per-joint scales."""
        kp, kd = self.base_kp, self.base_kd
        if kp_scale is not None:
            kp = kp * np.clip(np.asarray(kp_scale), *META_PD_RANGE)[self.joint_of_hinge]
        if kd_scale is not None:
            kd = kd * np.clip(np.asarray(kd_scale), *META_PD_RANGE)[self.joint_of_hinge]
        return kp, kd


def set_gains_from_actions(servos: "list[PDServos]", actions: np.ndarray) -> np.ndarray:
    """``PDServos.set_gains_from_action`` for several bodies at once, ``actions`` (E, 46)
    (``controller.sim.vec_env``: numpy's per-call cost dominates on 69 numbers); returns the
    (E, 69) ``kv_over_kp`` each servo set now has (``targets``'s velocity term)."""
    lo, hi = META_PD_RANGE
    s0 = servos[0]
    sc = np.minimum(np.maximum(actions + 1.0, lo), hi)[:, s0._both]
    n = len(s0.base_kp)
    if len(servos) == 1:
        base_kp, base_kd, inv_gear, neg_inv_gear2 = s0.base_kp, s0.base_kd, s0._inv_gear, s0._neg_inv_gear2
    else:
        base_kp = np.stack([s.base_kp for s in servos])
        base_kd = np.stack([s.base_kd for s in servos])
        inv_gear = np.stack([s._inv_gear for s in servos])
        neg_inv_gear2 = np.stack([s._neg_inv_gear2 for s in servos])
    kp, kd = base_kp * sc[:, :n], base_kd * sc[:, n:]
    dt = s0.dt
    kv_over_kp = kd / kp + dt
    gain = kp * inv_gear
    bias1 = kp * neg_inv_gear2
    bias2 = (kd + kp * dt) * neg_inv_gear2
    for e, s in enumerate(servos):
        if s.dt != dt:
            raise ValueError(f"servos of one batch need one timestep, got {s.dt} and {dt}")
        s.kv_over_kp = kv_over_kp[e]
        s._gain[:, 0] = gain[e]
        s._bias[:, 1] = bias1[e]
        s._bias[:, 2] = bias2[e]
    return kv_over_kp


def spd_reference(model: mujoco.MjModel, data: mujoco.MjData, targets: np.ndarray,
                  kp: np.ndarray, kd: np.ndarray, gear: np.ndarray) -> np.ndarray:
    """(nv,) the acceleration the servo equation asks for at ``data``'s state, ignoring
    constraints (no contacts, limits or friction loss), solved in numpy: ``(M + dt D) q'' =
    tau - c`` with ``tau`` the clamped servo torque and ``D`` its velocity derivative plus the
    joints' passive damping (the slow reference the fast MuJoCo path is tested against)."""
    dt = model.opt.timestep
    qadr = model.jnt_qposadr[model.actuator_trnid[:, 0]]
    vadr = model.jnt_dofadr[model.actuator_trnid[:, 0]]
    kv = kd + kp * dt
    force = kp * (targets - data.qpos[qadr]) - kv * data.qvel[vadr]
    saturated = np.abs(force) >= gear
    tau = np.zeros(model.nv)
    tau[vadr] = np.clip(force, -gear, gear)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    damping = model.dof_damping.copy()
    damping[vadr] += np.where(saturated, 0.0, kv)
    rhs = tau - data.qfrc_bias - model.dof_damping * data.qvel
    return np.linalg.solve(M + dt * np.diag(damping), rhs)
