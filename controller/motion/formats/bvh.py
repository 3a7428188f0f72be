"""Biovision BVH motion read into a ``SourceMotion``, and written back.

A BVH file is a HIERARCHY (ROOT/JOINT blocks with an OFFSET from the parent in the file's length
unit, the CHANNELS that the MOTION rows carry for that joint, End Sites as leaf markers) and a
MOTION section (``Frames:``, ``Frame Time:`` in seconds, then one row of channel values per frame,
angles in degrees). The conventions used here, as the common readers (Blender, bvh11, fairmotion)
use them:
  * a joint's Euler channels compose in the order listed, about the joint's parent-aligned axes:
    ``Zrotation Xrotation Yrotation`` -> L = Rz(a1) Rx(a2) Ry(a3) (scipy's intrinsic ``"ZXY"``);
    the order is read per joint from the header, never assumed;
  * every rest frame is aligned with the world, so the world rotation of joint j is the product
    of the locals down the chain (``chain_globals``) and the rest positions are cumulative OFFSETs;
  * position channels (on the root, or on any joint) give the joint's translation from its parent.
    Files disagree on whether they replace the OFFSET (Blender, MotionBuilder) or add to it
    (Meredith & Maddock's description); ``_adds_offset`` decides per joint from frame 0;
  * the length unit is inferred from the skeleton's size (a stature estimate from the leg's bone
    lengths, see ``LEG_TO_STATURE``), the up axis from the rest pose's feet-to-head direction;
  * ``Frame Time`` printed short (``.0083333``) is read as the 1/N it stands for (120 fps), and a
    lone T-pose frame 0 that some CMU conversions carry is dropped (``reference_frame_jump``).

``parse_bvh`` keeps everything the file says (``BvhData``: hierarchy, End Sites, raw rows) so
that ``write_bvh`` can write it back exactly, or with another rotation order; ``bvh_to_source``
turns it into the importers' contract and ``read_bvh`` does both.
"""
from __future__ import annotations

import re
import warnings as _warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from controller.motion.source import (MotionFormatError, SourceMotion, TextCursor, chain_globals,
                               read_text_lines, source_fk)

CMU_UNIT = 0.056444
"""Metres per CMU BVH length unit (the ASF's inch/0.45, per the CMU FAQ)."""

UNIT_CANDIDATES: tuple[tuple[float, str], ...] = (
    (1.0, "metres"), (0.01, "centimetres"), (0.001, "millimetres"), (0.0254, "inches"),
    (CMU_UNIT, "CMU units (x0.056444)"),
)
"""Metres per file unit that ``read_bvh`` chooses between when no ``scale`` is given."""

HEIGHT_RANGE_M = (1.4, 2.0)
"""A standing adult's height, metres."""

LEG_TO_STATURE = 0.49
"""Hip-knee-ankle length / standing height of an adult (SMPL's and our default body's 0.49).
The unit is chosen by this stature estimate rather than by the rest pose's extent: skeletons
miss the soles and often the head top, and CMU's BVH drops the thorax length (02_01's rest
extent is 1.42 m for a 1.7 m performer), while bone lengths ignore an A-pose's splay."""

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


# ------------------------------------------------------------------------------------ joint map

_NAME_PREFIXES = {"mixamorig", "bip", "bip01", "bip001", "character1"}
_SIDE_WORDS = {"l": "L", "left": "L", "r": "R", "right": "R"}
# body words that may follow a bare one-letter side in an all-lowercase name ("lhand", "rfoot")
_SIDED_WORDS = {"hand", "foot", "hip", "thigh", "shin", "knee", "ankle", "toe", "toes", "shoulder",
                "collar", "clavicle", "elbow", "wrist", "arm", "forearm", "leg", "upleg", "femur",
                "tibia", "humerus", "radius", "fingers", "thumb", "hipjoint", "shldr", "buttock"}


def _side_and_base(name: str) -> tuple[str | None, str]:
    """("L" | "R" | None, the lower-case rest of the name): a namespace (``mixamorig:``) and rig
    prefixes are dropped, camelCase and separators split words, and a word "l"/"left"/"r"/
    "right" is the side (``LHipJoint``, ``lThigh``, ``LeftUpLeg``, ``thigh_l``, ``Bip01 L Foot``)."""
    name = re.split(r"[:|]", name)[-1]
    words = []
    for part in re.split(r"[\s_.\-]+", name):
        words += [w.lower() for w in re.findall(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+", part)]
    words = [w for w in words if w not in _NAME_PREFIXES]
    sides = [_SIDE_WORDS[w] for w in words if w in _SIDE_WORDS]
    base = "".join(w for w in words if w not in _SIDE_WORDS)
    if sides:
        return sides[0], base
    if len(base) > 1 and base[0] in "lr" and base[1:] in _SIDED_WORDS:
        return base[0].upper(), base[1:]
    return None, base


def _is_twist(b: str) -> bool:
    return "twist" in b or "roll" in b


def _is_knee(b: str) -> bool:
    return not _is_twist(b) and (b == "leg" or any(
        k in b for k in ("knee", "shin", "calf", "lowerleg", "lowleg", "tibia", "crus")))


def _is_elbow(b: str) -> bool:
    return not _is_twist(b) and any(k in b for k in ("forearm", "elbow", "lowerarm", "lowarm", "radius"))


def _is_head(b: str) -> bool:
    return b == "head" or (b.startswith("head") and not any(k in b for k in ("end", "top", "nub", "site")))


class _Tree:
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


def _first(candidates: list[int], test) -> int | None:
    return next((c for c in candidates if test(c)), None)


def _wrist_at_finger_base(jidx: dict[str, int], data: "BvhData") -> dict[str, int]:
    """CMU's BVH (converted from Acclaim) splits the wrist: ``LeftHand`` carries only the
    forearm's twist, and a joint at the same point below it (``LeftFingerBase``, Acclaim's
    ``lhand``) the wrist's flexion and deviation. SMPL's wrist plays that second joint, whose
    global rotation holds both; the wrist's hinges put the twist first."""
    out = dict(jidx)
    rest = data.rest_positions()
    for side in "LR":
        wrist, hand = out.get(f"{side}_Wrist"), out.get(f"{side}_Hand")
        if wrist is None or hand is None:
            continue
        j, chain = hand, []
        while j >= 0 and j != wrist:
            chain.append(j)
            j = data.parents[j]
        if j != wrist:
            continue
        for k in reversed(chain[1:]):  # joints strictly between wrist and hand, top first
            if np.linalg.norm(rest[k] - rest[wrist]) < 1e-9:
                out[f"{side}_Wrist"] = k
    return out


def find_joint_map(names: list[str], parents: list[int]) -> dict[str, int]:
    """SMPL joint name -> index of the source joint at the same anatomical place.

    Names find only the knees, elbows and head (and sides); the rest follows from the tree, so
    one rule covers CMU's MotionBuilder and 3ds Max namings, the Second-Life/Poser skeleton and
    Mixamo: hip/shoulder = the nearest same-side ancestor of knee/elbow that is not a twist bone,
    collar = the same-side ancestor above the shoulder, ankle/wrist/toe = the shallowest
    descendant named foot|ankle / hand|wrist / toe|ball (else the only child), SMPL's hand = the
    wrist's middle, else index, else finger joint; chest = the branch point of collars and head,
    pelvis = the branch point of the hips and chest (without arms: the head's parent is the
    chest), Spine1..3 = the joints from pelvis to chest
    (first, middle, last), neck = the first joint from chest towards the head."""
    tree = _Tree(parents)
    info = [_side_and_base(n) for n in names]
    base = [b for _, b in info]
    out: dict[str, int] = {}
    for side in ("L", "R"):
        sided = [j for j, (s, _) in enumerate(info) if s == side]
        order = sorted(sided, key=lambda j: tree.depth[j])

        def upper(j: int) -> list[int]:  # same-side, non-twist ancestors, nearest first
            chain = []
            for a in tree.ancestors(j):
                if info[a][0] != side:
                    break
                if not _is_twist(base[a]):
                    chain.append(a)
            return chain

        def only_child(j: int) -> int | None:
            kids = tree.children[j]
            return kids[0] if len(kids) == 1 else None

        def named_below(j: int, *keys: str) -> int | None:  # shallowest named descendant, else the only child
            found = _first(tree.descendants(j), lambda k: any(key in base[k] for key in keys))
            return only_child(j) if found is None else found

        knee = _first(order, lambda j: _is_knee(base[j]))
        if knee is not None:
            out[f"{side}_Knee"] = knee
            if chain := upper(knee):
                out[f"{side}_Hip"] = chain[0]
            ankle = named_below(knee, "foot", "ankle")
            if ankle is not None:
                out[f"{side}_Ankle"] = ankle
                toe = named_below(ankle, "toe", "ball")
                if toe is not None:
                    out[f"{side}_Toe"] = toe
        elbow = _first(order, lambda j: _is_elbow(base[j]))
        if elbow is not None:
            out[f"{side}_Elbow"] = elbow
            chain = upper(elbow)
            if chain:
                out[f"{side}_Shoulder"] = chain[0]
            if len(chain) > 1:
                out[f"{side}_Collar"] = chain[1]
            wrist = named_below(elbow, "hand", "wrist")
            if wrist is not None:
                out[f"{side}_Wrist"] = wrist
                fingers = [j for j in tree.descendants(wrist) if "thumb" not in base[j]]
                hand = next((h for key in ("mid", "index", "finger")
                             if (h := _first(fingers, lambda j: key in base[j])) is not None),
                            None)
                if hand is None:
                    kids = [c for c in tree.children[wrist] if "thumb" not in base[c]]
                    hand = kids[0] if len(kids) == 1 else None
                if hand is not None:
                    out[f"{side}_Hand"] = hand
    head = _first(sorted(range(len(names)), key=lambda j: tree.depth[j]), lambda j: _is_head(base[j]))
    if head is not None:
        out["Head"] = head
    tops = [out.get(f"{s}_Collar", out.get(f"{s}_Shoulder")) for s in ("L", "R")] + [head]
    tops = [t for t in tops if t is not None]
    chest = tree.lca(tops) if len(tops) >= 2 else None
    if chest is None and head is not None and parents[head] >= 0:
        chest = parents[head]  # no arms to branch from: the joint below the head
    legs = [out[h] for h in ("L_Hip", "R_Hip") if h in out]
    if legs:
        pelvis = tree.lca(legs + ([chest] if chest is not None else []))
        out["Pelvis"] = pelvis
        if chest is not None and chest != pelvis:
            spine = [j for j in tree.path(pelvis, chest) if not _is_twist(base[j])]
            picks = {1: ("Spine3",), 2: ("Spine1", "Spine3")}.get(len(spine), ("Spine1", "Spine2", "Spine3"))
            where = {1: [0], 2: [0, -1]}.get(len(spine), [0, round((len(spine) - 1) / 2), -1])
            out.update({smpl: spine[k] for smpl, k in zip(picks, where)})
            if head is not None and (neck := tree.path(chest, head)[:-1]):
                out["Neck"] = neck[0]
    return out


# -------------------------------------------------------------------------------- SourceMotion

def _up_axis(path: str, rest: np.ndarray, jmap: dict[str, int]) -> str:
    """"y" or "z": the largest component of the rest pose's feet-to-head direction."""
    top = next(jmap[k] for k in ("Head", "Neck", "Spine3", "Spine2", "Spine1", "Pelvis") if k in jmap)
    feet = [jmap[k] for k in ("L_Ankle", "R_Ankle") if k in jmap]
    up = rest[top] - rest[feet].mean(axis=0)
    k = int(np.argmax(np.abs(up)))
    if k == 0 or up[k] <= 0:
        raise MotionFormatError(path, f"rest pose's feet-to-head direction {np.round(up, 3).tolist()} "
                                      "is not +Y or +Z: unsupported up axis")
    return "xyz"[k]


def _choose_scale(height_units: float) -> tuple[float, str, bool]:
    """(metres per unit, its name, whether the height is in ``HEIGHT_RANGE_M``): the candidate
    unit putting the stature nearest the range (log distance; neighbouring candidates differ by
    more than the range's 1.43x, so at most one falls inside)."""
    lo, hi = HEIGHT_RANGE_M

    def miss(s: float) -> float:
        h = height_units * s
        return max(np.log(lo / h), np.log(h / hi), 0.0)

    s, name = min(UNIT_CANDIDATES, key=lambda c: miss(c[0]))
    return s, name, miss(s) == 0.0


def leg_length(data: BvhData, jidx: dict[str, int]) -> float:
    """Left hip-knee-ankle bone lengths, file units (pose-independent)."""
    rest = data.rest_positions()
    h, k, a = (rest[jidx[n]] for n in ("L_Hip", "L_Knee", "L_Ankle"))
    return float(np.linalg.norm(k - h) + np.linalg.norm(a - k))


def rest_height(data: BvhData, up_axis: str) -> float:
    """The rest pose's extent along the up axis (joints and End Sites), file units: a
    standing-height proxy (soles to head top where the skeleton has a head End Site)."""
    k = "xyz".index(up_axis)
    pts = np.vstack([data.rest_positions(), data.end_site_rest_positions()])
    return float(np.ptp(pts[:, k]))


def bvh_to_source(data: BvhData, *, scale: float | None = None,
                  keep_reference_frame: bool = False) -> SourceMotion:
    """The contract's SourceMotion (metres, world-frame rotations from the rest pose) for a
    parsed BVH. ``scale``: metres per file unit (None: inferred from the skeleton's size).
    ``keep_reference_frame``: keep a frame 0 that is a T-pose jump away from the motion (see
    ``reference_frame_jump``), which is otherwise dropped with a warning."""
    path = data.path
    warns: list[str] = []
    if data.n_frames == 0:
        raise MotionFormatError(path, "no frames ('Frames: 0')")
    jidx = _wrist_at_finger_base(find_joint_map(data.joint_names, data.parents), data)
    missing = [k for k in ("Pelvis", "L_Hip", "R_Hip", "L_Knee", "L_Ankle") if k not in jidx]
    if missing:
        raise MotionFormatError(path, f"unknown skeleton: no joint found for SMPL's {', '.join(missing)} "
                                      f"(joints: {', '.join(data.joint_names)})")
    rest_all = data.rest_positions()
    up = _up_axis(path, rest_all, jidx)
    if scale is None:
        stature = leg_length(data, jidx) / LEG_TO_STATURE
        if stature <= 0:
            raise MotionFormatError(path, "the rest skeleton's left leg has no length")
        scale, unit, plausible = _choose_scale(stature)
        if not plausible:
            warns.append(f"unit guessed: a stature of {stature:.4g} file units (leg / "
                         f"{LEG_TO_STATURE}) is outside {HEIGHT_RANGE_M[0]}-{HEIGHT_RANGE_M[1]} m "
                         f"in every candidate unit; assumed {unit} ({stature * scale:.2f} m tall)")
    elif not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale {scale!r} must be a positive number of metres per file unit")

    # Everything is computed on the whole tree, then cut to the pelvis's subtree (a file may
    # carry a "Reference" joint above the hips; its motion is folded into the pelvis).
    glob = chain_globals(data.local_rotations(), data.parents)
    trans = data.local_translations()
    pelvis = jidx["Pelvis"]
    tree = _Tree(data.parents)
    chain = [pelvis] + tree.ancestors(pelvis)
    root_pos = trans[:, chain[-1]].copy()
    for j in reversed(chain[:-1]):  # FK down the chain above the pelvis
        root_pos += Rotation.from_quat(glob[:, data.parents[j]]).apply(trans[:, j])
    keep = [pelvis] + tree.descendants(pelvis)
    keep.sort()  # the pelvis subtree keeps the file's parent-before-child order
    if len(keep) < len(data.joint_names):
        dropped = [data.joint_names[j] for j in range(len(data.joint_names)) if j not in set(keep)]
        warns.append(f"joints outside the pelvis's subtree dropped: {', '.join(dropped)}")
    new = {old: k for k, old in enumerate(keep)}
    parents = [-1] + [new[data.parents[j]] for j in keep[1:]]

    # Position channels below the pelvis would change bone lengths, which the contract fixes.
    moved = [data.joint_names[j] for j in keep[1:]
             if np.abs(trans[:, j] - data.offsets[j]).max() * scale > 1e-3]
    if moved:
        warns.append(f"translation channels of {', '.join(moved)} ignored (bone lengths fixed at the OFFSETs)")
    _check_sides(data, jidx, up, warns)

    names = [data.joint_names[j] for j in keep]
    motion = SourceMotion(
        name=Path(path).stem, path=path, fmt="bvh", fps=data.fps, joint_names=names,
        parents=parents, rest_positions=rest_all[keep] * scale,
        global_rotations=np.ascontiguousarray(glob[:, keep]), root_positions=root_pos * scale,
        up_axis=up, joint_map={smpl: data.joint_names[j] for smpl, j in jidx.items() if j in new},
        warnings=warns,
    ).validate()
    jump = reference_frame_jump(source_fk(motion))
    if jump is not None:
        if keep_reference_frame:
            warns.append(f"frame 0 looks like a reference pose: joints jump {jump:.2f} m to frame 1")
        else:
            warns.append(f"frame 0 dropped: a reference pose, joints jump {jump:.2f} m to frame 1")
            motion.global_rotations = motion.global_rotations[1:].copy()
            motion.root_positions = motion.root_positions[1:].copy()
    return motion


def reference_frame_jump(positions: np.ndarray) -> float | None:
    """The largest joint displacement from frame 0 to frame 1 (metres) when frame 0 alone is not
    part of the motion, else None. cgspeed-style CMU BVHs start with a T-pose
    "characterisation" frame (root rotation 0, round limb angles) at frame 1's root position:
    joints then move further in that one step than in ordinary frames (> 4x the 99th
    percentile and > 5 cm) while the next step is ordinary (a blend-in over several frames,
    as the salsa files start with, is motion and stays)."""
    if positions.shape[0] < 3:
        return None
    step = np.linalg.norm(np.diff(positions, axis=0), axis=2).max(axis=1)  # (T-1,) metres
    typical = float(np.percentile(step[1:], 99))
    isolated = step[1] <= 2.0 * typical
    return float(step[0]) if isolated and step[0] > max(4.0 * typical, 0.05) else None


def _check_sides(data: BvhData, jidx: dict[str, int], up: str, warns: list[str]) -> None:
    """Warn when the names' left hip lies on the performer's right: left = up x forward, with
    forward from the ankles to the toes (or the feet's End Sites)."""
    rest = data.rest_positions()
    ends = {j: rest[j] + off for j, off in data.end_sites}
    tips = []
    for s in ("L", "R"):
        a = jidx.get(f"{s}_Ankle")
        tip = jidx.get(f"{s}_Toe")
        if a is not None:
            p = rest[tip] if tip is not None else ends.get(a)
            if p is not None:
                tips.append(p - rest[a])
    if not tips or "R_Hip" not in jidx:
        return
    upv = np.eye(3)["xyz".index(up)]
    fwd = np.mean(tips, axis=0)
    fwd -= upv * (fwd @ upv)
    left = np.cross(upv, fwd)
    if (rest[jidx["L_Hip"]] - rest[jidx["R_Hip"]]) @ left < 0:
        warns.append("the joint named left lies on the performer's right (toes point the other "
                     "way, or a mirrored skeleton)")


def read_bvh(path: str | Path, *, scale: float | None = None,
             keep_reference_frame: bool = False) -> SourceMotion:
    """Read a BVH file into a SourceMotion in the file's own axes, metres, at the file's frame
    rate (1 / Frame Time). ``scale``: metres per file unit (None: inferred from the skeleton's
    size); a T-pose frame 0 is dropped unless ``keep_reference_frame``."""
    return bvh_to_source(parse_bvh(path), scale=scale, keep_reference_frame=keep_reference_frame)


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
    tree = _Tree(data.parents)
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
