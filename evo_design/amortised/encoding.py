"""A whole clip as one fixed-length vector: what the amortised design model is conditioned on.

The paper's design policy sees the first frame only; a body that suits a motion depends on the
whole of it (how high the root goes, how long the body is in the air, how fast the limbs turn,
whether it goes upside down). ``clip_features`` pools statistics over every frame of the clip
played kinematically on the base body (``controller.motion.kinematics``), lengths in base-body
heights, speeds per second (30 Hz clips). Every feature is the same for a clip and its
left-right mirror (left and right joints enter as the mean of the pair, turns as magnitudes),
as the designs it conditions are symmetric by default. A set of clips (``--clips``,
``--category``) is the mean of its clips' vectors.

``FEATURES`` names each entry; the model standardises them with the training library's mean
and spread, stored beside its weights.
"""
from __future__ import annotations

import functools
from typing import Sequence

import numpy as np

from bodies.skeleton import JOINTS
from controller.motion.clip import Clip
from controller.motion.kinematics import global_matrices, joint_positions, lowest_points

__all__ = ["FEATURES", "clip_features", "clips_features"]

AIRBORNE_M = 0.05
"""A frame whose lowest point is above this (m, base body) is in the air (as take-offs)."""

_PAIRED = ("Hip", "Knee", "Ankle", "Toe", "Collar", "Shoulder", "Elbow", "Wrist")
_CENTRE = ("Spine1", "Spine2", "Spine3", "Neck", "Head")
_GROUPS = {"legs": ("L_Hip", "R_Hip", "L_Knee", "R_Knee", "L_Ankle", "R_Ankle"),
           "arms": ("L_Shoulder", "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist"),
           "spine": ("Spine1", "Spine2", "Spine3", "Neck")}

FEATURES: tuple[str, ...] = (
    ("log_seconds",
     "root_height_mean", "root_height_std", "root_height_min", "root_height_max",
     "lowest_mean", "lowest_max", "airborne_fraction", "longest_flight_s",
     "speed_mean", "speed_max", "climb_max", "drop_max",
     "upright_mean", "upright_min", "head_over_pelvis_mean", "head_over_pelvis_min",
     "turn_mean", "turn_max", "yaw_rate_abs_mean")
    + tuple(f"{g}_speed_{s}" for g in _GROUPS for s in ("mean", "p95"))
    + ("hands_height_mean", "hands_height_max", "feet_height_mean", "feet_height_max",
       "hands_reach_max", "feet_spread_max", "hands_below_feet_fraction")
    + tuple(f"bend_{j}_{s}" for j in _PAIRED + _CENTRE for s in ("mean", "std"))
)
"""The name of each entry of ``clip_features``' vector, in order."""


@functools.lru_cache(maxsize=1)
def _base_body():
    from controller.motion.retarget import default_body
    return default_body()


def _idx(name: str) -> int:
    return JOINTS.index(name)


def _pair_mean(values: np.ndarray, base: str) -> np.ndarray:
    """The mean over L_/R_ ``base`` of ``values`` indexed by joint on the last axis."""
    return 0.5 * (values[..., _idx("L_" + base)] + values[..., _idx("R_" + base)])


def _angles(q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) of unit quaternions (..., 4), w first."""
    return 2.0 * np.arccos(np.clip(np.abs(q[..., 0]), 0.0, 1.0))


def _relative_angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between unit quaternions a and b (..., 4)."""
    return 2.0 * np.arccos(np.clip(np.abs((a * b).sum(axis=-1)), 0.0, 1.0))


def clip_features(clip: Clip) -> np.ndarray:
    """``clip``'s feature vector (``FEATURES`` order, float64), from every frame of it played
    on the base body; a one-frame clip has zero speeds."""
    body = _base_body()
    height = body.height_m
    fps = clip.fps
    G = global_matrices(clip.rot)
    pos = joint_positions(clip, body, globals_=G)                 # (T, 24, 3)
    low = lowest_points(clip, body)                                # (T,)
    T = clip.n_frames
    root = pos[:, 0]
    f: list[float] = [np.log1p(clip.seconds)]
    z = root[:, 2] / height
    f += [z.mean(), z.std(), z.min(), z.max()]
    air = low > AIRBORNE_M
    longest, run = 0, 0
    for up in air:
        run = run + 1 if up else 0
        longest = max(longest, run)
    f += [low.mean() / height, low.max() / height, air.mean(), longest / fps]
    if T > 1:
        vel = np.diff(root, axis=0) * fps / height                 # body heights per second
        speed = np.linalg.norm(vel[:, :2], axis=1)
        f += [speed.mean(), speed.max(), max(vel[:, 2].max(), 0.0), max(-vel[:, 2].min(), 0.0)]
    else:
        f += [0.0, 0.0, 0.0, 0.0]
    up_z = G[:, 0, 2, 2]                                           # the pelvis's up axis, world z
    head = (pos[:, _idx("Head"), 2] - root[:, 2]) / height
    f += [up_z.mean(), up_z.min(), head.mean(), head.min()]
    rot = clip.rot
    if T > 1:
        turn = _relative_angles(rot[1:, 0], rot[:-1, 0]) * fps     # root, rad/s
        fwd = G[:, 0, :2, 1]                                       # the pelvis's forward axis
        yaw = np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))
        f += [turn.mean(), turn.max(), abs(np.diff(yaw)).mean() * fps]
        local = _relative_angles(rot[1:], rot[:-1]) * fps         # (T-1, 24) rad/s
        for names in _GROUPS.values():
            s = local[:, [_idx(n) for n in names]]
            f += [s.mean(), np.percentile(s, 95)]
    else:
        f += [0.0] * (3 + 2 * len(_GROUPS))
    rel = (pos - root[:, None, :]) / height
    hands = rel[:, [_idx("L_Hand"), _idx("R_Hand")]]
    feet = rel[:, [_idx("L_Toe"), _idx("R_Toe")]]
    reach = np.linalg.norm(hands[..., :2], axis=-1)
    spread = np.linalg.norm(pos[:, _idx("L_Ankle")] - pos[:, _idx("R_Ankle")], axis=-1) / height
    below = hands[..., 2].min(axis=1) < feet[..., 2].min(axis=1)
    f += [hands[..., 2].mean(), hands[..., 2].max(), feet[..., 2].mean(), feet[..., 2].max(),
          reach.max(), spread.max(), below.mean()]
    bend = _angles(rot)                                            # (T, 24): each joint's bend
    for base in _PAIRED:
        b = _pair_mean(bend, base)
        f += [b.mean(), b.std()]
    for name in _CENTRE:
        b = bend[:, _idx(name)]
        f += [b.mean(), b.std()]
    out = np.asarray(f, dtype=np.float64)
    assert out.shape == (len(FEATURES),), (out.shape, len(FEATURES))
    return out


def clips_features(clips: Sequence[Clip]) -> np.ndarray:
    """The feature vector of a set of clips: the mean of theirs (one clip: its own)."""
    if not clips:
        raise ValueError("no clips to encode")
    return np.mean([clip_features(c) for c in clips], axis=0)
