"""Projection of a clip's poses onto the skeleton's joint limits (a retargeting step).

Mocap leaves the body's range for two reasons: the source is wrong (HDM05's squats flex a knee
past 200 deg, which its own ASF forbids) or the source body moves further than ours allows.
Neither pose can be reached by the simulated body, whose hinges are limited in MuJoCo, so the
imitation target would ask for the impossible. Each frame is walked down the tree: a joint's
rotation relative to its (already projected) parent is the one that keeps the joint's original
world orientation, split into its hinges (``kinematics.euler_in_limits``: the Euler solutions
chosen continuously in time) and, where they leave their ranges, fitted inside them
(``fit_in_range``). A joint outside its range therefore moves as little as the limits allow, and its
descendants keep their world orientations where their own ranges let them: an over-bent knee
stops at its limit and the foot stays level. Frames already within every range are untouched.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from bodies import Humanoid
from bodies.skeleton import HINGE_ORDER, JOINTS, PARENTS, hinge_names
from controller.motion.clip import Clip, canonical_sign
from controller.motion.kinematics import euler_in_limits, global_matrices, joint_positions
from controller.motion.vecmath import rotation_angles
from controller.motion.vecmath import wrap_angle

LIMIT_MARGIN_RAD = 1e-9
"""Clamped angles stop this far inside a range, so Euler round-off never lands them outside."""


@dataclass(frozen=True)
class LimitProjection:
    """What the projection changed in one clip."""

    frames_changed: int           # frames with at least one joint outside its range
    frames: int
    max_joint_move_m: float       # largest root-relative joint displacement it caused
    max_rotation_change_rad: float  # largest change of a body's world orientation


def joint_bounds(humanoid: Humanoid) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per actuated joint, (low, high) of its hinges in hinge order, rad, as the body's MuJoCo
    model holds them (the model file rounds the skeleton's limits)."""
    m = humanoid.model
    out = {}
    for joint in JOINTS[1:]:
        rng = np.array([m.jnt_range[m.joint(h).id] for h in hinge_names(joint)])
        out[joint] = (rng[:, 0], rng[:, 1])
    return out


def clamp_circular(angle: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Angles (rad, in (-pi, pi]) outside [lo, hi] moved to the bound nearer around the circle:
    a knee at 210 deg (stored as -150) stops at its 160 deg limit, not at -5."""
    inside = (angle >= lo) & (angle <= hi)
    to_lo = np.abs(wrap_angle(lo - angle))
    to_hi = np.abs(wrap_angle(angle - hi))
    return np.where(inside, angle, np.where(to_lo <= to_hi, lo, hi))


CONTINUITY_WEIGHT = 0.3
"""In ``fit_in_range``, what a squared radian of hinge travel from the previous frame costs
against the squared Frobenius distance of the rotations (~2 rad^2 per rad^2 of error), when
choosing between the fits started from the previous frame and from the clamped angles."""


def axis_rotation(axis: str, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` (rad) about coordinate axis ``axis`` ("x", "y" or "z")."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    r = np.eye(3)
    r[i, i] = r[j, j] = c
    r[i, j], r[j, i] = -s, s
    return r


def hinge_matrices(order: str, angles: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of intrinsic hinge rotations ``angles`` (rad) about axes ``order``:
    scipy's ``Rotation.from_euler(order.upper(), angles).as_matrix()`` (tested against it),
    written out because the fit calls it thousands of times a clip, where scipy's per-call
    overhead dominates."""
    out = np.eye(3)
    for axis, a in zip(order, angles):
        out = out @ axis_rotation(axis, a)
    return out


def fit_in_range(local: Rotation, euler: np.ndarray, joint: str, lo: np.ndarray, hi: np.ndarray,
                 todo: np.ndarray) -> np.ndarray:
    """(T, 3) hinge angles inside [lo, hi]: ``euler`` where ``todo`` is False; elsewhere the
    angles within the bounds whose rotation is nearest ``local`` (Frobenius): a bounded
    least-squares fit started from the previous frame's angles and one from the clamped
    angles, the better kept, where the travel from the previous frame counts too
    (``CONTINUITY_WEIGHT``): of two local optima, the one the joint can reach.
    Clamping each hinge on its own (``clamp_circular``) can throw a hinge from one bound to
    the other between frames (a shoulder's twist past its range flips from -135 to 100 deg),
    a jump no simulated joint can follow; the fit moves the other hinges to make up for it."""
    order = HINGE_ORDER[joint]
    out = np.array(euler, dtype=float, copy=True)
    clamped = clamp_circular(euler, lo, hi)
    target = local.as_matrix()
    for t in np.flatnonzero(todo):
        prev = out[t - 1] if t > 0 else clamped[t]

        def residual(theta, t=t):
            return (hinge_matrices(order, theta) - target[t]).ravel()

        best, best_cost = None, np.inf
        for start in (np.clip(prev, lo, hi), clamped[t]):
            fit = least_squares(residual, start, bounds=(lo, hi), method="trf", xtol=1e-10)
            cost = 2.0 * fit.cost + CONTINUITY_WEIGHT * float(np.sum(wrap_angle(fit.x - prev) ** 2))
            if cost < best_cost - 1e-12:
                best, best_cost = fit.x, cost
        out[t] = np.clip(best, lo, hi)
    return out


FIT_ROUNDS = 4
"""Rounds of ``_fit_sequence``: fitted frames can move the continuous choice of Euler solution
of their neighbours; a few rounds reach a sequence that is its own projection."""


def _fit_sequence(local: Rotation, joint: str, lo: np.ndarray, hi: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) hinge angles of ``joint`` inside [lo, hi] for the local rotations ``local``, and
    the (T,) mask of frames whose rotation had to change. The continuous Euler choice
    (``euler_in_limits``) is taken, frames it leaves out of range are fitted
    (``fit_in_range``), and the choice is made again on the fitted sequence, until nothing is
    out of range (at most ``FIT_ROUNDS`` times): so projecting the result again changes
    nothing."""
    angles = euler_in_limits(local, joint)
    changed = np.zeros(len(angles), dtype=bool)
    for _ in range(FIT_ROUNDS):
        flag = np.any((angles < lo) | (angles > hi), axis=1)
        if not flag.any():
            break
        changed |= flag
        angles = fit_in_range(local, angles, joint, lo + LIMIT_MARGIN_RAD, hi - LIMIT_MARGIN_RAD, flag)
        angles = euler_in_limits(Rotation.from_euler(HINGE_ORDER[joint].upper(), angles), joint)
    return angles, changed


def project_rotations(rot: np.ndarray, bounds: dict[str, tuple[np.ndarray, np.ndarray]]
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(T, 24, 4) local quaternions (w first) projected onto ``bounds`` (``joint_bounds``),
    and the (T,) mask of frames that changed (see the module docstring)."""
    T = rot.shape[0]
    G = global_matrices(rot)                   # the original world orientations
    world = Rotation.from_matrix(G.reshape(-1, 3, 3))
    out = rot.copy()
    changed = np.zeros(T, dtype=bool)
    new_world: list[Rotation | None] = [None] * len(JOINTS)
    new_world[0] = Rotation.from_quat(rot[:, 0], scalar_first=True)
    for i in range(1, len(JOINTS)):
        joint = JOINTS[i]
        original = world[i::len(JOINTS)]
        parent = new_world[PARENTS[i]]
        local = parent.inv() * original
        lo, hi = bounds[joint]
        angles, out_of_range = _fit_sequence(local, joint, lo, hi)
        # a frame whose ancestors moved re-derives this joint even inside its range, so that
        # the body keeps its world orientation; untouched frames keep their exact quaternions
        redo = out_of_range | changed
        if redo.any():
            q = Rotation.from_euler(HINGE_ORDER[joint].upper(), angles[redo]).as_quat(scalar_first=True)
            out[redo, i] = q
        changed |= out_of_range
        new_world[i] = parent * Rotation.from_quat(out[:, i], scalar_first=True)
    return canonical_sign(out), changed


def project_to_limits(clip: Clip, humanoid: Humanoid) -> tuple[Clip, LimitProjection]:
    """``clip`` with every pose inside ``humanoid``'s joint limits, and what that cost
    (displacements measured on ``humanoid``, relative to the root)."""
    rot, changed = project_rotations(clip.rot, joint_bounds(humanoid))
    projected = replace(clip, rot=rot, meta=dict(clip.meta))
    if not changed.any():
        return clip, LimitProjection(0, clip.n_frames, 0.0, 0.0)
    before = joint_positions(clip, humanoid)
    after = joint_positions(projected, humanoid)
    move = np.linalg.norm((after - after[:, :1]) - (before - before[:, :1]), axis=-1)
    angle = rotation_angles(global_matrices(rot), global_matrices(clip.rot))
    return projected, LimitProjection(frames_changed=int(changed.sum()), frames=clip.n_frames,
                                      max_joint_move_m=float(move.max()),
                                      max_rotation_change_rad=float(angle.max()))
