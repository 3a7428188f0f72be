"""Foot contacts of a clip on a body: which frames a foot stands, and the ground correction
that puts standing feet on the floor.

A foot stands while its ankle moves slower than ``STANCE_SPEED_M_S`` for at least
``STANCE_MIN_FRAMES`` frames in a row; in a frame where the lower foot stands, that foot should
touch z = 0. Joint angles retargeted onto other proportions do not keep that by themselves
(mocap floors drift too: CMU 02_01's rises 6 cm over the walk), so the root height is corrected
frame by frame: by the standing foot's height where one stands within ``MAX_PLANT_M`` of the
floor, interpolated in between, and never so far that a foot, or a body lying on the floor,
goes below it.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from bodies import Humanoid
from bodies.skeleton import JOINTS
from controller.motion.clip import Clip
from controller.motion.foot_ik import lower_foot
from controller.motion.kinematics import joint_positions, lowest_points

STANCE_SPEED_M_S = 0.3
STANCE_MIN_FRAMES = 3
SMOOTH_FRAMES = 5
_BODY_WITHOUT_HANDS = tuple(n for n in JOINTS if not n.endswith(("_Wrist", "_Hand")))
IK_MIN_GAP_M = 0.005
"""A standing foot left higher than this once the clip is lowered gets its leg bent down."""
MAX_PLANT_M = 0.15
"""A standing foot higher than this above the floor stands on something else (a platform, a
step): those frames keep their height."""
"""Width of the moving average applied to the root correction (frames at 30 Hz)."""


def _runs(mask: np.ndarray, min_len: int) -> np.ndarray:
    """``mask`` with runs shorter than ``min_len`` cleared."""
    out = np.zeros_like(mask)
    start = None
    for t, v in enumerate(np.append(mask, False)):
        if v and start is None:
            start = t
        elif not v and start is not None:
            if t - start >= min_len:
                out[start:t] = True
            start = None
    return out


def stance_masks(clip: Clip, humanoid: Humanoid) -> dict[str, np.ndarray]:
    """Per side ("L", "R"), (T,) frames in which that foot's ankle stays put."""
    pos = joint_positions(clip, humanoid)
    out = {}
    for side in "LR":
        ankle = pos[:, JOINTS.index(f"{side}_Ankle")]
        speed = np.linalg.norm(np.gradient(ankle, axis=0), axis=1) * clip.fps if clip.n_frames > 1 \
            else np.zeros(1)
        out[side] = _runs(speed < STANCE_SPEED_M_S, STANCE_MIN_FRAMES)
    return out


def foot_heights(clip: Clip, humanoid: Humanoid) -> dict[str, np.ndarray]:
    """Per side, (T,) height of the foot's lowest point (ankle and toe hulls), metres."""
    return {s: lowest_points(clip, humanoid, segments=(f"{s}_Ankle", f"{s}_Toe")) for s in "LR"}


def standing_frames(clip: Clip, humanoid: Humanoid) -> tuple[np.ndarray, np.ndarray]:
    """(T,) mask of frames in which the lower foot stands, and (T,) the lower foot's height."""
    standing, low, _ = _lower_foot_stance(clip, humanoid)
    return standing, low


def _lower_foot_stance(clip: Clip, humanoid: Humanoid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``standing_frames`` and (T,) the frames in which the left foot is the lower one."""
    feet, stance = foot_heights(clip, humanoid), stance_masks(clip, humanoid)
    left_lower = feet["L"] <= feet["R"]
    return np.where(left_lower, stance["L"], stance["R"]), np.minimum(feet["L"], feet["R"]), left_lower


PLANT_PASSES = 3
"""Planting moves feet, which can bring a standing foot that was above ``MAX_PLANT_M`` (a
rising mocap floor) under it; a second pass plants those too."""


def plant_feet(clip: Clip, humanoid: Humanoid) -> Clip:
    """The clip with its root height corrected, and where that is not enough the standing leg
    bent (``controller.motion.foot_ik``), so that standing feet touch the floor (see the module
    docstring); a clip in which no foot ever stands is returned unchanged."""
    for _ in range(PLANT_PASSES):
        clip = _plant_once(clip, humanoid)
    return clip


def _plant_once(clip: Clip, humanoid: Humanoid) -> Clip:
    standing, low, left_lower = _lower_foot_stance(clip, humanoid)
    standing &= low <= MAX_PLANT_M
    if not standing.any():
        return clip
    t = np.arange(clip.n_frames)
    offset = np.interp(t, t[standing], low[standing])
    if clip.n_frames >= SMOOTH_FRAMES:
        pad = SMOOTH_FRAMES // 2
        padded = np.pad(offset, pad, mode="edge")
        offset = np.convolve(padded, np.ones(SMOOTH_FRAMES) / SMOOTH_FRAMES, mode="valid")
    offset[standing] = low[standing]  # standing feet touch exactly; the rest is smoothed
    # never push a foot, nor a body lying on the floor, through it (hands aside: see ground())
    body = lowest_points(clip, humanoid, segments=_BODY_WITHOUT_HANDS)
    offset = np.minimum(offset, np.minimum(low, body))
    root = clip.root_pos.copy()
    root[:, 2] -= offset
    planted = replace(clip, root_pos=root, meta=dict(clip.meta))
    # where the body reached the floor first, the standing leg bends down the rest of the way
    gap = np.where(standing, low - offset, 0.0)
    if gap.max() <= IK_MIN_GAP_M:
        return planted
    for side, lower in (("L", left_lower), ("R", ~left_lower)):
        drop = np.where(lower & (gap > IK_MIN_GAP_M), gap, 0.0)
        if drop.any():
            planted = lower_foot(planted, humanoid, side=side, drop_m=_taper(drop))
    return planted


def _taper(drop: np.ndarray) -> np.ndarray:
    """``drop`` (m, >= 0) eased in and out over ``SMOOTH_FRAMES`` around its runs, exact inside
    them, so a bent leg does not snap back in one frame."""
    if drop.size < SMOOTH_FRAMES:
        return drop
    pad = SMOOTH_FRAMES // 2
    smooth = np.convolve(np.pad(drop, pad, mode="edge"), np.ones(SMOOTH_FRAMES) / SMOOTH_FRAMES,
                         mode="valid")
    return np.where(drop > 0, drop, smooth)
