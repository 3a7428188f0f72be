"""What every motion importer hands to the retargeter: a motion on its own skeleton.

The contract, shared by the DeepMimic, BVH, ASF/AMC and AMASS importers:
  * everything is in the source's own world axes (``up_axis`` says which is up), in metres;
  * ``rest_positions`` are the joints' world positions in the source's rest pose, the pose in
    which every joint rotation is the identity (BVH offsets, an ASF's bone directions, the
    DeepMimic character's attach points). The retargeter needs it to be a standing human; a
    rig whose zero-rotation pose is not one is re-based on a standing frame of its own
    (``rebase_rest``, chosen by ``controller.motion.rest_pose.stand``);
  * ``global_rotations[t, j]`` is the world-frame rotation that carries joint j's rest-pose
    frame to frame t, so that for any joint c below j:
        x_c(t) = x_j(t) + R_j(t) (rest_c - rest_j)          (``source_fk`` computes this)
    For a chain of local rotations in world-aligned rest frames (BVH, DeepMimic, SMPL) it is
    the product R_root R_1 ... R_j; for ASF/AMC it is the product of C M C^-1 per bone;
  * ``root_positions[t]`` is joint 0's world position;
  * ``joint_map`` names, for each SMPL joint the source has, the source joint that plays it;
    SMPL joints the source lacks stay at rest, and source joints not in the map fold into
    their mapped ancestor (their rotations are inside the global rotations anyway).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from bodies.errors import InputError


class MotionFormatError(InputError):
    """A motion file that cannot be read; the message names the file (and line or frame)."""

    def __init__(self, path: str | Path, message: str, *, line: int | None = None,
                 frame: int | None = None) -> None:
        where = str(path)
        if line is not None:
            where += f", line {line}"
        if frame is not None:
            where += f", frame {frame}"
        super().__init__(f"{where}: {message}")
        self.path = str(path)
        self.line = line
        self.frame = frame


def read_text_lines(path: str | Path, *, kind: str = "text", keep_final_empty: bool = False) -> list[str]:
    """The file's lines (1-based line N is element N-1), any newline convention; unreadable,
    empty and binary files raise ``MotionFormatError`` naming the file (and line).
    ``keep_final_empty`` keeps the empty line after a final newline (the ASF/AMC parser reports
    "file ends" there)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise MotionFormatError(path, f"cannot read file: {err.strerror or err}") from None
    if not data.strip():
        raise MotionFormatError(path, "empty file", line=1)
    nul = data.find(b"\0")
    if nul >= 0:
        raise MotionFormatError(path, f"binary data, not a {kind} file",
                                line=data.count(b"\n", 0, nul) + 1)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")  # old exporters (HDM05 headers say "f\xfcr Bonn"); never fails
    # not splitlines(): it also splits on form feeds etc., which editors do not count as lines
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    if lines[-1] == "" and not keep_final_empty:
        lines = lines[:-1]  # a final newline ends the last line
    return lines


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` (no pickles), read now. A broken archive raises
    ``MotionFormatError`` naming the file: numpy and zipfile report damage with a dozen
    exception types (BadZipFile, EOFError, zlib.error, SyntaxError from a mangled array
    header, ValueError, ...), so any failure to decode counts."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {name: z[name] for name in z.files}
    except Exception as err:  # noqa: BLE001 - see the docstring
        raise MotionFormatError(path, f"not a readable .npz ({type(err).__name__}: "
                                f"{str(err)[:200]})") from None


class TextCursor:
    """Items of a text file (lines or tokens), each with its 1-based line number, read one at
    a time; running out, or a bad item, is a ``MotionFormatError`` naming the file and line."""

    ends = "file ends"

    def __init__(self, path: str | Path, items: list, last_line: int) -> None:
        self.path = path
        self.items = items
        self.pos = 0
        self.last_line = last_line

    def peek(self):
        return self.items[self.pos] if self.pos < len(self.items) else None

    def next(self, what: str):
        item = self.peek()
        if item is None:
            raise MotionFormatError(self.path, f"{self.ends} inside {what} (truncated?)",
                                    line=self.last_line)
        self.pos += 1
        return item

    def error(self, line: int, message: str) -> MotionFormatError:
        return MotionFormatError(self.path, message, line=line)


class NotMotionFile(Exception):
    """A file in a motion folder that is not motion (README, licence, ASF, CSV index, the
    DeepMimic character file): skipped and counted as skipped, never as failed."""


@dataclass
class SourceMotion:
    """A motion on its own skeleton, in its own world axes, metres (see the module docstring)."""

    name: str
    path: str
    fmt: str                          # "deepmimic" | "bvh" | "amc" | "amass"
    fps: float                        # the file's own frame rate, frames per second
    joint_names: list[str]
    parents: list[int]                # -1 for the root (joint 0)
    rest_positions: np.ndarray        # (J, 3) metres
    global_rotations: np.ndarray      # (T, J, 4) scipy quaternions, scalar last (x, y, z, w)
    root_positions: np.ndarray        # (T, 3) metres
    up_axis: str                      # "y" or "z"
    joint_map: dict[str, str]         # SMPL joint name -> source joint name
    category_hint: str | None = None  # a category the file itself implies, if any
    warnings: list[str] = field(default_factory=list)
    fps_from: str = "file"            # where ``fps`` came from: "header" (BVH Frame Time, AMC
    # :SAMPLES-PER-SECOND, AMASS mocap_framerate), "frame durations" (DeepMimic), "name" (an
    # HDM05 name's _120), "default" (an AMC that states no rate: 120 assumed), "file" (other)
    rest_pose: dict = field(default_factory=dict)  # how the rest pose was found (``rest_pose.stand``)

    @property
    def n_frames(self) -> int:
        return int(self.global_rotations.shape[0])

    def validate(self) -> "SourceMotion":
        """Shapes, finiteness and the map, checked early with errors naming the file."""
        J = len(self.joint_names)
        if len(self.parents) != J or self.parents[0] != -1:
            raise MotionFormatError(self.path, "skeleton: joint 0 must be the only root")
        if any(not (-1 < p < j) for j, p in enumerate(self.parents) if j > 0):
            raise MotionFormatError(self.path, "skeleton: every parent must precede its child")
        if self.rest_positions.shape != (J, 3):
            raise MotionFormatError(self.path, f"rest positions have shape {self.rest_positions.shape}, expected ({J}, 3)")
        T = self.global_rotations.shape[0]
        if T < 1:
            raise MotionFormatError(self.path, "no frames")
        if self.global_rotations.shape != (T, J, 4) or self.root_positions.shape != (T, 3):
            raise MotionFormatError(self.path, "rotations or root positions do not match the skeleton")
        for name, arr in (("rotation", self.global_rotations), ("root position", self.root_positions)):
            bad = np.flatnonzero(~np.isfinite(arr.reshape(T, -1)).all(axis=1))
            if bad.size:
                raise MotionFormatError(self.path, f"non-finite {name}", frame=int(bad[0]))
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise MotionFormatError(self.path, f"frame rate {self.fps!r} is not positive")
        unknown = [s for s in self.joint_map.values() if s not in self.joint_names]
        if unknown:
            raise MotionFormatError(self.path, f"joint map names joints the skeleton lacks: {unknown}")
        for need in ("Pelvis", "L_Hip", "R_Hip", "L_Knee", "L_Ankle"):
            if need not in self.joint_map:
                raise MotionFormatError(self.path, f"no source joint plays SMPL's {need}")
        if self.joint_map["Pelvis"] != self.joint_names[0]:
            raise MotionFormatError(self.path, "the source root must play SMPL's Pelvis")
        if self.up_axis not in ("y", "z"):
            raise MotionFormatError(self.path, f"up axis {self.up_axis!r}, expected 'y' or 'z'")
        return self


def source_fk(motion: SourceMotion) -> np.ndarray:
    """(T, J, 3) world positions of every source joint (the contract's FK)."""
    T, J = motion.n_frames, len(motion.joint_names)
    pos = np.empty((T, J, 3))
    pos[:, 0] = motion.root_positions
    rots = [Rotation.from_quat(motion.global_rotations[:, j]) for j in range(J)]
    for j in range(1, J):
        p = motion.parents[j]
        pos[:, j] = pos[:, p] + rots[p].apply(motion.rest_positions[j] - motion.rest_positions[p])
    return pos


def chain_globals(local: np.ndarray, parents: list[int]) -> np.ndarray:
    """Global rotations (T, J, 4) from local ones (T, J, 4) in world-aligned rest frames
    (scalar-last quaternions): R_j = R_parent(j) L_j."""
    T, J = local.shape[:2]
    out = np.empty_like(local)
    out[:, 0] = local[:, 0]
    for j in range(1, J):
        out[:, j] = (Rotation.from_quat(out[:, parents[j]]) * Rotation.from_quat(local[:, j])).as_quat()
    return out


def rebase_rest(motion: SourceMotion, frame: int) -> SourceMotion:
    """The same motion with frame ``frame``'s pose as its rest pose: the rest positions become
    that frame's joint positions (shifted so that the root keeps its rest position) and every
    global rotation is taken relative to that frame's, R'_j(t) = R_j(t) R_j(frame)^-1. The
    contract's FK gives the same positions at every frame (rest'_c - rest'_p =
    R_p(frame) (rest_c - rest_p)), and R'_j(frame) is the identity. This is how a rig whose
    zero-rotation pose is not a standing one (rest frames turned onto the bones, as Maya,
    MotionBuilder and iClone bake them) gets a standing rest: rotations from that rest no
    longer depend on how the frames were baked."""
    if not 0 <= frame < motion.n_frames:
        raise IndexError(f"frame {frame} outside 0..{motion.n_frames - 1}")
    return rebase_on_pose(motion, motion.global_rotations[frame])


def rebase_on_pose(motion: SourceMotion, rotations: np.ndarray) -> SourceMotion:
    """The same motion with the pose whose global rotations (from the current rest) are
    ``rotations`` (J, 4) as its rest pose, as ``rebase_rest`` does for a frame's pose: rest
    positions are that pose's joint positions (the root kept at its rest position) and every
    global rotation becomes R_j(t) P_j^-1. The FK of every frame is unchanged."""
    rotations = np.asarray(rotations, dtype=float)
    J = len(motion.joint_names)
    if rotations.shape != (J, 4):
        raise ValueError(f"rotations have shape {rotations.shape}, expected ({J}, 4)")
    pose = replace(motion, global_rotations=rotations[None], root_positions=motion.root_positions[:1])
    pos = source_fk(pose)[0]
    ref = Rotation.from_quat(rotations)           # (J,)
    glob = Rotation.from_quat(motion.global_rotations.reshape(-1, 4))
    rebased = glob * Rotation.from_quat(np.tile(ref.inv().as_quat(), (motion.n_frames, 1)))
    return replace(motion, rest_positions=pos - pos[0] + motion.rest_positions[0],
                   global_rotations=rebased.as_quat().reshape(motion.global_rotations.shape),
                   warnings=list(motion.warnings))


def turn_world(motion: SourceMotion, turn: Rotation, up_axis: str) -> SourceMotion:
    """The same motion in world axes turned by ``turn`` (x' = turn x): rest and root positions
    turned, global rotations conjugated (R' = turn R turn^-1), with ``up_axis`` the axis that
    is up in the turned world. A file whose up is -Y, -Z or +-X is brought to +Y or +Z so."""
    T, J = motion.n_frames, len(motion.joint_names)
    glob = Rotation.from_quat(motion.global_rotations.reshape(-1, 4))
    turned = turn * glob * turn.inv()
    return replace(motion, rest_positions=turn.apply(motion.rest_positions),
                   root_positions=turn.apply(motion.root_positions),
                   global_rotations=turned.as_quat().reshape(T, J, 4), up_axis=up_axis,
                   warnings=list(motion.warnings))
