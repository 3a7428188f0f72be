"""One clip type for every motion format: root path and 24 local joint rotations on our skeleton.

World: +Z up, the ground is z = 0, metres. ``rot[t, i]`` is joint i's rotation relative to its
parent's frame (the root's: relative to the world), unit quaternions (w, x, y, z), identity = the
T-pose with every body frame aligned with the world. ``root_pos[t]`` is the pelvis joint.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from bodies.skeleton import JOINTS, mirror_name

CONTROL_FPS = 30.0
"""The controller's rate: every clip is resampled to it."""

CLIP_FORMAT_VERSION = 1
_MIRROR_INDEX = np.array([JOINTS.index(mirror_name(n)) for n in JOINTS])


@dataclass
class Clip:
    """A retargeted motion clip (see the module docstring for frames and units)."""

    name: str
    category: str
    fps: float
    root_pos: np.ndarray          # (T, 3) metres
    rot: np.ndarray               # (T, 24, 4) local quaternions, w x y z
    source: str = ""              # the file it came from
    source_fps: float = 0.0       # the rate it was captured at
    leg_length: float = 0.0       # hip-to-ankle length (m) of the body the root path is scaled for
    mirrored: bool = False
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.root_pos = np.asarray(self.root_pos, dtype=np.float64)
        self.rot = np.asarray(self.rot, dtype=np.float64)
        T = self.root_pos.shape[0] if self.root_pos.ndim else 0
        if self.root_pos.shape != (T, 3) or self.rot.shape != (T, len(JOINTS), 4):
            raise ValueError(f"clip {self.name!r}: root_pos {self.root_pos.shape} and rot "
                             f"{self.rot.shape} must be (T, 3) and (T, 24, 4)")
        if T < 1:
            raise ValueError(f"clip {self.name!r} has no frames")

    @property
    def n_frames(self) -> int:
        return int(self.root_pos.shape[0])

    @property
    def seconds(self) -> float:
        return (self.n_frames - 1) / self.fps if self.n_frames > 1 else 0.0

    def rotations(self, joint: int | None = None) -> Rotation:
        """scipy Rotations of all frames (flattened T*24), or of one joint over time."""
        q = self.rot if joint is None else self.rot[:, joint]
        return Rotation.from_quat(q.reshape(-1, 4), scalar_first=True)

    # ---- file round trip ----------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """An ``.npz`` with at least name, category, fps, root_pos (T,3), rot (T,24,4) wxyz;
        ``meta`` as a JSON string (numpy numbers as Python ones)."""
        np.savez_compressed(
            path, name=self.name, category=self.category, fps=self.fps,
            root_pos=self.root_pos, rot=self.rot, joints=np.array(JOINTS), source=self.source,
            source_fps=self.source_fps, leg_length=self.leg_length, mirrored=self.mirrored,
            meta=json.dumps(self.meta, default=_json_number), format_version=CLIP_FORMAT_VERSION,
        )

    @classmethod
    def load(cls, path: str | Path) -> "Clip":
        """A clip ``save`` wrote. One that is not (a missing array: KeyError; wrong shapes or
        types, non-finite numbers, rotations that are not unit quaternions, a frame rate that
        is not positive: ValueError or TypeError) raises, naming the file."""
        with np.load(path, allow_pickle=False) as z:
            if "joints" in z and np.asarray(z["joints"]).reshape(-1).tolist() != list(JOINTS):
                raise ValueError(f"{path}: joints are not the 24 SMPL joints in SMPL order")
            clip = cls(name=str(z["name"]), category=str(z["category"]), fps=float(z["fps"]),
                       root_pos=z["root_pos"], rot=z["rot"],
                       source=str(z["source"]) if "source" in z else "",
                       source_fps=float(z["source_fps"]) if "source_fps" in z else float(z["fps"]),
                       leg_length=float(z["leg_length"]) if "leg_length" in z else 0.0,
                       mirrored=bool(z["mirrored"]) if "mirrored" in z else False,
                       meta=_meta(z["meta"], path) if "meta" in z else {})
        if not (np.isfinite(clip.fps) and clip.fps > 0):
            raise ValueError(f"{path}: frame rate {clip.fps!r} is not positive")
        if not (np.isfinite(clip.root_pos).all() and np.isfinite(clip.rot).all()):
            raise ValueError(f"{path}: root positions or rotations are not finite")
        error = float(np.abs(np.linalg.norm(clip.rot, axis=-1) - 1.0).max())
        if error > 1e-3:
            raise ValueError(f"{path}: rotations are not unit quaternions (a length is off by {error:.3g})")
        return clip


def mirror(clip: Clip) -> Clip:
    """The left-right mirror image (reflection x -> -x of our world, whose +X is the body's
    left): L and R joints swap, each rotation (w, x, y, z) becomes (w, x, -y, -z). Applied twice
    it gives the clip back."""
    rot = clip.rot[:, _MIRROR_INDEX] * np.array([1.0, 1.0, -1.0, -1.0])
    root = clip.root_pos * np.array([-1.0, 1.0, 1.0])
    name = clip.name[: -len("_mirror")] if clip.mirrored and clip.name.endswith("_mirror") else clip.name + "_mirror"
    return replace(clip, name=name, root_pos=root, rot=rot, mirrored=not clip.mirrored, meta=dict(clip.meta))


def resample(clip: Clip, fps: float = CONTROL_FPS) -> Clip:
    """The clip at ``fps``: slerp of every joint, linear root path, from t = 0 to the last
    source frame (no extrapolation)."""
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    T = clip.n_frames
    if T == 1 or fps == clip.fps:
        return replace(clip, fps=float(fps) if T == 1 else clip.fps)
    src_t = np.arange(T) / clip.fps
    n = int(np.floor(src_t[-1] * fps + 1e-9)) + 1
    t = np.minimum(np.arange(n) / fps, src_t[-1])
    rot = np.empty((n, len(JOINTS), 4))
    for j in range(len(JOINTS)):
        slerp = Slerp(src_t, clip.rotations(j))
        rot[:, j] = slerp(t).as_quat(scalar_first=True)
    root = np.stack([np.interp(t, src_t, clip.root_pos[:, k]) for k in range(3)], axis=1)
    return replace(clip, fps=float(fps), root_pos=root, rot=canonical_sign(rot), meta=dict(clip.meta))


def canonical_sign(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) w-first with w >= 0 (the same rotations, one sign)."""
    return np.where(q[..., :1] < 0, -q, q)


def _json_number(value):
    """``json.dumps``'s fallback for ``Clip.meta``: numpy scalars and arrays as Python values."""
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    raise TypeError(f"clip meta holds a {type(value).__name__}, which a clip file cannot store")


def _meta(raw: np.ndarray, path: str | Path) -> dict:
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: meta is not JSON ({err})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: meta is a {type(meta).__name__}, not an object")
    return meta
