"""The BVH file format itself: ``parse_bvh`` reads a Biovision BVH file into ``BvhData``
(everything the file says, in its own units) and ``write_bvh`` writes one back.

A BVH file is a HIERARCHY (ROOT/JOINT blocks with an OFFSET from the parent in the file's length
unit, the CHANNELS that the MOTION rows carry for that joint, End Sites as leaf markers) and a
MOTION section (``Frames:``, ``Frame Time:`` in seconds, then one row of channel values per frame,
angles in degrees). The conventions used here, as the common readers (Blender, bvh11, fairmotion)
use them:
  * a joint's Euler channels compose in the order listed, about the joint's parent-aligned axes:
    ``Zrotation Xrotation Yrotation`` -> L = Rz(a1) Rx(a2) Ry(a3) (scipy's intrinsic ``"ZXY"``);
    the order is read per joint from the header, never assumed;
  * the rest positions are the zero-rotation pose, cumulative OFFSETs (a standing pose when the
    rest frames are aligned with the world; when they are turned onto the bones it is not, and
    ``controller.motion.rest_pose`` takes the rest from the data);
  * position channels (on the root, or on any joint) give the joint's translation from its parent.
    Files disagree on whether they replace the OFFSET (Blender, MotionBuilder) or add to it
    (Meredith & Maddock's description); ``_adds_offset`` decides per joint from frame 0;
  * ``Frame Time`` printed short (``.0083333``) is read as the 1/N it stands for (120 fps).

``BvhData`` keeps the hierarchy, End Sites and raw rows so that ``write_bvh`` can write a file
back exactly, or with another rotation order. What the skeleton means (which joint is the hip,
the unit, the up axis) is ``controller.motion.formats.bvh``'s business.
"""
from __future__ import annotations

import re
import warnings as _warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from controller.motion.source import MotionFormatError, SourceMotion, TextCursor, read_text_lines

_CHANNEL_NAMES = {f"{a}{k}".lower(): f"{a}{k}" for a in "XYZ" for k in ("position", "rotation")}
_KEYWORDS = {"HIERARCHY", "ROOT", "JOINT", "End", "OFFSET", "CHANNELS", "{", "}", "MOTION"}


# ------------------------------------------------------------------------------------ parsed file

@dataclass
class BvhData:
    """Everything a BVH file says, in its own units: lengths in file units, angles in degrees.

    Joint j's channels are the columns ``columns(j)`` of ``values``; ``end_sites`` are
    (joint index, OFFSET) pairs for the End Site blocks, kept for writing and for the height."""

    path: str
    joint_names: list[str]
    parents: list[int]                   # -1 for the root (joint 0); parents precede children
    offsets: np.ndarray                  # (J, 3) OFFSET from the parent joint, file units
    channels: list[tuple[str, ...]]      # per joint, e.g. ("Zrotation", "Xrotation", "Yrotation")
    end_sites: list[tuple[int, np.ndarray]]
    frame_time: float                    # seconds per frame (1/N where the header printed 1/N short)
    values: np.ndarray                   # (T, C) the MOTION rows: file units and degrees
    joint_lines: list[int] = field(default_factory=list)  # 1-based line of each ROOT/JOINT

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def n_frames(self) -> int:
        return int(self.values.shape[0])

    def columns(self, j: int) -> np.ndarray:
        """Indices into ``values``' columns of joint j's channels, in its listed order."""
        start = sum(len(c) for c in self.channels[:j])
        return np.arange(start, start + len(self.channels[j]))

    def local_rotations(self) -> np.ndarray:
        """(T, J, 4) each joint's rotation in its parent-aligned rest frame (scalar-last
        quaternions), from its Euler channels in their listed (intrinsic) order."""
        T, J = self.n_frames, len(self.joint_names)
        out = np.zeros((T, J, 4))
        out[..., 3] = 1.0
        groups: dict[str, list[tuple[int, list[int]]]] = {}  # Euler sequence -> (joint, columns)
        for j in range(J):
            rot = [(c[0], k) for c, k in zip(self.channels[j], self.columns(j)) if c.endswith("rotation")]
            if rot:
                groups.setdefault("".join(a for a, _ in rot), []).append((j, [k for _, k in rot]))
        for seq, members in groups.items():  # one scipy call per distinct order, all frames
            joints = [j for j, _ in members]
            angles = self.values[:, [k for _, cols in members for k in cols]]  # (T, n * len(seq))
            quat = Rotation.from_euler(seq, angles.reshape(T * len(joints), len(seq)),
                                       degrees=True).as_quat()  # uppercase: intrinsic
            out[:, joints] = quat.reshape(T, len(joints), 4)
        return out

    def local_translations(self) -> np.ndarray:
        """(T, J, 3) each joint's translation from its parent in the parent's frame, file units:
        the OFFSET, or the position channels (replacing or adding to it, see ``_adds_offset``)."""
        T, J = self.n_frames, len(self.joint_names)
        out = np.broadcast_to(self.offsets, (T, J, 3)).copy()
        for j in range(J):
            pos = [("XYZ".index(c[0]), k) for c, k in zip(self.channels[j], self.columns(j))
                   if c.endswith("position")]
            if not pos or T == 0:
                continue
            axes, cols = [a for a, _ in pos], [k for _, k in pos]
            vals = self.values[:, cols]
            base = self.offsets[j, axes] if _adds_offset(vals[0], self.offsets[j, axes]) else 0.0
            out[:, j, axes] = vals + base
        return out

    def rest_positions(self) -> np.ndarray:
        """(J, 3) world rest positions, file units: cumulative OFFSETs from the root's."""
        rest = np.zeros((len(self.joint_names), 3))
        for j, p in enumerate(self.parents):
            rest[j] = self.offsets[j] + (rest[p] if p >= 0 else 0.0)
        return rest

    def end_site_rest_positions(self) -> np.ndarray:
        """(E, 3) world rest positions of the End Sites, file units."""
        rest = self.rest_positions()
        return np.array([rest[j] + off for j, off in self.end_sites]).reshape(-1, 3)


def _adds_offset(first: np.ndarray, offset: np.ndarray) -> bool:
    """Whether position channels are displacements added to the OFFSET rather than the whole
    translation: true when frame 0's values lie nearer zero than the OFFSET (a zero OFFSET makes
    the two readings agree)."""
    off2 = float(offset @ offset)
    return off2 > 0.0 and float(first @ offset) < 0.5 * off2


# ----------------------------------------------------------------------------------- tokenising

_TOKEN = re.compile(r"[{}]|[^\s{}]+")


class _Tokens(TextCursor):
    """The hierarchy's tokens with their 1-based line numbers (braces are tokens of their own);
    items are (token, line)."""

    ends = "hierarchy ends"

    def __init__(self, path: Path, lines: list[str], stop: int) -> None:
        super().__init__(path, [(t, i + 1) for i in range(stop) for t in _TOKEN.findall(lines[i])],
                         max(stop, 1))

    def expect(self, word: str, what: str) -> int:
        tok, line = self.next(what)
        if tok != word:
            raise self.error(line, f"expected {word!r} in {what}, got {tok!r}")
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise self.error(line, f"{what}: {tok!r} is not a number") from None
        if not np.isfinite(value):
            raise self.error(line, f"{what}: {tok!r} is not finite")
        return value


# -------------------------------------------------------------------------------------- parsing

@dataclass
class _Block:
    joint: int          # joint index, or -1 for an End Site
    line: int           # where it opened
    offset: np.ndarray | None = None


def _parse_hierarchy(tokens: _Tokens) -> tuple[list[str], list[int], np.ndarray,
                                               list[tuple[str, ...]], list[tuple[int, np.ndarray]],
                                               list[int]]:
    """Names, parents, offsets, channels, End Sites and joint lines, read iteratively (deep
    hierarchies cannot overflow the stack)."""
    first = tokens.peek()
    if first is None or first[0] != "HIERARCHY":
        got = "nothing" if first is None else repr(first[0][:40])
        raise tokens.error(first[1] if first else 1, f"not a BVH file: expected 'HIERARCHY', got {got}")
    tokens.next("the header")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray | None] = []
    channels: list[tuple[str, ...]] = []
    lines: list[int] = []
    ends: list[tuple[int, np.ndarray]] = []
    stack: list[_Block] = []

    def open_joint(keyword_line: int, parent: int) -> None:
        name_parts = []
        while (nxt := tokens.peek()) is not None and nxt[1] == keyword_line and nxt[0] != "{":
            name_parts.append(tokens.next("a joint name")[0])
        if not name_parts:
            raise tokens.error(keyword_line, "joint without a name")
        name = " ".join(name_parts)
        if name in names:
            raise tokens.error(keyword_line, f"joint name {name!r} appears twice")
        tokens.expect("{", f"joint {name!r}")
        names.append(name)
        parents.append(parent)
        offsets.append(None)
        channels.append(())
        lines.append(keyword_line)
        stack.append(_Block(len(names) - 1, keyword_line))

    root_line = tokens.expect("ROOT", "the hierarchy")
    open_joint(root_line, -1)
    while stack:
        top = stack[-1]
        what = "an End Site" if top.joint < 0 else f"joint {names[top.joint]!r}"
        tok, line = tokens.next(what)
        if tok == "OFFSET":
            if top.offset is not None:
                raise tokens.error(line, f"second OFFSET in {what}")
            top.offset = np.array([tokens.number(f"OFFSET of {what}") for _ in range(3)])
            if top.joint >= 0:
                offsets[top.joint] = top.offset
        elif tok == "CHANNELS":
            if top.joint < 0:
                raise tokens.error(line, "CHANNELS inside an End Site")
            if channels[top.joint]:
                raise tokens.error(line, f"second CHANNELS line in {what}")
            channels[top.joint] = _channel_list(tokens, line, what)
        elif tok == "JOINT":
            if top.joint < 0:
                raise tokens.error(line, "JOINT inside an End Site")
            open_joint(line, top.joint)
        elif tok == "End":
            if top.joint < 0:
                raise tokens.error(line, "End Site inside an End Site")
            tokens.expect("Site", "an End Site")
            tokens.expect("{", "an End Site")
            stack.append(_Block(-1, line))
        elif tok == "}":
            if top.offset is None:
                raise tokens.error(line, f"{what} (from line {top.line}) has no OFFSET")
            stack.pop()
            if top.joint < 0:
                ends.append((stack[-1].joint, top.offset))
        elif tok == "ROOT":
            raise tokens.error(line, f"ROOT inside {what}: missing '}}'?")
        else:
            raise tokens.error(line, f"unexpected {tok[:40]!r} in {what}")
    extra = tokens.peek()
    if extra is not None:
        msg = ("a second ROOT: only one skeleton per file is supported" if extra[0] == "ROOT"
               else f"unexpected {extra[0][:40]!r} after the hierarchy")
        raise tokens.error(extra[1], msg)
    return names, parents, np.array(offsets), channels, ends, lines


def _channel_list(tokens: _Tokens, line: int, what: str) -> tuple[str, ...]:
    tok, nline = tokens.next(f"CHANNELS of {what}")
    if not (tok.isascii() and tok.isdigit()) or int(tok) > 6:
        raise tokens.error(nline, f"CHANNELS of {what}: count {tok!r} is not 0..6")
    out = []
    for _ in range(int(tok)):
        name, cline = tokens.next(f"CHANNELS of {what}")
        canon = _CHANNEL_NAMES.get(name.lower())
        if canon is None and name in _KEYWORDS:
            raise tokens.error(cline, f"CHANNELS of {what} lists {tok} channels but only "
                                      f"{len(out)} before {name!r}")
        if canon is None:
            raise tokens.error(cline, f"unknown channel {name[:40]!r} in {what} "
                                      "(want X/Y/Z position/rotation)")
        if canon in out:
            raise tokens.error(cline, f"channel {canon} listed twice in {what}")
        out.append(canon)
    return tuple(out)


_FRAMES = re.compile(r"^\s*Frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"^\s*Frame\s+Time\s*:\s*(\S*)\s*$", re.IGNORECASE)


def _snap_frame_time(token: str, value: float) -> float:
    """1/N seconds for the whole N whose rounding to the printed decimals is the token, when
    those decimals carry >= ~3 significant digits: headers print 1/120 s as ``.0083333``, which
    read literally is 120.0005 fps."""
    m = re.fullmatch(r"\+?\d*\.(\d+)", token)
    if m is None:
        return value
    half_ulp = 0.5 * 10.0 ** -len(m[1])
    n = round(1.0 / value)
    if n >= 1 and half_ulp / value <= 2e-3 and abs(1.0 / n - value) <= half_ulp * (1 + 1e-9):
        return 1.0 / n
    return value


def _next_nonblank(lines: list[str], i: int) -> int:
    while i < len(lines) and not lines[i].strip():
        i += 1
    return i


def _parse_motion(path: Path, lines: list[str], motion_line: int, n_channels: int
                  ) -> tuple[float, np.ndarray]:
    """Frame time (seconds) and the (T, C) rows after the MOTION line (0-based index)."""
    i = _next_nonblank(lines, motion_line + 1)
    m = _FRAMES.match(lines[i]) if i < len(lines) else None
    if m is None:
        raise MotionFormatError(path, "expected 'Frames: N' after MOTION", line=min(i, len(lines)) + 1)
    if not (m[1].isascii() and m[1].isdigit()):
        raise MotionFormatError(path, f"Frames: {m[1]!r} is not a whole number", line=i + 1)
    n_frames = int(m[1])
    i = _next_nonblank(lines, i + 1)
    m = _FRAME_TIME.match(lines[i]) if i < len(lines) else None
    if m is None:
        raise MotionFormatError(path, "expected 'Frame Time: seconds' after Frames",
                                line=min(i, len(lines)) + 1)
    try:
        frame_time = float(m[1])
    except ValueError:
        raise MotionFormatError(path, f"Frame Time {m[1]!r} is not a number", line=i + 1) from None
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise MotionFormatError(path, f"Frame Time {m[1]} s is not positive", line=i + 1)
    frame_time = _snap_frame_time(m[1], frame_time)

    rows: list[list[str]] = []
    row_lines: list[int] = []
    for k in range(i + 1, len(lines)):
        toks = lines[k].split()
        if not toks:
            continue
        if len(rows) == n_frames:
            raise MotionFormatError(path, f"more frame rows than 'Frames: {n_frames}'", line=k + 1)
        if len(toks) != n_channels:
            raise MotionFormatError(path, f"frame {len(rows)} has {len(toks)} values, the "
                                          f"hierarchy has {n_channels} channels", line=k + 1)
        rows.append(toks)
        row_lines.append(k + 1)
    if len(rows) < n_frames:
        raise MotionFormatError(path, f"'Frames: {n_frames}' but only {len(rows)} frame rows "
                                      "(truncated?)", line=len(lines))
    if n_frames == 0:
        return frame_time, np.zeros((0, n_channels))
    try:  # one vectorised conversion; only a failure walks the rows to name the line
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        values = None
    if values is None or not np.isfinite(values).all():
        for toks, line in zip(rows, row_lines):
            for t in toks:
                try:
                    ok = np.isfinite(float(t))
                except ValueError:
                    ok = False
                if not ok:
                    raise MotionFormatError(path, f"{t[:40]!r} is not a finite number", line=line)
    return frame_time, values


def parse_bvh(path: str | Path) -> BvhData:
    """Everything the BVH file at ``path`` says (file units, degrees, seconds); any malformed
    content raises ``MotionFormatError`` naming the file and the 1-based line."""
    path = Path(path)
    lines = read_text_lines(path, kind="BVH text")
    first = next(i for i, s in enumerate(lines) if s.strip())  # read_text_lines: not all blank
    if lines[first].split()[0] != "HIERARCHY":  # before tokenising what may be a big text file
        raise MotionFormatError(path, f"not a BVH file: expected 'HIERARCHY', got "
                                      f"{lines[first].split()[0][:40]!r}", line=first + 1)
    motion_idx = next((i for i, s in enumerate(lines) if s.strip() == "MOTION"), None)
    tokens = _Tokens(path, lines, len(lines) if motion_idx is None else motion_idx)
    names, parents, offsets, channels, ends, joint_lines = _parse_hierarchy(tokens)
    if motion_idx is None:
        raise MotionFormatError(path, "no MOTION section after the hierarchy", line=len(lines))
    n_channels = sum(len(c) for c in channels)
    if n_channels == 0:
        raise MotionFormatError(path, "the hierarchy has no channels", line=motion_idx + 1)
    frame_time, values = _parse_motion(path, lines, motion_idx, n_channels)
    return BvhData(path=str(path), joint_names=names, parents=parents, offsets=offsets,
                   channels=channels, end_sites=ends, frame_time=frame_time, values=values,
                   joint_lines=joint_lines)


# ------------------------------------------------------------------------------------ joint tree

class JointTree:
    """Parent/child/depth queries on a joint list whose parents precede their children."""

    def __init__(self, parents: list[int]) -> None:
        self.parents = parents
        self.children: list[list[int]] = [[] for _ in parents]
        self.depth = [0] * len(parents)
        for j, p in enumerate(parents):
            if p >= 0:
                self.children[p].append(j)
                self.depth[j] = self.depth[p] + 1

    def ancestors(self, j: int) -> list[int]:
        """Nearest first, root last."""
        out = []
        while self.parents[j] >= 0:
            j = self.parents[j]
            out.append(j)
        return out

    def descendants(self, j: int) -> list[int]:
        """Breadth first: shallower joints come first."""
        out, frontier = [], list(self.children[j])
        while frontier:
            out += frontier
            frontier = [c for f in frontier for c in self.children[f]]
        return out

    def lca(self, joints: list[int]) -> int:
        common = set([joints[0]] + self.ancestors(joints[0]))
        for j in joints[1:]:
            common &= set([j] + self.ancestors(j))
        return max(common, key=lambda k: self.depth[k])

    def path(self, top: int, bottom: int) -> list[int]:
        """Joints strictly below ``top`` down to and including ``bottom``."""
        chain = [bottom] + self.ancestors(bottom)
        return chain[:chain.index(top)][::-1] if top in chain else []


# -------------------------------------------------------------------------------------- writing

def _from_source(motion: SourceMotion, order: str) -> BvhData:
    """A BvhData in metres for a SourceMotion: OFFSETs from the rest positions, local rotations
    L_j = R_parent^-1 R_j, the root's path as displacements from its OFFSET (``_adds_offset``
    reads them so unless frame 0's root lies beyond 1.5x the rest root along the OFFSET)."""
    J = len(motion.joint_names)
    rest = np.asarray(motion.rest_positions, dtype=float)
    offsets = rest.copy()
    for j in range(1, J):
        offsets[j] = rest[j] - rest[motion.parents[j]]
    glob = np.asarray(motion.global_rotations, dtype=float)
    local = glob.copy()
    for j in range(1, J):
        local[:, j] = (Rotation.from_quat(glob[:, motion.parents[j]]).inv()
                       * Rotation.from_quat(glob[:, j])).as_quat()
    channels = [("Xposition", "Yposition", "Zposition")] + [()] * (J - 1)
    leaves = [j for j in range(J) if j not in set(motion.parents)]
    data = BvhData(path=motion.path, joint_names=list(motion.joint_names),
                   parents=list(motion.parents), offsets=offsets, channels=channels,
                   end_sites=[(j, np.zeros(3)) for j in leaves], frame_time=1.0 / motion.fps,
                   values=np.asarray(motion.root_positions, dtype=float) - offsets[0])
    return _with_rotations(data, local, order)


def _with_rotations(data: BvhData, local: np.ndarray, order: str) -> BvhData:
    """``data`` with every joint's rotation channels replaced by ``order`` Euler angles
    (degrees) of ``local`` (T, J, 4); position channels keep their values, listed first."""
    cols, channels = [], []
    T = local.shape[0]
    for j, chans in enumerate(data.channels):
        pos_k = [k for c, k in zip(chans, data.columns(j)) if c.endswith("position")]
        pos_c = [c for c in chans if c.endswith("position")]
        with _warnings.catch_warnings():  # gimbal lock: angles still reproduce the rotation
            _warnings.simplefilter("ignore", UserWarning)
            angles = Rotation.from_quat(local[:, j]).as_euler(order, degrees=True)
        cols.append(np.hstack([data.values[:, pos_k].reshape(T, -1), angles]))
        channels.append(tuple(pos_c) + tuple(f"{a}rotation" for a in order))
    return BvhData(path=data.path, joint_names=list(data.joint_names), parents=list(data.parents),
                   offsets=data.offsets.copy(), channels=channels, end_sites=list(data.end_sites),
                   frame_time=data.frame_time, values=np.hstack(cols))


def write_bvh(path: str | Path, motion: BvhData | SourceMotion, *,
              rotation_order: str | None = None, digits: int = 10) -> Path:
    """Write ``motion`` as a BVH file and return its path.

    A BvhData is written in its own units with its own channels, or, given ``rotation_order``
    (e.g. "ZXY"), with every joint's rotation channels in that order (same rotations). A
    SourceMotion is written in metres, root ``Xposition Yposition Zposition`` plus rotation
    channels in ``rotation_order`` (default "ZXY"). ``digits``: significant digits per value."""
    path = Path(path)
    if rotation_order is not None:
        rotation_order = rotation_order.upper()
        if sorted(rotation_order) != ["X", "Y", "Z"]:
            raise ValueError(f"rotation order {rotation_order!r} is not a permutation of XYZ")
    if isinstance(motion, SourceMotion):
        data = _from_source(motion, rotation_order or "ZXY")
    else:
        data = motion
        if rotation_order is not None:
            data = _with_rotations(data, data.local_rotations(), rotation_order)
    tree = JointTree(data.parents)
    ends: dict[int, list[np.ndarray]] = {}
    for j, off in data.end_sites:
        ends.setdefault(j, []).append(off)
    num = f"%.{digits}g"
    out = ["HIERARCHY"]

    def offset_line(pad: str, off: np.ndarray) -> str:
        return f"{pad}OFFSET " + " ".join(num % v for v in off)

    # Iterative pre-order walk: BVH's columns follow the joints' order in the text, so the
    # rows are reordered to match when the joints were not listed depth first.
    order: list[int] = []
    stack: list[tuple[int, bool]] = [(0, False)]
    while stack:
        j, closing = stack.pop()
        pad = "\t" * tree.depth[j]
        if closing:
            for off in ends.get(j, []):
                out += [f"{pad}\tEnd Site", f"{pad}\t{{", offset_line(pad + "\t\t", off), f"{pad}\t}}"]
            out.append(f"{pad}}}")
            continue
        order.append(j)
        out += [f"{pad}{'ROOT' if j == 0 else 'JOINT'} {data.joint_names[j]}", f"{pad}{{",
                offset_line(pad + "\t", data.offsets[j]),
                f"{pad}\tCHANNELS {len(data.channels[j])} {' '.join(data.channels[j])}".rstrip()]
        stack.append((j, True))
        stack += [(c, False) for c in reversed(tree.children[j])]
    values = data.values[:, np.concatenate([data.columns(j) for j in order]).astype(int)]
    out += ["MOTION", f"Frames: {data.n_frames}", f"Frame Time: {data.frame_time!r}"]
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(out) + "\n")
        np.savetxt(fh, values, fmt=num, delimiter=" ")
    return path
