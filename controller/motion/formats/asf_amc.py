"""Acclaim ASF/AMC motion (CMU and HDM05 flavours) read into a ``SourceMotion``.

An ASF file is the skeleton: bones with a rest ``direction`` (world axes, unit), a ``length``
(file units; metres = value * 0.0254 / ``:units length``), an ``axis`` line (the bone's local
frame C as Euler angles, first-listed letter applied first) and the ``dof`` channels its AMC
lines carry. An AMC file is the motion: per frame, a frame number and one line per bone with its
dof values (degrees unless ``:RADIANS``/``angle rad``), the root's channels in the ASF ``order``.

Acclaim's conventions, as the common readers (CMU's viewer, CalciferZh's AMCParser) use them:
  * bone b starts at the end of its parent (the root's children start at the root position)
    and, at rest, ends at start + direction * length;
  * its rotation in the world-aligned rest frame is L_b = C_b M_b C_b^-1, where M_b composes
    the dof rotations in the order the ``dof`` line lists them, the first applied first to a
    vector (``rx ry rz`` -> M = Rz Ry Rx); the root likewise, with the ``order`` line's
    rotation channels and C_root from ``orientation`` in the ``:root axis`` order;
  * R_b = R_parent(b) L_b.
The SourceMotion has one joint per bone, located at the bone's start (``lfemur`` is the hip,
``ltibia`` the knee), the root as joint 0; leaf bones' end sites are not joints.
"""
from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from controller.motion.source import (MotionFormatError, NotMotionFile, SourceMotion, TextCursor,
                               read_text_lines)

INCH = 0.0254
"""Metres per inch: ASF lengths are inches divided by the ``:units length`` value."""

DEFAULT_FPS = 120.0
"""CMU and HDM05 capture at 120 Hz and AMC files carry no rate (callers fix exceptions)."""

JOINT_MAP: dict[str, str] = {
    "Pelvis": "root",
    "Spine1": "lowerback", "Spine2": "upperback", "Spine3": "thorax",
    # lowerneck starts at the thorax's end, the base of the neck. In all six ASFs upperneck
    # starts 0.16-0.20 m below the head bone's end (the crown: chin level, mid-neck) and the
    # head bone 0.08-0.10 m below it (ear level, where the skull pivots on the atlas), so the
    # head bone's start is the skull joint; its global rotation is also the only one that
    # carries the head bone's own dofs (upperneck's would drop them: up to 21 deg in HDM05,
    # 24 deg in CMU), and the retargeter takes each mapped joint's global rotation.
    "Neck": "lowerneck", "Head": "head",
}
for _s, _a in (("L", "l"), ("R", "r")):
    JOINT_MAP.update({
        f"{_s}_Hip": f"{_a}femur", f"{_s}_Knee": f"{_a}tibia", f"{_s}_Ankle": f"{_a}foot",
        f"{_s}_Toe": f"{_a}toes", f"{_s}_Collar": f"{_a}clavicle",
        f"{_s}_Shoulder": f"{_a}humerus", f"{_s}_Elbow": f"{_a}radius",
        f"{_s}_Wrist": f"{_a}hand", f"{_s}_Hand": f"{_a}fingers",
    })
"""SMPL joint -> Acclaim bone whose start is that joint (CMU and HDM05 share the names).
The Acclaim hand is split three ways: ``lwrist`` carries only the forearm's twist (its one dof
is ry), ``lhand`` the wrist's flexion and deviation (rx, rz), ``lfingers`` the fingers. SMPL's
wrist is the first two, so it plays ``lhand`` (whose global rotation includes lwrist's twist;
the wrist's hinges put the twist first), and SMPL's hand plays the fingers."""

_DOFS = ("tx", "ty", "tz", "rx", "ry", "rz", "l")
_ANGLE_UNITS = {"deg": "deg", "degree": "deg", "degrees": "deg",
                "rad": "rad", "radian": "rad", "radians": "rad"}
_ASF_SECTIONS = (":version", ":name", ":units", ":documentation", ":root", ":bonedata",
                 ":hierarchy")
_HDM05_NAME = re.compile(r"^HDM_(?P<actor>[A-Za-z0-9]+)_(?P<cls>[A-Za-z0-9]+)_(?P<idx>\d+)"
                         r"_(?P<fps>\d+)$")
_LIMIT = re.compile(r"\(\s*([^()\s]+)\s+([^()\s]+)\s*\)")


# ----------------------------------------------------------------------------------- skeleton

@dataclass
class AsfSkeleton:
    """An ASF skeleton; index 0 is the root, bones follow parent-before-child (depth first).

    Lengths and positions are in file units (``length_scale`` converts to metres), angles in
    ``angle_unit``; ``dofs[b]`` lists bone b's AMC channels in file order (the root's come from
    its ``order`` line), lower case ``rx ry rz tx ty tz l``.
    """

    path: str
    name: str
    bone_names: list[str]
    parents: list[int]                 # -1 for the root
    directions: np.ndarray             # (B, 3) unit rest directions in world axes (root: 0)
    lengths: np.ndarray                # (B,) file length units (root: 0)
    axes: np.ndarray                   # (B, 3) axis-line angles about x, y, z, angle_unit
    axis_orders: list[str]             # (B,) e.g. "XYZ": first letter applied first
    dofs: list[tuple[str, ...]]        # (B,) AMC channels per bone, file order
    limits: list[list[tuple[float, float]]]  # per bone, one (lo, hi) per dof (may be empty)
    root_order: tuple[str, ...]        # e.g. ("tx", "ty", "tz", "rx", "ry", "rz")
    root_axis: str                     # Euler order of root_orientation, e.g. "XYZ"
    root_position: np.ndarray          # (3,) file length units, added to the AMC root position
    root_orientation: np.ndarray       # (3,) angle_unit: the root's axis frame C_root
    length_unit: float                 # the ``:units length`` value (0.45 for CMU/HDM05)
    mass_unit: float                   # the ``:units mass`` value
    angle_unit: str                    # "deg" or "rad"

    @property
    def length_scale(self) -> float:
        """Metres per ASF length unit: 0.0254 / ``length_unit``."""
        return INCH / self.length_unit

    def index(self, bone: str) -> int:
        """The index of the bone called ``bone`` (ValueError if there is none)."""
        return self.bone_names.index(bone)

    def axis_rotations(self) -> Rotation:
        """(B,) each bone's axis frame C_b (the root's from ``orientation``)."""
        angles = np.radians(self.axes) if self.angle_unit == "deg" else self.axes
        return Rotation.concatenate([_euler(order, a) for order, a in zip(self.axis_orders, angles)])

    def rest_positions(self) -> np.ndarray:
        """(B, 3) metres: each bone's start (its joint) in the rest pose; the root and its
        children start at the ASF root position."""
        ends = self.rest_ends()
        starts = ends.copy()
        starts[1:] = ends[self.parents[1:]]
        return starts

    def rest_ends(self) -> np.ndarray:
        """(B, 3) metres: each bone's end in the rest pose (start + direction * length)."""
        B = len(self.bone_names)
        ends = np.zeros((B, 3))
        ends[0] = self.root_position
        for b in range(1, B):
            ends[b] = ends[self.parents[b]] + self.directions[b] * self.lengths[b]
        return ends * self.length_scale


def _euler(order: str, xyz: np.ndarray) -> Rotation:
    """Rotation from angles about x, y, z (radians, (..., 3)) applied in ``order`` ("ZYX":
    z first), about the fixed axes: scipy's extrinsic lower-case sequence."""
    idx = ["XYZ".index(c) for c in order]
    return Rotation.from_euler(order.lower(), np.asarray(xyz)[..., idx])


class _Lines(TextCursor):
    """A text file's lines with 1-based numbers, skipping blanks and ``#`` comments; items are
    (line, tokens)."""

    def __init__(self, path: Path, text_lines: list[str]) -> None:
        super().__init__(path, [(i + 1, s.split()) for i, s in enumerate(text_lines)
                                if s.strip() and not s.lstrip().startswith("#")], len(text_lines))


def _floats(lines: _Lines, line: int, tokens: list[str], n: int, what: str) -> list[float]:
    if len(tokens) != n:
        raise lines.error(line, f"{what}: expected {n} numbers, got {len(tokens)}")
    try:
        out = [float(t) for t in tokens]
    except ValueError:
        raise lines.error(line, f"{what}: not a number in {' '.join(tokens)!r}") from None
    if not all(np.isfinite(out)):
        raise lines.error(line, f"{what}: non-finite number in {' '.join(tokens)!r}")
    return out


def _axis_order(lines: _Lines, line: int, token: str) -> str:
    order = token.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise lines.error(line, f"axis order {token!r} is not a permutation of XYZ")
    return order


def _dof_list(lines: _Lines, line: int, tokens: list[str], what: str) -> tuple[str, ...]:
    dofs = tuple(t.lower() for t in tokens)
    bad = [t for t in dofs if t not in _DOFS]
    if bad or len(set(dofs)) != len(dofs):
        raise lines.error(line, f"{what}: channels {' '.join(tokens)!r} (want distinct "
                                f"{'/'.join(_DOFS)})")
    return dofs


@dataclass
class _Bone:
    name: str | None = None
    line: int = 0
    direction: list[float] | None = None
    length: float | None = None
    axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    axis_order: str = "XYZ"
    dofs: tuple[str, ...] = ()
    limits: list[tuple[float, float]] = field(default_factory=list)


def read_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF skeleton file; a malformed one raises MotionFormatError (file, line)."""
    path = Path(path)
    lines = _Lines(path, read_text_lines(path, kind="Acclaim text", keep_final_empty=True))
    name, length_unit, mass_unit, angle_unit = path.stem, 1.0, 1.0, "deg"
    root_order: tuple[str, ...] = ("tx", "ty", "tz", "rx", "ry", "rz")
    root_axis, root_pos, root_ori = "XYZ", [0.0] * 3, [0.0] * 3
    bones: list[_Bone] = []
    hierarchy: list[tuple[int, list[str]]] = []
    seen: set[str] = set()

    while lines.peek() is not None:
        ln, tok = lines.next("the file")
        key = tok[0].lower()
        if not key.startswith(":"):
            raise lines.error(ln, f"expected a ':section' keyword, got {tok[0][:40]!r}")
        seen.add(key)
        body = _section_body(lines)
        if key == ":name" and len(tok) > 1:
            name = " ".join(tok[1:])
        elif key == ":units":
            for bl, bt in body:
                unit = bt[0].lower()
                if unit in ("length", "mass"):
                    (v,) = _floats(lines, bl, bt[1:], 1, f"units {unit}")
                    if v <= 0:
                        raise lines.error(bl, f"units {unit} {v} is not positive")
                    if unit == "length":
                        length_unit = v
                    else:
                        mass_unit = v
                elif unit == "angle":
                    if len(bt) != 2 or bt[1].lower() not in _ANGLE_UNITS:
                        raise lines.error(bl, f"units angle {' '.join(bt[1:])!r}: want deg or rad")
                    angle_unit = _ANGLE_UNITS[bt[1].lower()]
                else:
                    raise lines.error(bl, f"unknown unit {bt[0]!r}")
        elif key == ":root":
            for bl, bt in body:
                k = bt[0].lower()
                if k == "order":
                    root_order = _dof_list(lines, bl, bt[1:], "root order")
                    if "l" in root_order:
                        raise lines.error(bl, "root order: the root has no length channel")
                elif k == "axis":
                    if len(bt) != 2:
                        raise lines.error(bl, "root axis: expected one order like XYZ")
                    root_axis = _axis_order(lines, bl, bt[1])
                elif k == "position":
                    root_pos = _floats(lines, bl, bt[1:], 3, "root position")
                elif k == "orientation":
                    root_ori = _floats(lines, bl, bt[1:], 3, "root orientation")
                else:
                    raise lines.error(bl, f"unknown root keyword {bt[0][:40]!r}")
        elif key == ":bonedata":
            bones = _parse_bones(lines, body)
        elif key == ":hierarchy":
            hierarchy = _parse_hierarchy(lines, ln, body)
        # :version, :documentation and unknown sections carry nothing we need.

    for need in (":root", ":bonedata", ":hierarchy"):
        if need not in seen:
            raise MotionFormatError(path, f"no {need} section (truncated or not an ASF?)",
                                    line=lines.last_line)
    return _assemble(lines, name, bones, hierarchy, root_order, root_axis, root_pos, root_ori,
                     length_unit, mass_unit, angle_unit)


def _section_body(lines: _Lines) -> list[tuple[int, list[str]]]:
    """The lines up to the next ':section' line."""
    body = []
    while (item := lines.peek()) is not None and not item[1][0].startswith(":"):
        body.append(lines.next("a section"))
    return body


def _parse_bones(lines: _Lines, body: list[tuple[int, list[str]]]) -> list[_Bone]:
    bones: list[_Bone] = []
    bone: _Bone | None = None
    pending_limits: list[str] | None = None  # limits spill over continuation lines
    limits_line = 0
    for bl, bt in body:
        k = bt[0].lower()
        if pending_limits is not None and bt[0].startswith("("):
            pending_limits.extend(bt)
            continue
        if pending_limits is not None and bone is not None:
            bone.limits = _limits(lines, limits_line, bone, pending_limits)
            pending_limits = None
        if k == "begin":
            if bone is not None:
                raise lines.error(bl, f"'begin' inside bone {bone.name!r} (missing 'end')")
            bone = _Bone(line=bl)
        elif bone is None:
            raise lines.error(bl, f"expected 'begin' in :bonedata, got {bt[0][:40]!r}")
        elif k == "end":
            for attr in ("name", "direction", "length"):
                if getattr(bone, attr) is None:
                    raise lines.error(bl, f"bone block at line {bone.line} has no {attr}")
            if bone.limits and len(bone.limits) != len(bone.dofs):
                raise lines.error(bl, f"bone {bone.name!r}: {len(bone.limits)} limits for "
                                      f"{len(bone.dofs)} dofs")
            bones.append(bone)
            bone = None
        elif k == "id":
            pass
        elif k == "name":
            if len(bt) != 2:
                raise lines.error(bl, "bone name: expected one word")
            bone.name, bone.line = bt[1], bl
        elif k == "direction":
            bone.direction = _floats(lines, bl, bt[1:], 3, "direction")
        elif k == "length":
            (bone.length,) = _floats(lines, bl, bt[1:], 1, "length")
            if bone.length < 0:
                raise lines.error(bl, f"negative bone length {bone.length}")
        elif k == "axis":
            if len(bt) != 5:
                raise lines.error(bl, "axis: expected three angles and an order like XYZ")
            bone.axis = _floats(lines, bl, bt[1:4], 3, "axis")
            bone.axis_order = _axis_order(lines, bl, bt[4])
        elif k == "dof":
            bone.dofs = _dof_list(lines, bl, bt[1:], "dof")
        elif k == "limits":
            pending_limits, limits_line = bt[1:], bl
        elif k in ("bodymass", "cofmass"):
            pass  # Acclaim's optional mass properties: unused here
        else:
            raise lines.error(bl, f"unknown bone keyword {bt[0][:40]!r}")
    if bone is not None:
        raise MotionFormatError(lines.path, f"bone block at line {bone.line} has no 'end' "
                                            "(truncated?)", line=lines.last_line)
    return bones


def _limits(lines: _Lines, line: int, bone: _Bone, tokens: list[str]) -> list[tuple[float, float]]:
    text = " ".join(tokens)
    pairs = _LIMIT.findall(text)
    if _LIMIT.sub("", text).strip():
        raise lines.error(line, f"bone {bone.name!r}: malformed limits {text[:60]!r}")
    try:
        return [(float(a), float(b)) for a, b in pairs]  # "inf"/"-inf" are legal limits
    except ValueError:
        raise lines.error(line, f"bone {bone.name!r}: non-number in limits {text[:60]!r}") from None


def _parse_hierarchy(lines: _Lines, start: int,
                     body: list[tuple[int, list[str]]]) -> list[tuple[int, list[str]]]:
    if not body or body[0][1][0].lower() != "begin":
        raise lines.error(body[0][0] if body else start, ":hierarchy must open with 'begin'")
    out = []
    for bl, bt in body[1:]:
        if bt[0].lower() == "end":
            return out
        if len(bt) < 2:
            raise lines.error(bl, f"hierarchy line names a parent with no children: {bt[0][:40]!r}")
        out.append((bl, bt))
    raise MotionFormatError(lines.path, ":hierarchy has no 'end' (truncated?)", line=lines.last_line)


def _assemble(lines: _Lines, name: str, bones: list[_Bone],
              hierarchy: list[tuple[int, list[str]]], root_order: tuple[str, ...],
              root_axis: str, root_pos: list[float], root_ori: list[float], length_unit: float,
              mass_unit: float, angle_unit: str) -> AsfSkeleton:
    """Order the bones depth first from the root and check the tree."""
    by_name: dict[str, _Bone] = {}
    for b in bones:
        if b.name in by_name or b.name == "root":
            raise lines.error(b.line, f"bone {b.name!r} defined twice")
        by_name[b.name] = b
    children: dict[str, list[str]] = {}
    parent_of: dict[str, str] = {}
    for hl, ht in hierarchy:
        for n in ht:
            if n != "root" and n not in by_name:
                raise lines.error(hl, f"hierarchy names unknown bone {n[:40]!r}")
        for c in ht[1:]:
            if c == "root" or c in parent_of:
                raise lines.error(hl, f"bone {c!r} has a second parent")
            parent_of[c] = ht[0]
        children.setdefault(ht[0], []).extend(ht[1:])
    order, parents, stack = ["root"], [-1], [(c, 0) for c in reversed(children.get("root", []))]
    while stack:  # depth first, children in hierarchy order; cycles never reach the root
        n, p = stack.pop()
        parents.append(p)
        order.append(n)
        stack.extend((c, len(order) - 1) for c in reversed(children.get(n, [])))
    lost = [b for b in bones if b.name not in order]
    if lost:
        raise lines.error(lost[0].line, f"bone {lost[0].name!r} is not connected to the root "
                                        "in :hierarchy")
    B = len(order)
    directions, lengths, axes = np.zeros((B, 3)), np.zeros(B), np.zeros((B, 3))
    axis_orders, dofs, limits = [root_axis], [root_order], [[]]
    axes[0] = root_ori
    for i, n in enumerate(order[1:], start=1):
        b = by_name[n]
        d = np.asarray(b.direction)
        norm = np.linalg.norm(d)
        directions[i] = d / norm if norm > 0 else d  # VICON's are unit to ~1e-6: renormalise
        lengths[i], axes[i] = b.length, b.axis
        axis_orders.append(b.axis_order)
        dofs.append(b.dofs)
        limits.append(b.limits)
    return AsfSkeleton(
        path=str(lines.path), name=name, bone_names=order, parents=parents,
        directions=directions, lengths=lengths, axes=axes, axis_orders=axis_orders, dofs=dofs,
        limits=limits, root_order=root_order, root_axis=root_axis,
        root_position=np.asarray(root_pos, float), root_orientation=np.asarray(root_ori, float),
        length_unit=length_unit, mass_unit=mass_unit, angle_unit=angle_unit)


# ------------------------------------------------------------------------------------- motion

@dataclass
class AmcData:
    """An AMC file's raw channels: ``values[bone]`` is (T, len(dofs)) in file units (angles in
    ``angle_unit``, translations and lengths in the ASF's length units)."""

    path: str
    skeleton: AsfSkeleton
    frame_numbers: np.ndarray          # (T,) the file's own frame numbers, consecutive
    values: dict[str, np.ndarray]      # bone -> (T, n_dof); every bone with dofs
    angle_unit: str                    # "deg" or "rad"
    missing: list[str] = field(default_factory=list)  # bones with dofs the file never lists (zeros)

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return int(self.frame_numbers.shape[0])


def _as_skeleton(skeleton: AsfSkeleton | str | Path) -> AsfSkeleton:
    return skeleton if isinstance(skeleton, AsfSkeleton) else read_asf(skeleton)


def parse_amc(path: str | Path, skeleton: AsfSkeleton | str | Path) -> AmcData:
    """Read an AMC file's channels against ``skeleton``; malformed -> MotionFormatError (line),
    an ASF -> NotMotionFile."""
    path = Path(path)
    skel = _as_skeleton(skeleton)
    text_lines = read_text_lines(path, kind="Acclaim text", keep_final_empty=True)
    nb = len(skel.bone_names)
    index = {n: b for b, n in enumerate(skel.bone_names)}
    width = [len(d) for d in skel.dofs]
    flat: list[list[float]] = [[] for _ in range(nb)]   # values, all frames, per bone
    src: list[list[int]] = [[] for _ in range(nb)]      # the line each frame's values came from
    frames: list[int] = []
    frame_lines: list[int] = []
    angle_unit = None
    counts = [0] * nb

    def close_frame() -> None:
        # Every bone a file lists must be listed in every frame (once): count 0 means the file
        # never lists it (allowed, zeros, warned), anything else must equal the frame count.
        t = len(frames)
        bad = [skel.bone_names[b] for b in range(nb) if counts[b] not in (0, t) and width[b]]
        if bad:
            raise MotionFormatError(path, f"frame {frames[-1]} lacks bone(s) {', '.join(bad[:5])}"
                                          " (truncated?)", line=frame_lines[-1])

    for ln, raw in enumerate(text_lines, start=1):
        tok = raw.split()
        if not tok or tok[0][0] == "#":
            continue
        head = tok[0]
        if head[0] == ":":
            if frames:
                raise MotionFormatError(path, f"header keyword {head[:40]!r} after the first frame", line=ln)
            kw = head.lower()
            if kw in _ASF_SECTIONS:
                raise NotMotionFile(f"{path}: an ASF skeleton, not AMC motion")
            if kw == ":degrees":
                angle_unit = "deg"
            elif kw == ":radians":
                angle_unit = "rad"
            continue  # :FULLY-SPECIFIED and other directives change nothing we read
        if len(tok) == 1 and head.isascii() and head.isdigit():
            n = int(head)
            if frames:
                close_frame()
                if n != frames[-1] + 1:
                    raise MotionFormatError(path, f"frame number {n} after {frames[-1]} (frames "
                                                  "must count up by one)", line=ln)
            frames.append(n)
            frame_lines.append(ln)
            continue
        b = index.get(head)
        if b is None:
            what = "bone" if head.isidentifier() else "line"
            raise MotionFormatError(path, f"unknown {what} {head[:40]!r} (not in {skel.path})", line=ln)
        if not frames:
            raise MotionFormatError(path, f"bone {head!r} before the first frame number", line=ln)
        if len(tok) - 1 != width[b]:
            raise MotionFormatError(path, f"bone {head!r} has {len(tok) - 1} values, its dofs "
                                          f"({' '.join(skel.dofs[b]) or 'none'}) need {width[b]}", line=ln)
        if counts[b] == len(frames):
            raise MotionFormatError(path, f"bone {head!r} listed twice in frame {frames[-1]}", line=ln)
        if counts[b] != len(frames) - 1 and width[b]:
            raise MotionFormatError(path, f"bone {head!r} missing from earlier frames", line=ln)
        try:
            flat[b].extend(map(float, tok[1:]))
        except ValueError:
            raise MotionFormatError(path, f"bone {head!r}: not a number in {' '.join(tok[1:])[:60]!r}",
                                    line=ln) from None
        src[b].append(ln)
        counts[b] += 1
    if not frames:
        raise MotionFormatError(path, "no frames (empty or not an AMC file)", line=len(text_lines))
    close_frame()

    T = len(frames)
    values, missing = {}, []
    for b, name in enumerate(skel.bone_names):
        if not width[b]:
            continue
        if counts[b] == 0:
            missing.append(name)
            values[name] = np.zeros((T, width[b]))
            continue
        arr = np.asarray(flat[b], float).reshape(T, width[b])
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        if bad.size:
            raise MotionFormatError(path, f"bone {name!r}: non-finite value", line=src[b][bad[0]])
        values[name] = arr
    return AmcData(path=str(path), skeleton=skel, frame_numbers=np.asarray(frames),
                   values=values, angle_unit=angle_unit or skel.angle_unit, missing=missing)


def write_amc(path: str | Path, skeleton: AsfSkeleton, frames: AmcData | Mapping[str, np.ndarray],
              *, frame_numbers: np.ndarray | None = None, angle_unit: str | None = None) -> None:
    """Write per-bone dof values (bone -> (T, n_dof), file units) as an AMC file for
    ``skeleton``, with exact (shortest round-trip) decimals so that parsing it back returns
    the same numbers."""
    if isinstance(frames, AmcData):
        values = frames.values
        frame_numbers = frames.frame_numbers if frame_numbers is None else frame_numbers
        angle_unit = angle_unit or frames.angle_unit
    else:
        values = {k: np.asarray(v, float) for k, v in frames.items()}
    angle_unit = angle_unit or skeleton.angle_unit
    bones = [(n, d) for n, d in zip(skeleton.bone_names, skeleton.dofs) if d and n in values]
    unknown = sorted(set(values) - set(skeleton.bone_names))
    if unknown or not bones:
        raise ValueError(f"write_amc: bones {unknown or 'none'} do not match {skeleton.path}")
    T = values[bones[0][0]].shape[0]
    for n, d in bones:
        if values[n].shape != (T, len(d)):
            raise ValueError(f"write_amc: {n} values have shape {values[n].shape}, expected ({T}, {len(d)})")
    numbers = np.arange(1, T + 1) if frame_numbers is None else np.asarray(frame_numbers)
    if numbers.shape != (T,):
        raise ValueError(f"write_amc: {numbers.shape[0]} frame numbers for {T} frames")
    out = [f"#!OML:ASF {skeleton.path}", ":FULLY-SPECIFIED",
           ":DEGREES" if angle_unit == "deg" else ":RADIANS"]
    rows = {n: [" ".join(map(repr, r)) for r in values[n].tolist()] for n, _ in bones}
    for t in range(T):
        out.append(str(int(numbers[t])))
        out.extend(f"{n} {rows[n][t]}" for n, _ in bones)
    Path(path).write_text("\n".join(out) + "\n")


# -------------------------------------------------------------------------- skeleton finding

def _asf_files(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.suffix.lower() == ".asf" and p.is_file())


def find_asf(amc_path: str | Path, asf: str | Path | None = None) -> tuple[Path, str | None]:
    """The ASF for an AMC file and a warning (or None): ``asf`` if given; else the ASF named
    for its subject/actor (the longest ``_``-prefix of the AMC name: ``05.asf`` for
    ``05_06.amc``, ``HDM_bd.asf`` for ``HDM_bd_..._120.amc``) in the same folder or a sibling
    ``asf/`` folder; else the first-sorted ASF there, warned (bone lengths may differ)."""
    amc_path = Path(amc_path)
    if asf is not None:
        return Path(asf), None
    folders = [amc_path.parent, amc_path.parent.parent / "asf"]
    candidates = [(f, _asf_files(f)) for f in folders]
    parts = amc_path.stem.split("_")
    for k in range(len(parts), 0, -1):
        want = "_".join(parts[:k]).lower()
        for _, files in candidates:
            for p in files:
                if p.stem.lower() == want:
                    return p, None
    for _, files in candidates:
        if files:
            return files[0], (f"no ASF named for {amc_path.name}; using {files[0]} "
                              "(its bone lengths may differ from the performer's)")
    raise MotionFormatError(amc_path, "no ASF skeleton found beside it or in a sibling asf/ "
                                      "folder (pass asf=...)")


def amc_fps(amc_path: str | Path) -> float:
    """Frames per second: an HDM05 name's ``_<N>`` suffix, else 120 (CMU's usual rate)."""
    m = _HDM05_NAME.match(Path(amc_path).stem)
    return float(m["fps"]) if m and int(m["fps"]) > 0 else DEFAULT_FPS


def category_hint(amc_path: str | Path) -> str | None:
    """The HDM05 class in the name (``HDM_bd_kickFrontR1Reps_001_120`` -> ``kickFrontR1Reps``)."""
    m = _HDM05_NAME.match(Path(amc_path).stem)
    return m["cls"] if m else None


# ------------------------------------------------------------------------------ to SourceMotion

def _up_axis(skel: AsfSkeleton, rest_ends: np.ndarray) -> tuple[str, str | None]:
    """"y" or "z" from the rest pose: the feet-to-head direction's largest component."""
    names = skel.bone_names
    feet = [names.index(n) for n in ("lfoot", "rfoot") if n in names]
    if "head" not in names or not feet:
        return "y", "no head/foot bones to check the up axis: assuming Acclaim's +y"
    up = rest_ends[names.index("head")] - rest_ends[feet].mean(axis=0)
    axis = "xyz"[int(np.argmax(np.abs(up)))]
    if axis == "x" or up["xyz".index(axis)] < 0:
        return "y", f"rest pose's up direction {np.round(up, 3).tolist()} is not +y/+z: assuming +y"
    return axis, None


def amc_rotations(data: AmcData) -> tuple[np.ndarray, np.ndarray]:
    """(T, B, 4) global rotations (scalar-last quaternions, relative to the rest pose) and
    (T, 3) root positions (metres) from an AMC's channels: R_b = R_parent C_b M_b C_b^-1.

    Vectorised over frames: one Euler conversion per bone (scipy's lower-case, extrinsic
    sequence applies its first axis first, as Acclaim's dof order does), then (T, 3, 3)
    matrix products down the tree and one conversion to quaternions at the end."""
    skel = data.skeleton
    T, B = data.n_frames, len(skel.bone_names)
    to_rad = np.pi / 180.0 if data.angle_unit == "deg" else 1.0
    C = skel.axis_rotations().as_matrix()
    glob = np.empty((B, T, 3, 3))
    root_t = np.zeros((T, 3))
    for b in range(B):
        dofs = skel.dofs[b]
        rot = [k for k, d in enumerate(dofs) if d[0] == "r"]
        if rot:
            vals = data.values[skel.bone_names[b]]
            seq = "".join(dofs[k][1] for k in rot)
            M = Rotation.from_euler(seq, vals[:, rot] * to_rad).as_matrix()
            local = C[b] @ M @ C[b].T
        else:
            local = np.broadcast_to(np.eye(3), (T, 3, 3))
        if b == 0:
            for k, d in enumerate(dofs):
                if d[0] == "t":
                    root_t[:, "xyz".index(d[1])] = data.values[skel.bone_names[0]][:, k]
            glob[b] = local
        else:
            glob[b] = glob[skel.parents[b]] @ local
    quats = Rotation.from_matrix(glob.transpose(1, 0, 2, 3).reshape(-1, 3, 3)).as_quat()
    return quats.reshape(T, B, 4), (skel.root_position + root_t) * skel.length_scale


_HINGE_BONES = frozenset(JOINT_MAP[j] for j in ("L_Knee", "R_Knee", "L_Elbow", "R_Elbow"))
SOURCE_LIMIT_TOLERANCE_DEG = 10.0
"""How far past its ASF's own ``limits`` an AMC angle may go before it is reported."""


def limit_breaches(data: AmcData, *, tolerance_deg: float = SOURCE_LIMIT_TOLERANCE_DEG) -> list[str]:
    """Per knee or elbow bone (``_HINGE_BONES``) whose one angle leaves the ASF's own
    ``limits`` by more than ``tolerance_deg`` (modulo whole turns) in some frame, a line like
    "rtibia rx: 19 frames (0-based 78-96), 207.3 deg against the ASF's (-10, 170)": a knee
    bent past 180 deg is impossible source data. Other bones are not judged: Euler angles of
    several axes have other, equivalent readings, and the ASFs' wrist and toe limits do not
    hold even for clean data."""
    skel = data.skeleton
    to_deg = 1.0 if data.angle_unit == "deg" else 180.0 / np.pi
    out = []
    for b, name in enumerate(skel.bone_names):
        if name not in _HINGE_BONES or name not in data.values or not skel.limits[b] \
                or len(skel.dofs[b]) != 1:
            continue
        for k, (dof, (lo, hi)) in enumerate(zip(skel.dofs[b], skel.limits[b])):
            if dof[0] != "r" or not (np.isfinite(lo) and np.isfinite(hi)):
                continue
            v = data.values[name][:, k] * to_deg
            lo_d, hi_d = lo * to_deg, hi * to_deg
            # distance to [lo, hi] of the nearest equivalent angle (v + 360 n)
            mid = (lo_d + hi_d) / 2
            w = mid + (v - mid + 180.0) % 360.0 - 180.0
            excess = np.maximum(lo_d - w, 0) + np.maximum(w - hi_d, 0)
            bad = np.flatnonzero(excess > tolerance_deg)
            if bad.size:
                worst = bad[np.argmax(excess[bad])]
                out.append(f"{name} {dof}: {bad.size} frames (0-based {bad[0]}-{bad[-1]}), "
                           f"{v[worst]:.1f} deg against the ASF's ({lo_d:g}, {hi_d:g})")
    return out


def amc_to_source(data: AmcData, *, fps: float | None = None,
                  warnings: list[str] | None = None) -> SourceMotion:
    """The contract's SourceMotion for parsed AMC channels (joint b at bone b's start)."""
    skel = data.skeleton
    warns = list(warnings or [])
    if data.missing:
        warns.append(f"bones never listed in the AMC, held at rest: {', '.join(data.missing)}")
    moved = [n for b, n in enumerate(skel.bone_names) if b > 0 and n in data.values
             and any(d[0] in "tl" for d in skel.dofs[b])
             and np.any(data.values[n][:, [k for k, d in enumerate(skel.dofs[b]) if d[0] in "tl"]])]
    if moved:  # the contract has fixed bone lengths: such channels cannot be carried
        warns.append(f"translation/length channels of {', '.join(moved)} ignored")
    breaches = limit_breaches(data)
    if breaches:
        warns.append(f"impossible source angles (past the ASF's own limits by > "
                     f"{SOURCE_LIMIT_TOLERANCE_DEG:g} deg): {'; '.join(breaches)}")
    rotations, root_pos = amc_rotations(data)
    up, warn = _up_axis(skel, skel.rest_ends())
    if warn:
        warns.append(warn)
    path = Path(data.path)
    jmap = {smpl: bone for smpl, bone in JOINT_MAP.items() if bone in skel.bone_names}
    return SourceMotion(
        name=path.stem, path=str(path), fmt="amc", fps=amc_fps(path) if fps is None else fps,
        joint_names=list(skel.bone_names), parents=list(skel.parents),
        rest_positions=skel.rest_positions(), global_rotations=rotations,
        root_positions=root_pos, up_axis=up, joint_map=jmap,
        category_hint=category_hint(path), warnings=warns,
    ).validate()


def read_amc(path: str | Path, *, asf: str | Path | AsfSkeleton | None = None) -> SourceMotion:
    """Read an AMC motion (skeleton from ``asf`` or ``find_asf``) into a SourceMotion in the
    file's Y-up axes, metres; an ASF file raises NotMotionFile."""
    path = Path(path)
    if path.suffix.lower() == ".asf":
        raise NotMotionFile(f"{path}: an ASF skeleton, not AMC motion")
    warns: list[str] = []
    if isinstance(asf, AsfSkeleton):
        skel = asf
    else:
        asf_path, warn = find_asf(path, asf)
        skel = read_asf(asf_path)
        if warn:
            warns.append(warn)
    return amc_to_source(parse_amc(path, skel), warnings=warns)
