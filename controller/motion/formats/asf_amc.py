"""Acclaim ASF/AMC motion (CMU and HDM05 flavours) read into a ``SourceMotion``: ``read_amc``.

``read_asf`` (``controller.motion.formats.asf_file``) and ``parse_amc``
(``controller.motion.formats.amc_file``) read the two files' grammar; here they are given
meaning:
  * ``find_asf`` finds an AMC's skeleton (named for its subject or actor, beside it or in a
    sibling ``asf/`` folder), ``amc_fps`` and ``category_hint`` read an HDM05 name;
  * a bone's rotation in the world-aligned rest frame is L_b = C_b M_b C_b^-1, where C_b is its
    ``axis`` frame and M_b composes the dof rotations in the order the ``dof`` line lists them,
    the first applied first to a vector (``rx ry rz`` -> M = Rz Ry Rx); the root likewise, with
    the ``order`` line's rotation channels and C_root from ``orientation`` in the ``:root axis``
    order; R_b = R_parent(b) L_b (``amc_rotations``), as the common readers (CMU's viewer,
    CalciferZh's AMCParser) have it;
  * ``JOINT_MAP`` names the bone that plays each SMPL joint; knee and elbow angles past the
    ASF's own limits are reported (``limit_breaches``).
The SourceMotion has one joint per bone, located at the bone's start (``lfemur`` is the hip,
``ltibia`` the knee), the root as joint 0; leaf bones' end sites are not joints.

This module is the ASF/AMC reader's public API: ``AsfSkeleton``, ``read_asf``, ``AmcData``,
``parse_amc``, ``write_amc`` and ``INCH`` are importable from here too.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from controller.motion.formats.amc_file import AmcData, parse_amc, write_amc
from controller.motion.formats.asf_file import INCH, AsfSkeleton, read_asf
from controller.motion.source import MotionFormatError, NotMotionFile, SourceMotion

__all__ = ["DEFAULT_FPS", "INCH", "JOINT_MAP", "SOURCE_LIMIT_TOLERANCE_DEG", "AmcData",
           "AsfSkeleton", "amc_fps", "amc_rotations", "amc_to_source", "category_hint",
           "find_asf", "limit_breaches", "parse_amc", "read_amc", "read_asf", "write_amc"]

DEFAULT_FPS = 120.0
"""CMU and HDM05 capture at 120 Hz and AMC files carry no rate (callers fix exceptions)."""

JOINT_MAP: dict[str, str] = {
    "Pelvis": "root",
    "Spine1": "lowerback", "Spine2": "upperback", "Spine3": "thorax",
    # lowerneck starts at the thorax's end, the base of the neck. upperneck starts at chin
    # level (mid-neck) and the head bone at ear level, where the skull pivots on the atlas, so
    # the head bone's start is the skull joint; its global rotation is also the only one that
    # carries the head bone's own dofs (upperneck's would drop them), and the retargeter takes
    # each mapped joint's global rotation.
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
_HDM05_NAME = re.compile(r"^HDM_(?P<actor>[A-Za-z0-9]+)_(?P<cls>[A-Za-z0-9]+)_(?P<idx>\d+)"
                         r"_(?P<fps>\d+)$")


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
    if fps is not None:
        fps_from = "file"
    elif data.samples_per_second is not None:
        fps, fps_from = data.samples_per_second, "header"
    else:
        fps = amc_fps(path)
        fps_from = "name" if _HDM05_NAME.match(path.stem) else "default"
    return SourceMotion(
        name=path.stem, path=str(path), fmt="amc", fps=fps, fps_from=fps_from,
        rest_pose={"source": "zero pose"},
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
