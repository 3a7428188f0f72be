"""A clip played kinematically on a body: joint positions, hinge angles (qpos), ground contact.

Our skeleton's body frames are world-aligned in the T-pose, so a joint's world position is
x_i = x_parent + G_parent (J_i - J_parent), with G the global rotations and J the body's rest
joints; MuJoCo's own kinematics of ``clip_qpos`` gives the same (a test checks it).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from bodies import Humanoid
from bodies.skeleton import HINGE_ORDER, JOINTS, PARENTS, hinge_names, limits_rad
from controller.motion.clip import Clip
from controller.motion.vecmath import wrap_angle

FOOT_SEGMENTS = ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")
GROUNDING_SEGMENTS = FOOT_SEGMENTS
"""What a clip is grounded on: its feet touch, and never pierce, the floor. Other segments may
dip below it where our thicker limbs or longer fingers differ from the source's body (a
DeepMimic wrist is fixed, so in a cartwheel our fingers point into the floor)."""


def leg_length(joints: np.ndarray) -> float:
    """Hip-to-knee plus knee-to-ankle of the left leg, metres, from (24, 3) joint positions."""
    j = {n: joints[JOINTS.index(n)] for n in ("L_Hip", "L_Knee", "L_Ankle")}
    return float(np.linalg.norm(j["L_Knee"] - j["L_Hip"]) + np.linalg.norm(j["L_Ankle"] - j["L_Knee"]))


def global_matrices(rot: np.ndarray) -> np.ndarray:
    """(T, 24, 3, 3) world rotation of every body from local quaternions (T, 24, 4) w-first."""
    T = rot.shape[0]
    local = Rotation.from_quat(rot.reshape(-1, 4), scalar_first=True).as_matrix().reshape(T, len(JOINTS), 3, 3)
    out = np.empty_like(local)
    out[:, 0] = local[:, 0]
    for i in range(1, len(JOINTS)):
        out[:, i] = out[:, PARENTS[i]] @ local[:, i]
    return out


def joint_positions(clip: Clip, humanoid: Humanoid, *, globals_: np.ndarray | None = None) -> np.ndarray:
    """(T, 24, 3) world positions of the joints, metres, with the clip's root path as stored."""
    G = global_matrices(clip.rot) if globals_ is None else globals_
    rest = humanoid.geometry.joints
    pos = np.empty((clip.n_frames, len(JOINTS), 3))
    pos[:, 0] = clip.root_pos
    for i in range(1, len(JOINTS)):
        p = PARENTS[i]
        pos[:, i] = pos[:, p] + G[:, p] @ (rest[i] - rest[p])
    return pos


def lowest_points(clip: Clip, humanoid: Humanoid, *, segments: tuple[str, ...] | None = None) -> np.ndarray:
    """(T,) height of the lowest hull vertex per frame, over ``segments`` (default: all), m."""
    G = global_matrices(clip.rot)
    pos = joint_positions(clip, humanoid, globals_=G)
    names = JOINTS if segments is None else segments
    low = np.full(clip.n_frames, np.inf)
    for name in names:
        i = JOINTS.index(name)
        local = humanoid.hull_points[i] - humanoid.geometry.joints[i]
        z = pos[:, i, 2:3] + np.einsum("tk,vk->tv", G[:, i, 2, :], local)
        low = np.minimum(low, z.min(axis=1))
    return low


def ground(clip: Clip, humanoid: Humanoid) -> Clip:
    """Lift or lower the clip so that its lowest point over all frames (``GROUNDING_SEGMENTS``)
    touches z = 0."""
    shift = float(lowest_points(clip, humanoid, segments=GROUNDING_SEGMENTS).min())
    return replace(clip, root_pos=clip.root_pos - np.array([0.0, 0.0, shift]), meta=dict(clip.meta))


def fit_to_body(clip: Clip, humanoid: Humanoid) -> Clip:
    """The clip for another body: root path scaled by the ratio of leg lengths (so strides
    keep their meaning), then grounded on that body's hulls."""
    body_leg = leg_length(humanoid.geometry.joints)
    ratio = body_leg / clip.leg_length if clip.leg_length > 0 else 1.0
    start = clip.root_pos[0] * np.array([1.0, 1.0, 0.0])
    scaled = replace(clip, root_pos=start + (clip.root_pos - start) * ratio, leg_length=body_leg,
                     meta=dict(clip.meta))
    return ground(scaled, humanoid)


SWITCH_EXCESS_WEIGHT = 1.0
"""What a radian outside a joint's limits costs, per frame, against a radian of jump between
frames when ``euler_in_limits`` picks its Euler solutions (see there)."""


def _hinge_bounds(joint: str) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of ``joint``'s hinges in hinge order, rad (the skeleton's limits)."""
    lim = limits_rad(joint)
    order = HINGE_ORDER[joint]
    return np.array([lim[a][0] for a in order]), np.array([lim[a][1] for a in order])


def _excess(angles: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """How far (rad) hinge angles (..., 3) lie outside [lo, hi], summed over the last axis."""
    return (np.maximum(lo - angles, 0) + np.maximum(angles - hi, 0)).sum(axis=-1)


def euler_in_limits(rot: Rotation, joint: str) -> np.ndarray:
    """(T, 3) hinge angles of ``joint`` in its hinge order, each in (-pi, pi], for a sequence of
    rotations (frames in time order).

    Each rotation has two Euler solutions, (a, b, c) and (a + pi, pi - b, c + pi). Per frame
    the one chosen minimises, over the whole sequence, how far the hinges leave the joint's
    limits (rad, weighted by ``SWITCH_EXCESS_WEIGHT``) plus how far they jump between frames
    (rad, wrapped): a two-state Viterbi path. Choosing frame by frame by the limits alone
    would switch solution wherever the other one is a degree further inside, a jump of ~180 deg
    in two hinges within one frame that no simulated joint can follow (a raised arm near the
    shoulder's singularity). Switching happens only where staying would leave the limits by
    more, summed over the frames, than the jump.
    (No unwrapping: a hinge cannot turn past half a turn inside its limits.)"""
    order = HINGE_ORDER[joint]
    with np.errstate(all="ignore"):
        first = rot.as_euler(order.upper())
    first = np.atleast_2d(first)
    second = wrap_angle(first + np.array([np.pi, 0.0, np.pi]))
    second[:, 1] = wrap_angle(np.pi - first[:, 1])
    sol = np.stack([first, second], axis=1)                              # (T, 2, 3)
    excess = _excess(sol, *_hinge_bounds(joint)) * SWITCH_EXCESS_WEIGHT
    # jump[t, i, j]: from solution i at frame t to solution j at frame t + 1
    jump = np.abs(wrap_angle(sol[1:, None, :, :] - sol[:-1, :, None, :])).sum(axis=3)
    T = sol.shape[0]
    cost = excess[0].copy()
    back = np.zeros((T, 2), dtype=np.int64)
    for t in range(1, T):
        total = cost[:, None] + jump[t - 1]                              # (from, to)
        back[t] = np.argmin(total, axis=0)
        cost = total[back[t], [0, 1]] + excess[t]
    choice = np.empty(T, dtype=np.int64)
    choice[-1] = int(np.argmin(cost))
    for t in range(T - 1, 0, -1):
        choice[t - 1] = back[t, choice[t]]
    return sol[np.arange(T), choice]


def limit_excess(rot: Rotation, joint: str) -> np.ndarray:
    """(T,) how far (rad, summed over the hinges) each rotation of ``joint`` lies outside its
    limits, on the Euler solutions ``euler_in_limits`` chooses."""
    return _excess(euler_in_limits(rot, joint), *_hinge_bounds(joint))


def hinge_angles(clip: Clip) -> dict[str, np.ndarray]:
    """Per hinge name (``L_Knee_x``...), its angle over time, radians: each local rotation
    split into rotations about the joint's hinges in their order (see ``euler_in_limits``)."""
    out = {}
    for i, joint in enumerate(JOINTS[1:], start=1):
        euler = euler_in_limits(clip.rotations(i), joint)
        for k, hinge in enumerate(hinge_names(joint)):
            out[hinge] = euler[:, k]
    return out


def clip_qpos(clip: Clip, humanoid: Humanoid) -> np.ndarray:
    """(T, nq) MuJoCo positions that pose ``humanoid`` as the clip does."""
    m = humanoid.model
    qpos = np.tile(m.qpos0, (clip.n_frames, 1))
    root = m.joint("root").qposadr[0]
    qpos[:, root:root + 3] = clip.root_pos
    qpos[:, root + 3:root + 7] = clip.rot[:, 0]
    for hinge, angle in hinge_angles(clip).items():
        qpos[:, m.joint(hinge).qposadr[0]] = angle
    return qpos


def limit_violations(clip: Clip, humanoid: Humanoid, *, tolerance_rad: float = 0.0) -> dict[str, np.ndarray]:
    """Per hinge, a (T,) mask of frames where its angle leaves the body's joint range."""
    m = humanoid.model
    out = {}
    for hinge, angle in hinge_angles(clip).items():
        lo, hi = m.jnt_range[m.joint(hinge).id]
        out[hinge] = (angle < lo - tolerance_rad) | (angle > hi + tolerance_rad)
    return out
