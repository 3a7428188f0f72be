"""Two-bone leg IK that lowers a foot onto the floor, keeping the hip where it is and the foot's
world orientation (a retargeting step of ``controller.motion.contacts.plant_feet``).

Lowering the whole clip cannot always plant a standing foot: lying on its back with the knees
up, our body's thicker torso reaches the floor while the feet still hang above it. Then
the standing leg itself is bent: the knee's flexion hinge (its first, x) is turned until the
hip-to-ankle distance is the one the lowered ankle needs, the hip swings the leg onto that
ankle by the smallest rotation, and the ankle turns back so the foot keeps its orientation.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from bodies import Humanoid
from bodies.skeleton import HINGE_ORDER, JOINTS, PARENTS
from controller.motion.clip import Clip, canonical_sign
from controller.motion.joint_limits import LIMIT_MARGIN_RAD, clamp_circular, joint_bounds
from controller.motion.kinematics import euler_in_limits, global_matrices, joint_positions, lowest_points

_DELTAS = np.linspace(-np.pi, np.pi, 1441)
"""Knee flexion changes tried (rad, 0.25 deg apart): a search, not a closed form, because the
knee's small twist and abduction hinges keep its flexion plane slightly off the hip's."""


_SWIVELS = np.deg2rad([0] + [s * d for d in range(15, 181, 15) for s in (1, -1)][:-1])
"""Swivels of the knee about the hip-ankle line tried, smallest first (rad)."""
ANKLE_TOLERANCE_M = 0.02
"""An ankle the joint-limit projection moved further than this is put back by the IK."""
FLOOR_TOLERANCE_M = 0.005
"""How far below the floor (or below where it already was) a bent thigh or shin may go."""


def _rx(angles: np.ndarray) -> np.ndarray:
    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros(angles.shape + (3, 3))
    out[..., 0, 0] = 1.0
    out[..., 1, 1], out[..., 1, 2] = c, -s
    out[..., 2, 1], out[..., 2, 2] = s, c
    return out


def lower_foot(clip: Clip, humanoid: Humanoid, *, side: str, drop_m: np.ndarray) -> Clip:
    """``clip`` with ``side``'s ("L" or "R") ankle moved ``drop_m[t]`` metres down (>= 0; 0 =
    frame untouched) by bending that leg, as far as the leg's length allows; frames where the
    bent leg would leave its joint limits or go through the floor are left as they are."""
    if side not in ("L", "R"):
        raise ValueError(f"side must be 'L' or 'R', got {side!r}")
    drop = np.asarray(drop_m, dtype=np.float64)
    if drop.shape != (clip.n_frames,) or np.any(drop < 0) or not np.all(np.isfinite(drop)):
        raise ValueError(f"drop_m must be ({clip.n_frames},) finite metres >= 0")
    frames = np.flatnonzero(drop > 0)
    if frames.size == 0:
        return clip
    ankle = joint_positions(clip, humanoid)[frames, JOINTS.index(f"{side}_Ankle")]
    return place_ankle(clip, humanoid, side=side, frames=frames,
                       target=ankle - drop[frames, None] * np.array([0.0, 0.0, 1.0]))


def place_ankle(clip: Clip, humanoid: Humanoid, *, side: str, frames: np.ndarray,
                target: np.ndarray) -> Clip:
    """``clip`` with ``side``'s ankle at ``target`` (len(frames), 3) (world, m) in ``frames``
    by the two-bone IK of the module docstring: hip joint fixed, foot orientation kept, the
    least knee bend and knee swivel that stay inside the joint limits and above the floor;
    a frame without such a pose is left as it is."""
    if side not in ("L", "R"):
        raise ValueError(f"side must be 'L' or 'R', got {side!r}")
    frames = np.asarray(frames, dtype=int)
    target = np.asarray(target, dtype=np.float64)
    if target.shape != (frames.size, 3) or not np.all(np.isfinite(target)):
        raise ValueError(f"target must be ({frames.size}, 3) finite positions, got {target.shape}")
    if frames.size == 0:
        return clip
    h, k, a = (JOINTS.index(f"{side}_{j}") for j in ("Hip", "Knee", "Ankle"))
    pelvis = PARENTS[h]
    rest = humanoid.geometry.joints
    thigh, shin = rest[k] - rest[h], rest[a] - rest[k]
    reach = np.linalg.norm(thigh) + np.linalg.norm(shin) - 1e-3
    G = global_matrices(clip.rot[frames])
    P = joint_positions(replace(clip, root_pos=clip.root_pos[frames], rot=clip.rot[frames]),
                        humanoid, globals_=G)
    hip = P[:, h]
    want = np.minimum(np.linalg.norm(target - hip, axis=1), reach)
    # knee: its local rotation L_k becomes Rx(delta) L_k (a change of its first hinge)
    L_k = np.swapaxes(G[:, h], 1, 2) @ G[:, k]
    knee_world = G[:, h, None] @ _rx(_DELTAS)[None] @ L_k[:, None]          # (n, D, 3, 3)
    ankle_new = (G[:, h] @ thigh)[:, None] + knee_world @ shin                # relative to the hip
    dist = np.linalg.norm(ankle_new, axis=-1)
    # the knee stays inside its flexion range (else the other solution, a knee bent backwards,
    # reaches as far), and of the bends that reach, the least wins (1 cm of reach per radian)
    bounds = joint_bounds(humanoid)
    flexion = euler_in_limits(Rotation.from_matrix(L_k), JOINTS[k])[:, 0, None] + _DELTAS[None]
    lo, hi = bounds[JOINTS[k]][0][0], bounds[JOINTS[k]][1][0]
    cost = (np.abs(dist - want[:, None]) + 0.01 * np.abs(_DELTAS)[None]
            + np.where((flexion >= lo) & (flexion <= hi), 0.0, np.inf))
    best = cost.argmin(axis=1)
    delta = _DELTAS[best]
    reached = ankle_new[np.arange(frames.size), best]
    swing, _ = zip(*(Rotation.align_vectors(t[None], r[None]) for t, r in zip(target - hip, reached)))
    swing = Rotation.concatenate(swing)
    axis = (target - hip) / np.maximum(np.linalg.norm(target - hip, axis=1, keepdims=True), 1e-9)
    legs = (f"{side}_Hip", f"{side}_Knee")
    floor = np.minimum(lowest_points(clip, humanoid, segments=legs)[frames], 0.0) - FLOOR_TOLERANCE_M
    rot = clip.rot.copy()
    todo = np.ones(frames.size, dtype=bool)
    # the knee may swing about the hip-ankle line without moving the ankle: the smallest swivel
    # that keeps the leg inside its limits and above the floor wins; none, and the frame stays
    for psi in _SWIVELS:
        spin = Rotation.from_rotvec(axis[todo] * psi) * swing[todo]
        hip_world = spin.as_matrix() @ G[todo, h]
        knee_new = hip_world @ _rx(delta[todo]) @ L_k[todo]
        new = {h: np.swapaxes(G[todo, pelvis], 1, 2) @ hip_world, k: _rx(delta[todo]) @ L_k[todo]}
        ok = np.ones(int(todo.sum()), dtype=bool)
        for j, m in new.items():
            euler = euler_in_limits(Rotation.from_matrix(m), JOINTS[j])
            lo, hi = bounds[JOINTS[j]]
            ok &= np.all((euler >= lo) & (euler <= hi), axis=1)
        # the foot keeps its orientation as far as the ankle's range allows (a leg folded the
        # other way needs the foot turned too)
        euler = euler_in_limits(Rotation.from_matrix(np.swapaxes(knee_new, 1, 2) @ G[todo, a]), JOINTS[a])
        lo, hi = bounds[JOINTS[a]]
        euler = clamp_circular(euler, lo + LIMIT_MARGIN_RAD, hi - LIMIT_MARGIN_RAD)
        new[a] = Rotation.from_euler(HINGE_ORDER[JOINTS[a]].upper(), euler).as_matrix()
        idx = frames[todo]
        trial = clip.rot[idx].copy()
        for j, m in new.items():
            trial[:, j] = Rotation.from_matrix(m).as_quat(scalar_first=True)
        legs_low = lowest_points(replace(clip, root_pos=clip.root_pos[idx], rot=trial), humanoid,
                                 segments=legs)
        ok &= legs_low >= floor[todo]
        rot[idx[ok]] = trial[ok]
        todo[np.flatnonzero(todo)[ok]] = False
        if not todo.any():
            break
    return replace(clip, rot=canonical_sign(rot), meta=dict(clip.meta))


def restore_ankles(original: Clip, clip: Clip, humanoid: Humanoid, *,
                   tolerance_m: float = ANKLE_TOLERANCE_M) -> Clip:
    """``clip`` (``original`` after ``joint_limits.project_to_limits``, same root path) with
    each ankle put back where ``original`` had it wherever the projection moved it more than
    ``tolerance_m``: a source knee bent past its limit (HDM05's squats reach 210 deg) is the
    same leg folded the other way, and the IK finds that leg inside the limits."""
    P0, P1 = joint_positions(original, humanoid), joint_positions(clip, humanoid)
    for side in ("L", "R"):
        a = JOINTS.index(f"{side}_Ankle")
        frames = np.flatnonzero(np.linalg.norm(P1[:, a] - P0[:, a], axis=1) > tolerance_m)
        if frames.size:
            clip = place_ankle(clip, humanoid, side=side, frames=frames, target=P0[frames, a])
    return clip
