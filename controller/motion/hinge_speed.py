"""Hinge paths a joint can follow: where a joint's hinge angles swing faster than a body turns
them, the swing is spread over the neighbouring frames with the least change of the joint's
rotation (a cleaning step of the import).

Every joint of the body is three hinges, and a clip stores rotations, which the body follows
through their Euler angles (``kinematics.euler_in_limits``). Near the middle hinge's +-90 deg
(a raised or circling arm, a hip in a deep squat) the outer two hinges must turn fast to follow
a slow rotation, and where the Euler choice switches solution they jump by half a turn within
one frame. No simulated joint follows that: a body held on the reference by full-strength guide
forces loses the limb for several frames (``scripts/guided_ceiling.py``: over the training
split 71 of 221 clips have a hinge moving more than 1 rad within a frame, and they are most of
the clips held worst, the handspring ``90_11`` at 106 mm, ``rotateArmsBothBackward`` at 81 mm).

Per joint, every stretch of frames where a hinge moves more than ``max_speed`` (rad/s) is
widened until the fastest hinge could cover its move at that speed, and the hinge angles of the
stretch are refitted by bounded least squares: the Frobenius distance of each frame's rotation
from the reference's, plus ``speed_weight`` times each hinge's step in excess of
``max_speed / fps`` (frames at the stretch's ends stay where they are, unless they end the
clip), inside the joint's limits. Two starts (the angles as they are, and a straight line
between the stretch's ends) and the lower cost kept. Frames outside the stretches are not
touched, and a joint's children keep their own local rotations.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from bodies import Humanoid
from bodies.skeleton import HINGE_ORDER, JOINTS
from controller.motion.clip import Clip, canonical_sign
from controller.motion.joint_limits import LIMIT_MARGIN_RAD, axis_rotation, hinge_matrices, joint_bounds
from controller.motion.kinematics import euler_in_limits

MAX_HINGE_SPEED = 15.0
"""rad/s: the fastest a hinge of the reference may turn (0.5 rad a frame at 30 Hz)."""

SPEED_WEIGHT = 10.0
"""What a radian of a step beyond the speed costs, against the Frobenius distance of a frame's
rotation from the reference's (~1.4 per radian of rotation error): nearly a hard bound."""


@dataclass(frozen=True)
class HingeSpeedReport:
    """What slowing the hinges did to one clip."""

    frames_changed: int              # frames in which at least one joint was refitted
    stretches: int                   # (joint, stretch) pairs refitted
    max_speed_before: float          # rad/s, the fastest hinge step of the clip before
    max_speed_after: float           # ... and after
    max_rotation_change_rad: float   # the largest change of a joint's local rotation


_SKEW = {"x": np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float),
         "y": np.array([[0, 0, 1], [0, 0, 0], [-1, 0, 0]], dtype=float),
         "z": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 0]], dtype=float)}
"""The cross-product matrices of x, y and z: d/da R_axis(a) = R_axis(a) @ _SKEW[axis]."""


def _stretches(steps: np.ndarray, limit: float) -> list[tuple[int, int]]:
    """Inclusive frame ranges around every step (T-1, 3) faster than ``limit`` (rad a frame),
    each widened on both sides by the frames its fastest hinge needs at ``limit``, merged."""
    fast = np.flatnonzero(np.abs(steps).max(axis=1) > limit)
    T = steps.shape[0] + 1
    spans = []
    for p in fast:
        need = int(np.ceil(np.abs(steps[p]).max() / limit)) + 1
        spans.append([max(p - need, 0), min(p + 1 + need, T - 1)])
    merged: list[list[int]] = []
    for s, e in sorted(spans):
        if merged and s <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], e)
        else:
            merged.append([s, e])
    return [(s, e) for s, e in merged]


def _refit(target: np.ndarray, angles: np.ndarray, order: str, lo: np.ndarray, hi: np.ndarray,
           limit: float, weight: float, fixed_first: bool, fixed_last: bool) -> np.ndarray:
    """(n, 3) hinge angles of a stretch of n frames whose rotations should be ``target``
    (n, 3, 3): see the module docstring. ``angles`` (n, 3) are the present ones; the first and
    last frame are held where ``fixed_*``."""
    n = len(angles)
    free = np.arange(n)[int(fixed_first): n - int(fixed_last)]
    lo_in, hi_in = lo + LIMIT_MARGIN_RAD, hi - LIMIT_MARGIN_RAD

    def full(x: np.ndarray) -> np.ndarray:
        out = angles.copy()
        out[free] = x.reshape(-1, 3)
        return out

    w_rows = 9 * len(free)

    def residual(x: np.ndarray) -> np.ndarray:
        th = full(x)
        rot = np.stack([(hinge_matrices(order, th[k]) - target[k]).ravel() for k in free])
        step = np.diff(th, axis=0)
        excess = np.sign(step) * np.maximum(np.abs(step) - limit, 0.0)
        return np.concatenate([rot.ravel(), weight * excess.ravel()])

    def jacobian(x: np.ndarray) -> np.ndarray:
        th = full(x)
        jac = np.zeros((w_rows + 3 * (n - 1), 3 * len(free)))
        fast = np.abs(np.diff(th, axis=0)) > limit            # (n-1, 3): steps in excess
        for j, k in enumerate(free):
            factors = [axis_rotation(ax, a) for ax, a in zip(order, th[k])]
            for a in range(3):
                # d/d theta_a of R0 R1 R2: the a-th factor R_a replaced by R_a K_a
                f = list(factors)
                f[a] = f[a] @ _SKEW[order[a]]
                jac[9 * j: 9 * j + 9, 3 * j + a] = (f[0] @ f[1] @ f[2]).ravel()
                if k > 0 and fast[k - 1, a]:
                    jac[w_rows + 3 * (k - 1) + a, 3 * j + a] = weight
                if k < n - 1 and fast[k, a]:
                    jac[w_rows + 3 * k + a, 3 * j + a] = -weight
        return jac

    line = angles[0] + np.linspace(0.0, 1.0, n)[:, None] * (angles[-1] - angles[0])
    best, best_cost = angles[free], np.inf
    for start in (angles[free], line[free]):
        x0 = np.clip(start, lo_in, hi_in).ravel()
        fit = least_squares(residual, x0, bounds=(np.tile(lo_in, len(free)), np.tile(hi_in, len(free))),
                            jac=jacobian, method="trf", xtol=1e-8)
        if fit.cost < best_cost:
            best, best_cost = fit.x.reshape(-1, 3), fit.cost
    return full(best.ravel())


def limit_hinge_speed(clip: Clip, humanoid: Humanoid, *, max_speed: float = MAX_HINGE_SPEED,
                      speed_weight: float = SPEED_WEIGHT) -> tuple[Clip, HingeSpeedReport]:
    """``clip`` with no hinge of ``humanoid``'s joints turning faster than about ``max_speed``
    (rad/s) where its rotations allow it (see the module docstring), and what that changed."""
    if not (np.isfinite(max_speed) and max_speed > 0):
        raise ValueError(f"max_speed must be a positive number of rad/s, got {max_speed!r}")
    if speed_weight <= 0:
        raise ValueError(f"speed_weight must be positive, got {speed_weight!r}")
    T = clip.n_frames
    if T < 2:
        return clip, HingeSpeedReport(0, 0, 0.0, 0.0, 0.0)
    limit = max_speed / clip.fps
    bounds = joint_bounds(humanoid)
    rot = clip.rot.copy()
    changed = np.zeros(T, dtype=bool)
    count, before, after, turned = 0, 0.0, 0.0, 0.0
    for i, joint in enumerate(JOINTS[1:], start=1):
        local = Rotation.from_quat(clip.rot[:, i], scalar_first=True)
        angles = euler_in_limits(local, joint)
        steps = np.diff(angles, axis=0)
        before = max(before, float(np.abs(steps).max()))
        spans = _stretches(steps, limit * (1.0 + 1e-6))
        if not spans:
            after = max(after, float(np.abs(steps).max()))
            continue
        target = local.as_matrix()
        new = angles.copy()
        lo, hi = bounds[joint]
        for s, e in spans:
            new[s:e + 1] = _refit(target[s:e + 1], angles[s:e + 1], HINGE_ORDER[joint], lo, hi,
                                  limit, speed_weight, fixed_first=s > 0, fixed_last=e < T - 1)
        moved = np.any(np.abs(new - angles) > 1e-9, axis=1)
        if moved.any():
            refit = Rotation.from_euler(HINGE_ORDER[joint].upper(), new[moved])
            rot[moved, i] = refit.as_quat(scalar_first=True)
            turned = max(turned, float((refit.inv() * local[np.flatnonzero(moved)]).magnitude().max()))
            changed |= moved
        count += len(spans)
        after = max(after, float(np.abs(np.diff(new, axis=0)).max()))
    report = HingeSpeedReport(frames_changed=int(changed.sum()), stretches=count,
                              max_speed_before=before * clip.fps, max_speed_after=after * clip.fps,
                              max_rotation_change_rad=turned)
    if not changed.any():
        return clip, report
    return replace(clip, rot=canonical_sign(rot), meta=dict(clip.meta)), report
