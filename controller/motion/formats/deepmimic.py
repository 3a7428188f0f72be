"""DeepMimic motion files (``humanoid3d_*.txt``): JSON with ``Frames``, 44 floats a frame.

A frame: duration (s), root position (3, m), root rotation, then in the character's order
chest, neck, right hip, right knee, right ankle, right shoulder, right elbow, left hip, left
knee, left ankle, left shoulder, left elbow — spherical joints as quaternions (w, x, y, z),
knees and elbows as one angle (rad) about their +Z axis (the character's right). Y is up, the
character faces +X. Some quaternions are not unit length (sideflip: 0.897-1.011): normalised.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from controller.motion.source import MotionFormatError, NotMotionFile, SourceMotion, chain_globals

# The humanoid3d character's joints, parents and attach offsets (m), from its character file.
_JOINTS = ["root", "chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder",
           "right_elbow", "right_wrist", "left_hip", "left_knee", "left_ankle", "left_shoulder",
           "left_elbow", "left_wrist"]
_PARENTS = [-1, 0, 1, 0, 3, 4, 1, 6, 7, 0, 9, 10, 1, 12, 13]
_OFFSETS = np.array([
    [0, 0, 0], [0, 0.236151, 0], [0, 0.223894, 0], [0, 0, 0.084887], [0, -0.421546, 0],
    [0, -0.40987, 0], [-0.02405, 0.2435, 0.18311], [0, -0.274788, 0], [0, -0.258947, 0],
    [0, 0, -0.084887], [0, -0.421546, 0], [0, -0.40987, 0], [-0.02405, 0.2435, -0.18311],
    [0, -0.274788, 0], [0, -0.258947, 0],
])
# Per-frame layout after the duration and root position: (joint, number of values).
_LAYOUT = [("root", 4), ("chest", 4), ("neck", 4), ("right_hip", 4), ("right_knee", 1),
           ("right_ankle", 4), ("right_shoulder", 4), ("right_elbow", 1), ("left_hip", 4),
           ("left_knee", 1), ("left_ankle", 4), ("left_shoulder", 4), ("left_elbow", 1)]
FRAME_WIDTH = 1 + 3 + sum(n for _, n in _LAYOUT)  # 44

JOINT_MAP = {
    "Pelvis": "root", "Spine2": "chest", "Neck": "neck",
    "R_Hip": "right_hip", "R_Knee": "right_knee", "R_Ankle": "right_ankle",
    "R_Shoulder": "right_shoulder", "R_Elbow": "right_elbow", "R_Wrist": "right_wrist",
    "L_Hip": "left_hip", "L_Knee": "left_knee", "L_Ankle": "left_ankle",
    "L_Shoulder": "left_shoulder", "L_Elbow": "left_elbow", "L_Wrist": "left_wrist",
}
"""The chest joint sits 0.24 m above the root, where our Spine2 is; the neck moves the head."""


def _rest_positions() -> np.ndarray:
    pos = np.zeros((len(_JOINTS), 3))
    for j in range(1, len(_JOINTS)):
        pos[j] = pos[_PARENTS[j]] + _OFFSETS[j]
    return pos


def read_deepmimic(path: str | Path) -> SourceMotion:
    """Parse a DeepMimic motion file into a ``SourceMotion`` (frame rate from the durations)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except UnicodeDecodeError:
        raise MotionFormatError(path, "not a text file") from None
    except json.JSONDecodeError as err:
        raise MotionFormatError(path, f"not valid JSON ({err.msg})", line=err.lineno) from None
    except ValueError as err:            # an integer past Python's digit limit
        raise MotionFormatError(path, f"not valid JSON ({err})") from None
    except RecursionError:
        raise MotionFormatError(path, "not valid JSON (nested too deeply)") from None
    except OSError as err:
        raise MotionFormatError(path, f"cannot read ({err})") from None
    if isinstance(data, dict) and "Skeleton" in data and "Frames" not in data:
        raise NotMotionFile(f"{path}: a DeepMimic character file, not motion")
    if not isinstance(data, dict) or "Frames" not in data:
        raise MotionFormatError(path, "no 'Frames' list: not a DeepMimic motion file")
    frames = data["Frames"]
    if not isinstance(frames, list) or not frames:
        raise MotionFormatError(path, "'Frames' is empty")
    for k, row in enumerate(frames):
        if not isinstance(row, list) or len(row) != FRAME_WIDTH:
            got = len(row) if isinstance(row, list) else type(row).__name__
            raise MotionFormatError(path, f"expected {FRAME_WIDTH} values, got {got}", frame=k)
    try:
        arr = np.array(frames, dtype=np.float64)
    except (TypeError, ValueError):
        raise MotionFormatError(path, "frames hold values that are not numbers") from None
    except OverflowError:                # an integer too large for a float
        raise MotionFormatError(path, "a value is not finite (too large for a float)") from None
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        raise MotionFormatError(path, "a value is not finite", frame=int(bad[0]))
    durations = arr[:, 0]
    # The last frame's duration is often 0 (it ends the clip): use the others.
    usable = durations[:-1] if len(durations) > 1 else durations
    if np.any(usable <= 0):
        raise MotionFormatError(path, "frame duration is not positive", frame=int(np.flatnonzero(usable <= 0)[0]))
    fps = float(1.0 / np.median(usable))

    T = len(arr)
    local = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (T, len(_JOINTS), 1))
    col = 4
    for joint, n in _LAYOUT:
        j = _JOINTS.index(joint)
        if n == 4:
            q = arr[:, col:col + 4]
            with np.errstate(over="ignore"):
                norm = np.linalg.norm(q, axis=1)
            bad = np.flatnonzero(~(norm >= 1e-6) | ~np.isfinite(norm))
            if bad.size:
                raise MotionFormatError(path, f"{joint} rotation has length {norm[bad[0]]:g}, not a "
                                        "rotation", frame=int(bad[0]))
            local[:, j] = Rotation.from_quat(q / norm[:, None], scalar_first=True).as_quat()
        else:
            local[:, j] = Rotation.from_rotvec(arr[:, col:col + 1] * np.array([0.0, 0.0, 1.0])).as_quat()
        col += n
    name = path.stem
    return SourceMotion(
        name=name, path=str(path), fmt="deepmimic", fps=fps, joint_names=list(_JOINTS),
        parents=list(_PARENTS), rest_positions=_rest_positions(),
        global_rotations=chain_globals(local, _PARENTS), root_positions=arr[:, 1:4].copy(),
        up_axis="y", joint_map=dict(JOINT_MAP),
        category_hint=name[len("humanoid3d_"):] if name.startswith("humanoid3d_") else None,
        fps_from="frame durations", rest_pose={"source": "zero pose"},
    ).validate()
