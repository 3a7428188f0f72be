"""Plausibility checks of a retargeted clip on a body, in numbers (for tests and the table
printed by ``scripts/motion_table.py``)."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from bodies import Humanoid
from controller.clip import Clip
from controller.kinematics import FOOT_SEGMENTS, joint_positions, limit_violations, lowest_points
from bodies.skeleton import JOINTS

STANCE_SPEED_M_S = 0.3
"""A foot slower than this for at least ``STANCE_MIN_FRAMES`` consecutive frames stands."""
STANCE_MIN_FRAMES = 3


@dataclass
class ClipCheck:
    name: str
    category: str
    frames: int
    within_limits: float            # fraction of frames with every hinge inside its range
    worst_hinges: dict[str, int]    # hinge -> frames outside its range (the worst few)
    stance_frames: int
    stance_foot_max_m: float        # highest lowest-foot-point over the stance frames
    lowest_point_m: float           # lowest point of the body over the clip
    root_speed_m_s: float           # mean horizontal speed of the pelvis
    pelvis_min_m: float
    pelvis_max_m: float
    airborne_frames: int            # frames with both feet above 3 cm

    def row(self) -> dict:
        return asdict(self)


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


def stance_mask(clip: Clip, humanoid: Humanoid, side: str) -> np.ndarray:
    """(T,) frames in which the ``side`` foot (ankle joint) stays put."""
    pos = joint_positions(clip, humanoid)[:, JOINTS.index(f"{side}_Ankle")]
    speed = np.linalg.norm(np.gradient(pos, axis=0), axis=1) * clip.fps
    return _runs(speed < STANCE_SPEED_M_S, STANCE_MIN_FRAMES)


def check_clip(clip: Clip, humanoid: Humanoid) -> ClipCheck:
    viol = limit_violations(clip, humanoid)
    any_out = np.any(np.stack(list(viol.values())), axis=0)
    worst = dict(sorted(((h, int(v.sum())) for h, v in viol.items() if v.any()), key=lambda x: -x[1])[:4])
    feet = {s: lowest_points(clip, humanoid, segments=(f"{s}_Ankle", f"{s}_Toe")) for s in "LR"}
    stance = {s: stance_mask(clip, humanoid, s) for s in "LR"}
    # a stance frame: the lower foot is the one standing still
    lower_is_left = feet["L"] <= feet["R"]
    standing = np.where(lower_is_left, stance["L"], stance["R"])
    stance_heights = np.minimum(feet["L"], feet["R"])[standing]
    horizontal = np.linalg.norm(clip.root_pos[-1, :2] - clip.root_pos[0, :2])
    return ClipCheck(
        name=clip.name, category=clip.category, frames=clip.n_frames,
        within_limits=float(1.0 - any_out.mean()), worst_hinges=worst,
        stance_frames=int(stance_heights.size),
        stance_foot_max_m=float(stance_heights.max()) if stance_heights.size else float("nan"),
        lowest_point_m=float(lowest_points(clip, humanoid).min()),
        root_speed_m_s=float(horizontal / clip.seconds) if clip.seconds > 0 else 0.0,
        pelvis_min_m=float(clip.root_pos[:, 2].min()), pelvis_max_m=float(clip.root_pos[:, 2].max()),
        airborne_frames=int(np.sum(np.minimum(feet["L"], feet["R"]) > 0.03)),
    )
