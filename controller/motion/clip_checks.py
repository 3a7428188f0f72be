"""Plausibility checks of a retargeted clip on a body, in numbers (for tests and the table
printed by ``scripts/motion_table.py``)."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from bodies import Humanoid
from controller.motion.clip import Clip
from controller.motion.contacts import foot_heights, standing_frames
from controller.motion.kinematics import limit_violations, lowest_points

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


def check_clip(clip: Clip, humanoid: Humanoid) -> ClipCheck:
    viol = limit_violations(clip, humanoid)
    any_out = np.any(np.stack(list(viol.values())), axis=0)
    worst = dict(sorted(((h, int(v.sum())) for h, v in viol.items() if v.any()), key=lambda x: -x[1])[:4])
    feet = foot_heights(clip, humanoid)
    standing, low = standing_frames(clip, humanoid)
    stance_heights = low[standing]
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
