"""The ASF skeleton file format (Acclaim; CMU and HDM05 flavours): ``read_asf`` parses one into
an ``AsfSkeleton``, everything the file says in its own units.

An ASF file lists bones with a rest ``direction`` (world axes, unit), a ``length`` (file units;
metres = value * 0.0254 / ``:units length``), an ``axis`` line (the bone's local frame C as Euler
angles, first-listed letter applied first), the ``dof`` channels its AMC lines carry and optional
``limits``; a ``:root`` section (channel ``order``, ``axis``, ``position``, ``orientation``) and a
``:hierarchy`` of parent -> children lines. Bone b starts at the end of its parent (the root's
children start at the root position) and, at rest, ends at start + direction * length.

The motion (AMC) file is ``controller.motion.formats.amc_file``; how the skeleton maps onto ours
and becomes a ``SourceMotion`` is ``controller.motion.formats.asf_amc``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from controller.motion.source import MotionFormatError, TextCursor, read_text_lines

__all__ = ["ASF_SECTIONS", "INCH", "AsfSkeleton", "read_asf"]

INCH = 0.0254
"""Metres per inch: ASF lengths are inches divided by the ``:units length`` value."""

_DOFS = ("tx", "ty", "tz", "rx", "ry", "rz", "l")
_ANGLE_UNITS = {"deg": "deg", "degree": "deg", "degrees": "deg",
                "rad": "rad", "radian": "rad", "radians": "rad"}
ASF_SECTIONS = (":version", ":name", ":units", ":documentation", ":root", ":bonedata",
                ":hierarchy")
"""The section keywords of an ASF file (an AMC file that has one is a skeleton)."""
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
