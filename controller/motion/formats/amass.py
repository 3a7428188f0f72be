"""AMASS ``.npz`` motions (SMPL / SMPL-H / SMPL-X parameters): ``poses`` (T, 72 | 156 | 165)
or ``root_orient`` + ``pose_body``, ``trans`` (T, 3) metres, ``mocap_framerate``.

AMASS's world is +Z up; ``root_orient`` carries SMPL's canonical frame (+Y up, faces +Z, left
+X) into it, and every local rotation is an axis-angle in canonical axes, so the SMPL rest pose
(the T-pose) lies in the world with its up along +Y. The first 22 joints (and, for plain SMPL,
joints 22-23) are our skeleton's own. No SMPL model ships here, so the rest skeleton is our
base body's T-pose scaled to SMPL's mean leg length; ``betas`` are not used.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from bodies.skeleton import JOINTS, PARENTS
from controller.motion.source import MotionFormatError, SourceMotion, chain_globals, read_npz

SMPL_MEAN_LEG_M = 0.78
"""Hip-to-knee plus knee-to-ankle of SMPL's mean body (approximate), metres."""

_CANONICAL_FROM_OURS = Rotation.from_euler("x", -90, degrees=True)


def _rest_positions() -> np.ndarray:
    from controller.motion.kinematics import leg_length
    from controller.motion.retarget import default_body

    ours = default_body().geometry.joints
    ours = (ours - ours[0]) * (SMPL_MEAN_LEG_M / leg_length(ours))
    return _CANONICAL_FROM_OURS.apply(ours)


def _key(z: dict, *names: str):
    for n in names:
        if n in z:
            return z[n]
    return None


def read_amass(path: str | Path) -> SourceMotion:
    """Parse an AMASS ``.npz`` into a ``SourceMotion`` on the 24 SMPL joints."""
    path = Path(path)
    z = read_npz(path)
    try:
        poses = _key(z, "poses")
        if poses is None:
            root, body = _key(z, "root_orient"), _key(z, "pose_body")
            if root is None or body is None:
                raise MotionFormatError(path, f"no 'poses' (or 'root_orient' + 'pose_body') array; has {sorted(z)}")
            poses = np.concatenate([np.asarray(root, float), np.asarray(body, float)], axis=1)
        trans = _key(z, "trans")
        fps = _key(z, "mocap_framerate", "mocap_frame_rate")
        if trans is None:
            raise MotionFormatError(path, "no 'trans' array")
        if fps is None:
            raise MotionFormatError(path, "no 'mocap_framerate' (frames per second)")
        poses = np.asarray(poses, dtype=np.float64)
        trans = np.asarray(trans, dtype=np.float64)
        fps = np.asarray(fps, dtype=np.float64)
        if fps.size != 1:
            raise MotionFormatError(path, f"'mocap_framerate' holds {fps.size} numbers, expected one")
        fps = float(fps.reshape(-1)[0])
    except MotionFormatError:
        raise
    except (ValueError, TypeError) as err:
        raise MotionFormatError(path, f"unreadable array ({err})") from None
    if poses.ndim != 2 or poses.shape[1] < 66 or poses.shape[1] % 3:
        raise MotionFormatError(path, f"'poses' has shape {poses.shape}, expected (T, 72), (T, 156) or (T, 165)")
    if trans.shape != (poses.shape[0], 3):
        raise MotionFormatError(path, f"'trans' has shape {trans.shape}, expected ({poses.shape[0]}, 3)")
    T = poses.shape[0]
    n_body = 24 if poses.shape[1] == 72 else 22
    local = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (T, len(JOINTS), 1))
    aa = poses[:, : 3 * n_body].reshape(T, n_body, 3)
    bad = np.flatnonzero(~np.isfinite(aa).all(axis=(1, 2)) | ~np.isfinite(trans).all(axis=1))
    if bad.size:
        raise MotionFormatError(path, "non-finite pose or translation", frame=int(bad[0]))
    with np.errstate(over="ignore", invalid="ignore"):
        quats = Rotation.from_rotvec(aa.reshape(-1, 3)).as_quat().reshape(T, n_body, 4)
    bad = np.flatnonzero(~np.isfinite(quats).all(axis=(1, 2)))
    if bad.size:           # an axis-angle too long to have a length (e.g. 1e300 rad)
        raise MotionFormatError(path, "a pose axis-angle is too large to be a rotation",
                                frame=int(bad[0]))
    local[:, :n_body] = quats
    rest = _rest_positions()
    joint_map = {n: n for n in JOINTS[:n_body]}
    return SourceMotion(
        name=path.stem, path=str(path), fmt="amass", fps=fps, joint_names=list(JOINTS),
        parents=list(PARENTS), rest_positions=rest, global_rotations=chain_globals(local, list(PARENTS)),
        root_positions=trans + rest[0], up_axis="z", joint_map=joint_map, fps_from="header",
        rest_pose={"source": "zero pose"},
    ).validate()


def write_amass(path: str | Path, *, poses: np.ndarray, trans: np.ndarray, fps: float,
                betas: np.ndarray | None = None) -> None:
    """Write an ``.npz`` in AMASS's layout (used by tests to make small real-layout files)."""
    np.savez(path, poses=np.asarray(poses, float), trans=np.asarray(trans, float),
             mocap_framerate=np.float64(fps), betas=np.zeros(16) if betas is None else betas,
             gender=np.array("neutral"))
