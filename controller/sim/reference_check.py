"""How physically valid a reference clip is on a body, in numbers (``evo-design motion check``).

The clip is posed kinematically on the body frame by frame (``kinematics.clip_qpos``, the root
path as stored: an imported clip is stored for the base body) and measured as the simulation
would meet it:

- **penetration**: per frame, the deepest interpenetration (mm) between two segments that the
  model lets collide, found by MuJoCo's own collision (``mj_kinematics`` + ``mj_collision`` on
  the posed model: its exclude list, contype/conaffinity and parent-child filter are the ones
  the simulation uses); floor contacts are left out. Per clip: the maximum over frames, the
  95th percentile over frames (a frame with no penetration counts 0) and the worst pair.
- **floor penetration**: how deep (mm) a segment other than the feet goes under the floor
  (the lowest point of its hull), the maximum over frames, and which segment (a clip is
  grounded on its feet, so they never do).
- **joint-limit excess**: how far (deg) a hinge angle of the reference goes past the model's
  joint range (the angles ``clip_qpos`` sets), the maximum over frames and hinges and which
  hinge. The import projects every pose into the limits (``joint_limits.py``), so an imported
  clip's excess is numerical noise unless it was imported with ``--no-limits``.
- **stance foot height**: over the frames in which the lower foot stands
  (``contacts.standing_frames``), that foot's lowest point above the floor (mm): median and max.
- **scene**: the clip stands on something that is not the floor (a climbing frame, a box): its
  lowest point stays above ``SCENE_HEIGHT_M`` for longer than ``SCENE_MIN_S`` without a break
  (``controller.motion.scene``, the rule the import flags scene clips by), measured here on the
  given body.

A record measures a clip as given (``cleaned`` False, ``moved_mm`` 0, ``before`` the same
penetration figures), or, given the clip ``before`` cleaning too (``motion check
--clean-contacts``: ``importing.clean_contacts``, the import's cleaning step), the cleaned clip
with ``before`` the figures of the clip as imported and ``moved_mm``/``moved_max_mm`` what the
cleaning cost: the mean over frames, and the largest frame, of the mean distance its 24 joints
moved.

This module sits in ``controller.sim`` rather than ``controller.motion`` because the clip cache
key hashes every module under ``controller/motion/`` (``library._code_signature``): a new
module there would re-import every cached clip.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Sequence

import mujoco
import numpy as np

from bodies import JOINTS, Humanoid
from controller.motion.clip import Clip
from controller.motion.contacts import standing_frames
from controller.motion.kinematics import FOOT_SEGMENTS, clip_qpos, hinge_angles, lowest_points
from controller.motion.scene import SCENE_MIN_S, scene_stretch

LIMIT_FRAME_DEG = 1.0
"""A frame counts as past the limits (``joint_limit_frames``) when a hinge passes by more."""
PENETRATING_MM = 1.0
"""A frame counts as penetrating (``penetrating_frames``) when its deepest overlap passes this."""


@dataclass(frozen=True)
class Penetration:
    """Per frame of a posed clip: the deepest segment-segment interpenetration and its pair."""
    depth_m: np.ndarray            # (T,) metres, 0 where no two segments overlap
    pair: list[str | None]         # (T,) "A-B" body names of the deepest pair (joint order), or None

    def summary(self) -> dict:
        """max_penetration_mm, p95_penetration_mm (over frames), worst_pair, worst_frame and
        penetrating_frames (frames deeper than ``PENETRATING_MM``)."""
        depth_mm = self.depth_m * 1000.0
        if depth_mm.size == 0:
            return {"max_penetration_mm": 0.0, "p95_penetration_mm": 0.0,
                    "worst_pair": None, "worst_frame": None, "penetrating_frames": 0}
        t = int(np.argmax(depth_mm))
        return {"max_penetration_mm": round(float(depth_mm[t]), 2),
                "p95_penetration_mm": round(float(np.percentile(depth_mm, 95)), 2),
                "worst_pair": self.pair[t] if depth_mm[t] > 0 else None,
                "worst_frame": t if depth_mm[t] > 0 else None,
                "penetrating_frames": int(np.sum(depth_mm > PENETRATING_MM))}


def _pair_name(model: mujoco.MjModel, b1: int, b2: int) -> str:
    a, b = sorted((b1, b2))                          # body ids follow the joint order
    return f"{model.body(a).name}-{model.body(b).name}"


def penetrations(qpos: np.ndarray, model: mujoco.MjModel) -> Penetration:
    """The deepest self-interpenetration of ``model`` posed at each row of ``qpos`` (T, nq), by
    MuJoCo's collision detection (the model's own contact filters; the world body, i.e. the
    floor, left out)."""
    qpos = np.atleast_2d(np.asarray(qpos, dtype=float))
    if qpos.shape[1] != model.nq:
        raise ValueError(f"qpos has {qpos.shape[1]} columns, the model has nq = {model.nq}")
    data = mujoco.MjData(model)
    body = model.geom_bodyid
    depth = np.zeros(len(qpos))
    pair: list[str | None] = [None] * len(qpos)
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        n = data.ncon
        if n == 0:
            continue
        dist = data.contact.dist[:n]
        geoms = data.contact.geom[:n]
        b1, b2 = body[geoms[:, 0]], body[geoms[:, 1]]
        self_contact = (b1 != 0) & (b2 != 0) & (dist < 0.0)
        if not self_contact.any():
            continue
        k = int(np.argmin(np.where(self_contact, dist, np.inf)))
        depth[t] = -float(dist[k])
        pair[t] = _pair_name(model, int(b1[k]), int(b2[k]))
    return Penetration(depth_m=depth, pair=pair)


def floor_penetration(clip: Clip, humanoid: Humanoid) -> tuple[float, str | None]:
    """How deep (m) a segment other than the feet goes under the floor over the clip's frames
    (the lowest point of its hull), and which segment (None when none does)."""
    worst, segment = 0.0, None
    for joint in JOINTS:
        if joint in FOOT_SEGMENTS:
            continue
        depth = -float(lowest_points(clip, humanoid, segments=(joint,)).min())
        if depth > worst:
            worst, segment = depth, joint
    return worst, segment


def joint_limit_excess(clip: Clip, humanoid: Humanoid) -> tuple[float, str | None, np.ndarray]:
    """The largest excess (deg) of a hinge angle of ``clip`` past ``humanoid``'s joint range
    (over frames and hinges), that hinge (None when every angle is inside), and (T,) the
    per-frame maximum excess, deg."""
    m = humanoid.model
    per_frame = np.zeros(clip.n_frames)
    worst, worst_hinge = 0.0, None
    for hinge, angle in hinge_angles(clip).items():
        lo, hi = m.jnt_range[m.joint(hinge).id]
        excess = np.degrees(np.maximum(np.maximum(lo - angle, angle - hi), 0.0))
        per_frame = np.maximum(per_frame, excess)
        if excess.size and excess.max() > worst:
            worst, worst_hinge = float(excess.max()), hinge
    return worst, worst_hinge, per_frame


@dataclass
class ReferenceCheck:
    """One clip's figures (see the module docstring); lengths in mm, angles in deg, times in s."""
    name: str
    source: str
    category: str
    frames: int
    seconds: float
    cleaned: bool                           # False: measured as given, no cleaning
    moved_mm: float                         # mean joint displacement cleaning caused: 0 uncleaned
    max_penetration_mm: float
    p95_penetration_mm: float
    worst_pair: str | None                  # "L_Wrist-Spine1": the deepest pair
    worst_frame: int | None
    penetrating_frames: int                 # frames deeper than PENETRATING_MM
    joint_limit_excess_deg: float
    joint_limit_hinge: str | None
    joint_limit_frames: int                 # frames with a hinge past by over LIMIT_FRAME_DEG
    stance_frames: int
    stance_foot_median_mm: float | None     # None: no foot ever stands
    stance_foot_max_mm: float | None
    high_stretch_s: float                   # longest stretch with the lowest point > SCENE_HEIGHT_M
    scene: bool
    before: dict = field(default_factory=dict)   # penetration of the clip as imported
    moved_max_mm: float = 0.0               # the frame cleaning moved most: its mean joint move
    floor_penetration_mm: float = 0.0       # deepest a segment other than the feet goes under the floor
    floor_segment: str | None = None        # ... which one (None: none does)

    def row(self) -> dict:
        return asdict(self)


def _moved(clip: Clip, before: Clip, humanoid: Humanoid) -> np.ndarray:
    """(T,) mean distance (m) the 24 joints of each frame moved from ``before`` to ``clip``."""
    m = humanoid.model
    d = mujoco.MjData(m)
    out = np.empty(clip.n_frames)
    for t, (q0, q1) in enumerate(zip(clip_qpos(before, humanoid), clip_qpos(clip, humanoid))):
        d.qpos[:] = q0
        mujoco.mj_kinematics(m, d)
        x0 = d.xpos[1:].copy()
        d.qpos[:] = q1
        mujoco.mj_kinematics(m, d)
        out[t] = np.linalg.norm(d.xpos[1:] - x0, axis=1).mean()
    return out


def check_reference(clip: Clip, humanoid: Humanoid, *, before: Clip | None = None) -> ReferenceCheck:
    """``clip`` measured on ``humanoid``; ``before``: the same clip before cleaning (same
    frames), whose penetration goes in ``before`` and its distance in ``moved_mm``."""
    pen = penetrations(clip_qpos(clip, humanoid), humanoid.model).summary()
    floor, floor_segment = floor_penetration(clip, humanoid)
    if before is not None:
        if before.n_frames != clip.n_frames:
            raise ValueError(f"{clip.name}: {before.n_frames} frames before cleaning, {clip.n_frames} after")
        old = penetrations(clip_qpos(before, humanoid), humanoid.model).summary()
        old["floor_penetration_mm"] = round(floor_penetration(before, humanoid)[0] * 1000.0, 2)
        moved = _moved(clip, before, humanoid) * 1000.0
    else:
        old, moved = {**pen, "floor_penetration_mm": round(floor * 1000.0, 2)}, np.zeros(1)
    excess, hinge, excess_per_frame = joint_limit_excess(clip, humanoid)
    standing, low = standing_frames(clip, humanoid)
    stance_mm = low[standing] * 1000.0
    stretch_s, _ = scene_stretch(clip, humanoid)
    return ReferenceCheck(
        name=clip.name, source=str(clip.source), category=clip.category, frames=clip.n_frames,
        seconds=round(clip.seconds, 3), cleaned=before is not None,
        moved_mm=round(float(moved.mean()), 2), moved_max_mm=round(float(moved.max()), 2),
        max_penetration_mm=pen["max_penetration_mm"], p95_penetration_mm=pen["p95_penetration_mm"],
        worst_pair=pen["worst_pair"], worst_frame=pen["worst_frame"],
        penetrating_frames=pen["penetrating_frames"],
        joint_limit_excess_deg=round(excess, 3), joint_limit_hinge=hinge,
        joint_limit_frames=int(np.sum(excess_per_frame > LIMIT_FRAME_DEG)),
        stance_frames=int(standing.sum()),
        stance_foot_median_mm=round(float(np.median(stance_mm)), 1) if stance_mm.size else None,
        stance_foot_max_mm=round(float(stance_mm.max()), 1) if stance_mm.size else None,
        high_stretch_s=round(stretch_s, 3), scene=bool(stretch_s > SCENE_MIN_S),
        before={k: old[k] for k in ("max_penetration_mm", "p95_penetration_mm", "worst_pair",
                                    "floor_penetration_mm")},
        floor_penetration_mm=round(floor * 1000.0, 2), floor_segment=floor_segment,
    )


def aggregate(checks: Sequence[ReferenceCheck], failed: Sequence[dict] = ()) -> dict:
    """The batch in one object: clips, failed (each ``{"spec", "error"}``), median and p95 over
    clips of max_penetration_mm, the 5 worst clips by it (with their pairs), the scene clips and
    the largest joint-limit excess (deg, with clip and hinge); for cleaned clips also the same
    median and p95 before cleaning and moved_mm's median and worst clip."""
    peaks = np.array([c.max_penetration_mm for c in checks], dtype=float)
    cleaned = bool(checks) and all(c.cleaned for c in checks)
    worst = sorted(checks, key=lambda c: -c.max_penetration_mm)[:5]
    limit = max(checks, key=lambda c: c.joint_limit_excess_deg, default=None)
    return {
        "clips": len(checks),
        "failed": list(failed),
        "cleaned": cleaned,
        "median_max_penetration_mm": round(float(np.median(peaks)), 2) if peaks.size else None,
        "p95_max_penetration_mm": round(float(np.percentile(peaks, 95)), 2) if peaks.size else None,
        "worst": [{"clip": c.name, "max_penetration_mm": c.max_penetration_mm,
                   "pair": c.worst_pair, "frame": c.worst_frame} for c in worst],
        "scene": [c.name for c in checks if c.scene],
        "floor_penetration_clips": sum(1 for c in checks if c.floor_penetration_mm > PENETRATING_MM),
        "max_floor_penetration_mm": max((c.floor_penetration_mm for c in checks), default=None),
        "max_joint_limit_excess_deg": None if limit is None else limit.joint_limit_excess_deg,
        "joint_limit_excess_at": None if limit is None or limit.joint_limit_hinge is None
        else {"clip": limit.name, "hinge": limit.joint_limit_hinge},
        **(_cleaning_summary(checks) if cleaned else {}),
    }


def _cleaning_summary(checks: Sequence[ReferenceCheck]) -> dict:
    before = np.array([c.before["max_penetration_mm"] for c in checks], dtype=float)
    moved = np.array([c.moved_mm for c in checks], dtype=float)
    most = max(checks, key=lambda c: c.moved_mm)
    floor = [c.before.get("floor_penetration_mm", 0.0) for c in checks]
    return {"before": {"median_max_penetration_mm": round(float(np.median(before)), 2),
                       "p95_max_penetration_mm": round(float(np.percentile(before, 95)), 2),
                       "floor_penetration_clips": sum(1 for f in floor if f > PENETRATING_MM),
                       "max_floor_penetration_mm": max(floor)},
            "median_moved_mm": round(float(np.median(moved)), 2),
            "worst_moved": {"clip": most.name, "moved_mm": most.moved_mm,
                            "moved_max_mm": most.moved_max_mm}}
