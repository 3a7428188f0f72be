"""A clip prepared as the reference for one body: MuJoCo positions and velocities and every
body's world position, rotation and velocity per frame (what the environment's features,
rewards and metrics compare against).

The body-independent part (hinge angles, world rotations, velocities of the angles) is
``ClipPose``; a body changes the root path (scaled by leg length and grounded over the whole
clip, ``fitted_root``) and the joint positions. Training references are built for an
episode's window of frames only (``make_reference(..., start, stop)``): a long clip's full
reference costs ~3 KB per frame, too much to keep for hundreds of clips and bodies.
"""
from __future__ import annotations

import math

from dataclasses import dataclass, replace

import numpy as np

from bodies import Humanoid
from bodies.skeleton import JOINTS, PARENTS
from controller.motion.clip import Clip
from controller.motion.kinematics import fit_to_body, global_matrices, hinge_angles
from controller.sim.per_clip import PerClip
from controller.motion.vecmath import wrap_angle


def _frame_diff(x: np.ndarray, fps: float) -> np.ndarray:
    """Per-frame rate of change (central differences, one-sided at the ends), x's unit/s."""
    if len(x) < 2:
        return np.zeros_like(x)
    return np.gradient(x, axis=0) * fps


@dataclass(frozen=True)
class ClipPose:
    """The body-independent part of a clip: hinge angles (T, 69) in the humanoid's actuator
    order, their velocities (rad/s), world rotations (T, 24, 3, 3), root angular velocity in
    the root's frame (T, 3) rad/s."""

    clip: Clip
    hinges: list[str]
    angles: np.ndarray
    angle_vel: np.ndarray
    rotations: np.ndarray
    root_ang_vel: np.ndarray

    @classmethod
    def of(cls, clip: Clip) -> "ClipPose":
        by_hinge = hinge_angles(clip)
        hinges = list(by_hinge)
        angles = np.stack([by_hinge[h] for h in hinges], axis=1)
        if clip.n_frames > 1:
            step = wrap_angle(np.diff(angles, axis=0))
            unwrapped = np.concatenate([angles[:1], angles[:1] + np.cumsum(step, axis=0)])
            angle_vel = _frame_diff(unwrapped, clip.fps)
            root = clip.rotations(0)
            rel = (root[:-1].inv() * root[1:]).as_rotvec() * clip.fps   # local frame, forward
            root_w = np.concatenate([rel, rel[-1:]])
            root_w[1:-1] = 0.5 * (rel[:-1] + rel[1:])
        else:
            angle_vel = np.zeros_like(angles)
            root_w = np.zeros((1, 3))
        return cls(clip=clip, hinges=hinges, angles=angles, angle_vel=angle_vel,
                   rotations=global_matrices(clip.rot), root_ang_vel=root_w)

    def window(self, lo: int, hi: int, root_pos: np.ndarray) -> "ClipPose":
        """Frames ``lo:hi`` with the clip's root path replaced by ``root_pos`` (the whole
        clip's, fitted to a body). Velocities are the whole clip's (central differences), so
        a window's inner frames match ``of`` on the window padded by one frame."""
        clip = replace(self.clip, root_pos=root_pos[lo:hi], rot=self.clip.rot[lo:hi],
                       meta=dict(self.clip.meta))
        return ClipPose(clip=clip, hinges=self.hinges, angles=self.angles[lo:hi],
                        angle_vel=self.angle_vel[lo:hi], rotations=self.rotations[lo:hi],
                        root_ang_vel=self.root_ang_vel[lo:hi])


_POSES = PerClip()
"""``ClipPose.of`` per clip object, for the process: a pose is body-independent and costs
time per frame that every episode reset would otherwise pay again."""


def clip_pose(clip: Clip) -> ClipPose:
    """The whole clip's ``ClipPose``, computed once per clip object in this process."""
    return _POSES.get(clip, None, lambda: ClipPose.of(clip))


@dataclass(frozen=True)
class Reference:
    """A clip on one body: ``qpos`` (T, nq), ``qvel`` (T, nv), and per body in SMPL order
    world positions ``xpos`` (T, 24, 3) m, rotations ``xmat`` (T, 24, 3, 3) and linear
    velocities ``xvel`` (T, 24, 3) m/s. Frames at the clip's rate (30 Hz)."""

    name: str
    category: str
    fps: float
    qpos: np.ndarray
    qvel: np.ndarray
    xpos: np.ndarray
    xmat: np.ndarray
    xvel: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.qpos.shape[0])


def fitted_root(clip: Clip, humanoid: Humanoid) -> np.ndarray:
    """(T, 3) the clip's root path on ``humanoid``: scaled by leg length, grounded (m)."""
    return fit_to_body(clip, humanoid).root_pos


def make_reference(clip: Clip, humanoid: Humanoid, *, start: int = 0, stop: int | None = None,
                   root_pos: np.ndarray | None = None) -> Reference:
    """Frames ``start:stop`` of ``clip`` as the reference for ``humanoid``; ``root_pos`` is the
    whole clip's ``fitted_root`` on that body if already known. Velocities at the window's
    edges use the neighbouring frames where the clip has them."""
    T_all = clip.n_frames
    stop = T_all if stop is None else min(stop, T_all)
    if not 0 <= start < stop:
        raise ValueError(f"frames {start}:{stop} are not a window of {clip.name!r} ({T_all} frames)")
    lo, hi = max(start - 1, 0), min(stop + 1, T_all)
    root = fitted_root(clip, humanoid) if root_pos is None else root_pos
    ref = _reference(clip_pose(clip).window(lo, hi, root), humanoid)
    keep = slice(start - lo, start - lo + (stop - start))
    return Reference(name=ref.name, category=ref.category, fps=ref.fps, qpos=ref.qpos[keep],
                     qvel=ref.qvel[keep], xpos=ref.xpos[keep], xmat=ref.xmat[keep],
                     xvel=ref.xvel[keep])


def _reference(pose: ClipPose, humanoid: Humanoid) -> Reference:
    """``pose``'s clip as it stands (root path already fitted) on ``humanoid``."""
    clip = pose.clip
    m = humanoid.model
    T = clip.n_frames
    qpos = np.tile(m.qpos0, (T, 1))
    qvel = np.zeros((T, m.nv))
    qpos[:, 0:3] = clip.root_pos
    qpos[:, 3:7] = clip.rot[:, 0]
    qadr = np.array([m.joint(h).qposadr[0] for h in pose.hinges])
    vadr = np.array([m.joint(h).dofadr[0] for h in pose.hinges])
    qpos[:, qadr] = pose.angles
    qvel[:, vadr] = pose.angle_vel
    qvel[:, 0:3] = _frame_diff(clip.root_pos, clip.fps)
    qvel[:, 3:6] = pose.root_ang_vel
    rest = humanoid.geometry.joints
    G = pose.rotations
    xpos = np.empty((T, len(JOINTS), 3))
    xpos[:, 0] = clip.root_pos
    for i in range(1, len(JOINTS)):
        p = PARENTS[i]
        xpos[:, i] = xpos[:, p] + G[:, p] @ (rest[i] - rest[p])
    return Reference(name=clip.name, category=clip.category, fps=clip.fps, qpos=qpos, qvel=qvel,
                     xpos=xpos, xmat=G, xvel=_frame_diff(xpos, clip.fps))


def heading_yaw(root_xmat: np.ndarray) -> np.ndarray:
    """Yaw (rad about +Z) of root orientations (..., 3, 3): the character's heading. Our body
    faces -Y in the T-pose, so the heading turns -Y onto the root's forward axis."""
    fwd_x, fwd_y = -root_xmat[..., 0, 1], -root_xmat[..., 1, 1]
    return np.arctan2(fwd_x, -fwd_y)


def heading_frames(root_xmat: np.ndarray) -> np.ndarray:
    """(..., 3, 3) heading frames of root orientations (..., 3, 3): ``yaw_matrix(heading_yaw)``
    without trigonometry (this runs every control step; one matrix takes a scalar path,
    cheaper than the array one)."""
    if root_xmat.ndim == 2:
        c, s = float(root_xmat[1, 1]), -float(root_xmat[0, 1])
        n = math.hypot(c, s)
        c, s = (c / n, s / n) if n > 0.0 else (1.0, 0.0)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    c, s = root_xmat[..., 1, 1], -root_xmat[..., 0, 1]
    n = np.hypot(c, s)
    flat = n == 0.0                      # facing straight up or down: no heading, use yaw 0
    n = np.where(flat, 1.0, n)
    c, s = np.where(flat, 1.0, c / n), s / n
    H = np.zeros(np.shape(c) + (3, 3))
    H[..., 0, 0], H[..., 0, 1], H[..., 1, 0], H[..., 1, 1], H[..., 2, 2] = c, -s, s, c, 1.0
    return H


def yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about +Z by ``yaw`` rad."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros(np.shape(yaw) + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = 1.0
    return out
