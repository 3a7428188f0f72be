"""ASF/AMC import: the team's CMU and HDM05 files, Acclaim's conventions, skeleton finding,
round trips and malformed files (synthetic ones written to tmp_path)."""
from __future__ import annotations

import functools
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from controller.motion.formats.asf_amc import (
    JOINT_MAP, AsfSkeleton, category_hint, find_asf, limit_breaches, parse_amc, read_amc, read_asf,
    write_amc,
)
from controller.motion.source import MotionFormatError, NotMotionFile, SourceMotion, source_fk
from shared_data import SHARED_MOTIONS, requires_shared

HDM = SHARED_MOTIONS / "hdm05"
CMU = SHARED_MOTIONS / "cmu_amc"
CMU_FRAMES = {"05_06": 885, "05_07": 1191, "05_13": 1095, "88_01": 202, "90_02": 781,
              "90_05": 513, "90_08": 337, "90_11": 180}  # cmu_amc/SOURCE.md
HOP = "HDM_bd_hopBothLegs1hops_001_120.amc"
JOG = "HDM_bd_jogLeftCircle4StepsRstart_001_120.amc"


@functools.lru_cache(maxsize=None)
def _motion(path: Path) -> SourceMotion:
    return read_amc(path)


def _all_amc() -> list[Path]:
    return sorted((HDM / "amc").glob("*.amc")) + sorted((CMU / "amc").glob("*.amc"))


def _all_asf() -> list[Path]:
    return sorted((HDM / "asf").glob("*.asf")) + sorted((CMU / "asf").glob("*.asf"))


def _joint(m: SourceMotion, pos: np.ndarray, smpl: str) -> np.ndarray:
    return pos[:, m.joint_names.index(m.joint_map[smpl])]


def _facing(m: SourceMotion, pos: np.ndarray) -> np.ndarray:
    """(T, 3) unit horizontal facing from the hips: left x up (y up, right-handed)."""
    left = _joint(m, pos, "L_Hip") - _joint(m, pos, "R_Hip")
    f = np.cross(left, [0.0, 1.0, 0.0])
    f[:, 1] = 0
    return f / np.linalg.norm(f, axis=1, keepdims=True)


# --------------------------------------------------------------------------------- real files

@requires_shared
def test_every_asf_parses_with_plausible_rest_pose():
    files = _all_asf()
    assert len(files) == 6
    for f in files:
        s = read_asf(f)
        assert s.length_unit == 0.45 and s.length_scale == pytest.approx(0.0254 / 0.45)
        assert s.angle_unit == "deg"
        assert s.root_order == ("tx", "ty", "tz", "rx", "ry", "rz")
        assert len(s.bone_names) == 31 and s.bone_names[0] == "root"
        assert set(JOINT_MAP.values()) <= set(s.bone_names)
        ends, starts = s.rest_ends(), s.rest_positions()
        # Y up: the head's end is the highest point, the feet the lowest, both on the y axis.
        height = ends[:, 1].max() - min(ends[:, 1].min(), starts[:, 1].min())
        assert 1.4 < height < 2.0, (f.name, height)
        assert ends[:, 1].argmax() == s.index("head")
        assert abs(ends[s.index("head"), [0, 2]]).max() < 0.1
        # The left leg is on +x and the feet point +z: the body faces +z, its left is +x.
        assert starts[s.index("lfemur"), 0] > 0.05 > -0.05 > starts[s.index("rfemur"), 0]
        assert s.directions[s.index("lfoot"), 2] > 0.7 and s.directions[s.index("ltoes"), 2] > 0.99


@requires_shared
def test_every_amc_parses_with_its_skeleton():
    files = _all_amc()
    assert len(files) == 240
    for f in files:
        m = _motion(f)
        assert m.fps == 120.0 and m.up_axis == "y" and m.fmt == "amc"
        assert m.joint_map == JOINT_MAP
        assert len(m.joint_names) == 31 and m.n_frames > 40
        assert np.allclose(np.linalg.norm(m.global_rotations, axis=-1), 1.0)
        if f.name.startswith("HDM_"):
            actor = f.name.split("_")[1]
            assert find_asf(f) == (HDM / "asf" / f"HDM_{actor}.asf", None)
            assert [w for w in m.warnings if not w.startswith("impossible source angles")] == []
            assert m.category_hint == f.stem.split("_")[2]
        else:  # 05.asf, 88.asf and 90.asf are not shipped: the sibling folder's first ASF
            asf, warn = find_asf(f)
            assert asf == CMU / "asf" / "01.asf" and "bone lengths may differ" in warn
            assert m.warnings[0] == warn and m.category_hint is None
            assert m.n_frames == CMU_FRAMES[f.stem]
    assert category_hint("HDM_bd_kickFrontR1Reps_001_120.amc") == "kickFrontR1Reps"


@requires_shared
def test_knees_bent_past_a_half_turn_are_reported_with_their_frames():
    # HDM_dg_squat1Reps_026: both tibiae reach ~210 deg (the ASF allows -10..170): a knee
    # folded through the thigh, impossible source data; a clean squat of the same actor is
    # not reported
    bad = parse_amc(HDM / "amc" / "HDM_dg_squat1Reps_026_120.amc", HDM / "asf" / "HDM_dg.asf")
    lines = limit_breaches(bad)
    assert [ln.split(":")[0] for ln in lines] == ["ltibia rx", "rtibia rx"]
    assert "20 frames (0-based 80-99), 210.6 deg against the ASF's (-10, 170)" in lines[1]
    assert any(w.startswith("impossible source angles") and "rtibia rx" in w
               for w in _motion(HDM / "amc" / "HDM_dg_squat1Reps_026_120.amc").warnings)
    good = parse_amc(HDM / "amc" / "HDM_dg_squat1Reps_029_120.amc", HDM / "asf" / "HDM_dg.asf")
    assert limit_breaches(good) == []


@requires_shared
def test_hop_leaves_the_ground_and_lands():
    m = _motion(HDM / "amc" / HOP)
    pos = source_fk(m)
    feet = np.stack([_joint(m, pos, j)[:, 1] for j in ("L_Ankle", "R_Ankle", "L_Toe", "R_Toe")])
    low = feet.min(axis=0)  # the lowest foot joint per frame, metres above the file's floor
    peak = int(low.argmax())
    assert low[:5].mean() < 0.06                      # standing
    assert low[peak] - low[:5].mean() > 0.2           # both feet leave the ground (0.27 m)
    assert low[peak:].min() < low[:5].mean() + 0.02   # and come back
    assert 10 < peak < m.n_frames - 10


@requires_shared
def test_jog_moves_forward_and_knees_bend_the_right_way():
    m = _motion(HDM / "amc" / JOG)
    pos = source_fk(m)
    face = _facing(m, pos)
    vel = np.diff(m.root_positions, axis=0) * m.fps
    forward = (vel * face[:-1]).sum(axis=1)
    assert forward.mean() > 1.0  # 1.53 m/s along the facing the hips give: left/right are right
    for side in ("L", "R"):
        hip, knee, ankle = (_joint(m, pos, f"{side}_{j}") for j in ("Hip", "Knee", "Ankle"))
        thigh, shank = hip - knee, ankle - knee
        cos = (thigh * shank).sum(1) / np.linalg.norm(thigh, axis=1) / np.linalg.norm(shank, axis=1)
        flexion = 180 - np.degrees(np.arccos(np.clip(cos, -1, 1)))
        bent = flexion > 40
        assert bent.sum() > 30 and flexion.max() > 80
        # A flexed knee points forward and the foot hangs behind it.
        assert ((knee - (hip + ankle) / 2) * face).sum(1)[bent].min() > 0
        assert ((ankle - knee) * face).sum(1)[bent].max() < 0


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


_AXIS = {"x": _rx, "y": _ry, "z": _rz}


def _acclaim_fk(skel: AsfSkeleton, values: dict[str, np.ndarray], t: int) -> dict[str, np.ndarray]:
    """Bone end positions (metres) at frame t the textbook way: one bone at a time,
    R = R_parent C M C^-1 with M the dof rotations first-listed-first, end = start + R d l."""
    deg = np.pi / 180
    R, end = {}, {}
    for b, name in enumerate(skel.bone_names):
        C = np.eye(3)
        for axis in skel.axis_orders[b]:
            C = _AXIS[axis.lower()](skel.axes[b]["XYZ".index(axis)] * deg) @ C
        M, trans = np.eye(3), np.zeros(3)
        for k, dof in enumerate(skel.dofs[b]):
            v = values[name][t, k]
            if dof[0] == "r":
                M = _AXIS[dof[1]](v * deg) @ M
            elif dof[0] == "t":
                trans["xyz".index(dof[1])] = v
        local = C @ M @ C.T
        if b == 0:
            R[name], start = local, skel.root_position + trans
        else:
            parent = skel.bone_names[skel.parents[b]]
            R[name], start = R[parent] @ local, end[parent]
        end[name] = start + R[name] @ skel.directions[b] * skel.lengths[b]
    return {n: e * skel.length_scale for n, e in end.items()}


@requires_shared
@pytest.mark.parametrize("amc", [HDM / "amc" / JOG, CMU / "amc" / "90_05.amc"])
def test_source_fk_equals_textbook_acclaim_fk(amc):
    skel = read_asf(find_asf(amc)[0])
    data = parse_amc(amc, skel)
    m = _motion(amc)
    pos = source_fk(m)
    for t in range(0, m.n_frames, 97):
        ref = _acclaim_fk(skel, data.values, t)
        for b, name in enumerate(skel.bone_names):
            kids = [c for c, p in enumerate(skel.parents) if p == b]
            if kids:  # a bone's end is its children's joint
                got = pos[t, kids[0]]
            else:     # a leaf's end site: its joint plus its rotated rest vector
                vec = skel.directions[b] * skel.lengths[b] * skel.length_scale
                got = pos[t, b] + Rotation.from_quat(m.global_rotations[t, b]).apply(vec)
            np.testing.assert_allclose(got, ref[name], atol=1e-9, err_msg=f"{name} frame {t}")


@requires_shared
def test_write_parse_round_trip(tmp_path):
    src = HDM / "amc" / HOP
    skel = read_asf(find_asf(src)[0])
    data = parse_amc(src, skel)
    out = tmp_path / "HDM_bd_hopBothLegs1hops_001_120.amc"
    write_amc(out, skel, data)
    again = parse_amc(out, skel)
    np.testing.assert_array_equal(again.frame_numbers, data.frame_numbers)
    assert again.values.keys() == data.values.keys()
    for name, v in data.values.items():
        np.testing.assert_allclose(again.values[name], v, rtol=0, atol=1e-9)
    a, b = read_amc(src), read_amc(out, asf=skel)
    assert (a.name, a.fps, a.category_hint, a.joint_names) == (b.name, b.fps, b.category_hint, b.joint_names)
    np.testing.assert_allclose(b.global_rotations, a.global_rotations, atol=1e-12)
    np.testing.assert_allclose(b.root_positions, a.root_positions, atol=1e-12)
    np.testing.assert_allclose(b.rest_positions, a.rest_positions, atol=1e-12)


@requires_shared
def test_read_amc_refuses_an_asf():
    with pytest.raises(NotMotionFile):
        read_amc(HDM / "asf" / "HDM_bd.asf")


# -------------------------------------------------------------------------- synthetic files

TINY_ASF = """\
# a tiny skeleton: pelvis, two legs (one with a knee and foot), a spine and a head
:version 1.10
:name TINY
:units
  mass 1.0
  length {length}
  angle {angle}
:documentation
   written by a test
:root
   order {order}
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name lfemur
     direction 0 -1 0
     length 10
     axis 0 0 20 XYZ
    dof rx ry rz
    limits (-160.0 20.0)
           (-70.0 70.0)
           (-60.0 70.0)
  end
  begin
     id 2
     name ltibia
     direction 0 -1 0
     length 10
     axis {tibia_axis} {tibia_order}
    dof {tibia_dof}
  end
  begin
     id 3
     name lfoot
     direction 0 0 1
     length 2
     axis -90 0 20 XYZ
  end
  begin
     id 4
     name rfemur
     direction 0 -1 0
     length 10
     axis 0 0 -20 XYZ
    dof rx ry rz
  end
  begin
     id 5
     name lowerback
     direction 0 1 0
     length 8
     axis 0 0 0 XYZ
    dof rx ry rz
  end
  begin
     id 6
     name head
     direction 0 1 0
     length 4
     axis 0 0 0 XYZ
  end
:hierarchy
  begin
    root lfemur rfemur lowerback
    lfemur ltibia
    ltibia lfoot
    lowerback head
  end
"""

TINY_AMC = """\
#!OML:ASF tiny.asf
:FULLY-SPECIFIED
:DEGREES
1
root 1 20 3 10 20 30
lfemur -30 5 10
ltibia 40 5
rfemur 10 0 0
lowerback 1 2 3
2
root 1.5 20 3.5 11 21 31
lfemur -31 5 10
ltibia 41 6
rfemur 11 0 0
lowerback 1 2 3
"""


def _tiny_asf(path: Path, *, length: str = "0.45", angle: str = "deg",
              order: str = "TX TY TZ RX RY RZ", tibia_dof: str = "rx rz",
              tibia_order: str = "XYZ", tibia_axis: str = "0 0 0") -> Path:
    """The tiny skeleton; with angle="rad" its axis lines (written in degrees) are converted."""
    text = TINY_ASF.format(length=length, angle=angle, order=order, tibia_dof=tibia_dof,
                           tibia_order=tibia_order, tibia_axis=tibia_axis)
    if angle == "rad":
        text = re.sub(r"axis (\S+) (\S+) (\S+) ([XYZ]{3})", lambda m: "axis " + " ".join(
            repr(float(np.radians(float(v)))) for v in m.groups()[:3]) + " " + m[4], text)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def _write(path: Path, text: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    return path


def test_tiny_skeleton_units_and_conventions(tmp_path):
    asf = _tiny_asf(tmp_path / "tiny.asf")
    amc = _write(tmp_path / "tiny_01.amc", TINY_AMC)
    s = read_asf(asf)
    assert s.bone_names == ["root", "lfemur", "ltibia", "lfoot", "rfemur", "lowerback", "head"]
    assert s.parents == [-1, 0, 1, 2, 0, 0, 5]
    assert s.limits[1] == [(-160.0, 20.0), (-70.0, 70.0), (-60.0, 70.0)]
    np.testing.assert_allclose(s.rest_positions()[3], [0, -20 * 0.0254 / 0.45, 0])
    m = read_amc(amc)
    assert m.warnings == [] and m.up_axis == "y" and m.fps == 120.0
    assert m.joint_map == {"Pelvis": "root", "L_Hip": "lfemur", "L_Knee": "ltibia",
                           "L_Ankle": "lfoot", "R_Hip": "rfemur", "Spine1": "lowerback",
                           "Head": "head"}
    np.testing.assert_allclose(m.root_positions[1], np.array([1.5, 20, 3.5]) * 0.0254 / 0.45)
    # Root: RX RY RZ, first listed applied first -> Rz Ry Rx (scipy's extrinsic "xyz").
    np.testing.assert_allclose(
        Rotation.from_quat(m.global_rotations[0, 0]).as_matrix(),
        _rz(np.radians(30)) @ _ry(np.radians(20)) @ _rx(np.radians(10)), atol=1e-12)
    # The hip: R = R_root C M C^-1 with its frame C turned 20 deg about z; the knee below it.
    root = Rotation.from_quat(m.global_rotations[0, 0]).as_matrix()
    C = _rz(np.radians(20))
    hip = root @ C @ _rz(np.radians(10)) @ _ry(np.radians(5)) @ _rx(np.radians(-30)) @ C.T
    np.testing.assert_allclose(Rotation.from_quat(m.global_rotations[0, 1]).as_matrix(), hip, atol=1e-12)
    knee = hip @ (_rz(np.radians(5)) @ _rx(np.radians(40)))
    np.testing.assert_allclose(Rotation.from_quat(m.global_rotations[0, 2]).as_matrix(), knee, atol=1e-12)


def test_units_radians_inches_and_channel_orders(tmp_path):
    """length 1 (inches), angle rad, a shuffled root order, a z-first knee dof line and a
    ZYX axis line: each read as listed, first-listed applied first."""
    ref = read_amc(_write(tmp_path / "a" / "x.amc", TINY_AMC), asf=_tiny_asf(tmp_path / "a" / "x.asf"))
    r = np.radians
    asf = _tiny_asf(tmp_path / "b" / "x.asf", length="1", angle="rad", order="RZ RY RX TZ TY TX",
                    tibia_dof="rz rx", tibia_order="ZYX", tibia_axis="10 0 30")
    amc = TINY_AMC.replace(":DEGREES\n", "").replace(
        "root 1 20 3 10 20 30", f"root {r(30)} {r(20)} {r(10)} 3 20 1").replace(
        "root 1.5 20 3.5 11 21 31", f"root {r(31)} {r(21)} {r(11)} 3.5 20 1.5").replace(
        "ltibia 40 5", f"ltibia {r(5)} {r(40)}").replace("ltibia 41 6", f"ltibia {r(6)} {r(41)}")
    for line in ("lfemur -30 5 10", "lfemur -31 5 10", "rfemur 10 0 0", "rfemur 11 0 0",
                 "lowerback 1 2 3"):
        name, *vals = line.split()
        amc = amc.replace(line, " ".join([name] + [repr(float(r(float(v)))) for v in vals]))
    m = read_amc(_write(tmp_path / "b" / "x.amc", amc), asf=asf)
    assert read_asf(asf).length_scale == 0.0254 and read_asf(asf).angle_unit == "rad"
    np.testing.assert_allclose(m.root_positions, ref.root_positions * 0.45, atol=1e-12)
    glob = Rotation.from_quat(m.global_rotations[0]).as_matrix()
    ref_glob = Rotation.from_quat(ref.global_rotations[0]).as_matrix()
    # The root: RZ first, then RY, then RX.
    np.testing.assert_allclose(glob[0], _rx(r(10)) @ _ry(r(20)) @ _rz(r(30)), atol=1e-12)
    # Bones read the same (radian) values: the same rotations relative to their parents.
    for j, parent in ((1, 0), (4, 0), (5, 0)):
        np.testing.assert_allclose(glob[parent].T @ glob[j], ref_glob[parent].T @ ref_glob[j], atol=1e-12)
    # The knee: its axis frame C = Rx(10) Rz(30) (Z applied first), its dofs rz (5) then rx (40).
    C = _rx(r(10)) @ _rz(r(30))
    np.testing.assert_allclose(glob[1].T @ glob[2], C @ _rx(r(40)) @ _rz(r(5)) @ C.T, atol=1e-12)


def test_z_up_skeleton_reports_z(tmp_path):
    """Legs along -z, spine along +z, the foot along +y: a Z-up skeleton."""
    text = (_GOOD_ASF.replace("direction 0 0 1", "direction 0 1 0")
            .replace("direction 0 -1 0", "direction 0 0 -1")
            .replace("direction 0 1 0\n     length 8", "direction 0 0 1\n     length 8")
            .replace("direction 0 1 0\n     length 4", "direction 0 0 1\n     length 4"))
    asf = _write(tmp_path / "z.asf", text)
    assert read_amc(_write(tmp_path / "z_01.amc", TINY_AMC), asf=asf).up_axis == "z"


def test_find_asf_rules(tmp_path):
    # 1. an explicit skeleton wins
    amc = _write(tmp_path / "one" / "07_01.amc", TINY_AMC)
    _tiny_asf(tmp_path / "one" / "07.asf")
    other = _tiny_asf(tmp_path / "elsewhere" / "other.asf")
    assert find_asf(amc, other) == (other, None)
    # 2. the subject's ASF in the same folder, before any other
    _tiny_asf(tmp_path / "one" / "00.asf")
    assert find_asf(amc) == (tmp_path / "one" / "07.asf", None)
    # 3. the actor's ASF in a sibling asf/ folder
    hdm = _write(tmp_path / "hdm" / "amc" / "HDM_xy_walk2Steps_003_120.amc", TINY_AMC)
    _tiny_asf(tmp_path / "hdm" / "asf" / "HDM_aa.asf")
    _tiny_asf(tmp_path / "hdm" / "asf" / "HDM_xy.asf")
    assert find_asf(hdm) == (tmp_path / "hdm" / "asf" / "HDM_xy.asf", None)
    m = read_amc(hdm)
    assert (m.fps, m.category_hint, m.warnings) == (120.0, "walk2Steps", [])
    # 4. no ASF named for it: the first-sorted one, with a warning carried into the motion
    cmu = _write(tmp_path / "cmu" / "amc" / "09_01.amc", TINY_AMC)
    _tiny_asf(tmp_path / "cmu" / "asf" / "12.asf")
    _tiny_asf(tmp_path / "cmu" / "asf" / "02.asf")
    path, warn = find_asf(cmu)
    assert path == tmp_path / "cmu" / "asf" / "02.asf" and "bone lengths may differ" in warn
    assert read_amc(cmu).warnings == [warn]
    # 5. none at all
    lone = _write(tmp_path / "lone" / "amc" / "01_01.amc", TINY_AMC)
    with pytest.raises(MotionFormatError, match="01_01.amc.*no ASF"):
        read_amc(lone)


def test_bone_absent_from_every_frame_is_held_at_rest_and_warned(tmp_path):
    asf = _tiny_asf(tmp_path / "t.asf")
    text = "\n".join(s for s in TINY_AMC.split("\n") if not s.startswith("lowerback"))
    m = read_amc(_write(tmp_path / "t.amc", text), asf=asf)
    assert m.warnings == ["bones never listed in the AMC, held at rest: lowerback"]
    lb = m.joint_names.index("lowerback")
    np.testing.assert_allclose(m.global_rotations[:, lb], m.global_rotations[:, 0], atol=1e-12)


def test_write_amc_from_plain_arrays(tmp_path):
    skel = read_asf(_tiny_asf(tmp_path / "t.asf"))
    rng = np.random.default_rng(0)
    values = {n: rng.uniform(-90, 90, (5, len(d))) for n, d in zip(skel.bone_names, skel.dofs) if d}
    out = tmp_path / "w.amc"
    write_amc(out, skel, values)
    back = parse_amc(out, skel)
    np.testing.assert_array_equal(back.frame_numbers, np.arange(1, 6))
    for n, v in values.items():
        np.testing.assert_array_equal(back.values[n], v)  # shortest round-trip decimals: exact
    with pytest.raises(ValueError):
        write_amc(out, skel, {**values, "ltibia": np.zeros((5, 3))})


def test_fps_from_hdm05_name_only(tmp_path):
    asf = _tiny_asf(tmp_path / "t.asf")
    assert read_amc(_write(tmp_path / "HDM_aa_hop_001_60.amc", TINY_AMC), asf=asf).fps == 60.0
    assert read_amc(_write(tmp_path / "05_06.amc", TINY_AMC), asf=asf).fps == 120.0


def test_asf_given_to_read_amc_is_not_motion(tmp_path):
    asf = _tiny_asf(tmp_path / "t.asf")
    with pytest.raises(NotMotionFile):
        read_amc(asf)
    disguised = _write(tmp_path / "t.amc", asf.read_text())
    with pytest.raises(NotMotionFile):
        read_amc(disguised, asf=asf)


_GOOD_ASF = TINY_ASF.format(length="0.45", angle="deg", order="TX TY TZ RX RY RZ",
                            tibia_dof="rx rz", tibia_order="XYZ", tibia_axis="0 0 0")
_ASF_LINES = _GOOD_ASF.split("\n")


def _asf_line(text: str) -> int:
    return next(i for i, s in enumerate(_ASF_LINES, start=1) if s.strip() == text)


def _asf_case(old: str, new: str) -> tuple[str, int]:
    """The good ASF with its line ``old`` rewritten, and that line's number."""
    return _GOOD_ASF.replace(old, new, 1), _asf_line(old.strip())


_TRUNCATE_AT = _asf_line("name ltibia") + 2
BAD_ASF = {
    "truncated in a bone": ("\n".join(_ASF_LINES[:_TRUNCATE_AT]), _TRUNCATE_AT),
    "no hierarchy": (_GOOD_ASF[:_GOOD_ASF.index(":hierarchy")], _asf_line(":hierarchy")),
    "length not a number": _asf_case("length 0.45", "length abc"),
    "zero length unit": _asf_case("length 0.45", "length 0"),
    "angle unit": _asf_case("angle deg", "angle grad"),
    "direction": _asf_case("direction 0 0 1", "direction 0 zero 1"),
    "short direction": _asf_case("direction 0 0 1", "direction 0 1"),
    "axis order": _asf_case("axis -90 0 20 XYZ", "axis -90 0 20 XYQ"),
    "dof": _asf_case("dof rx rz", "dof rx rw"),
    "unknown in hierarchy": _asf_case("ltibia lfoot", "ltibia lfoto"),
    "two parents": _asf_case("lowerback head", "lowerback head lfoot"),
    "unlinked bone": (_GOOD_ASF.replace("    lowerback head\n", ""), _asf_line("name head")),
    "limits count": (_GOOD_ASF.replace("           (-60.0 70.0)\n", ""), _asf_line("(-60.0 70.0)")),
    "not a section": ("hello world\n" + _GOOD_ASF, 1),
    "empty": ("", 1),
    "binary": (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", 3),
}


@pytest.mark.parametrize("case", sorted(BAD_ASF))
def test_malformed_asf_names_file_and_line(tmp_path, case):
    text, line = BAD_ASF[case]
    path = _write(tmp_path / "bad.asf", text)
    with pytest.raises(MotionFormatError) as err:
        read_asf(path)
    assert err.value.line == line and f"bad.asf, line {line}:" in str(err.value)


_AMC_LINES = TINY_AMC.split("\n")


def _amc_line(text: str) -> int:
    return next(i for i, s in enumerate(_AMC_LINES, start=1) if s == text)


def _amc_case(old: str, new: str) -> tuple[str, int]:
    """The good AMC with its line ``old`` rewritten, and that line's number."""
    return TINY_AMC.replace(old, new, 1), _amc_line(old)


BAD_AMC = {
    "unknown bone": _amc_case("rfemur 11 0 0", "rfemr 11 0 0"),
    "too few values": _amc_case("ltibia 41 6", "ltibia 41"),
    "too many values": _amc_case("root 1 20 3 10 20 30", "root 1 20 3 10 20 30 0"),
    "not a number": _amc_case("lfemur -31 5 10", "lfemur -31 five 10"),
    "nan": _amc_case("lfemur -31 5 10", "lfemur -31 nan 10"),
    "frames out of order": (TINY_AMC.replace("\n2\n", "\n3\n"), _amc_line("2")),
    "duplicate bone": _amc_case("rfemur 10 0 0", "lfemur 10 0 0"),
    "truncated": ("\n".join(_AMC_LINES[:_amc_line("ltibia 41 6")]), _amc_line("2")),
    "bone before frame": (TINY_AMC.replace(":DEGREES\n1\n", ":DEGREES\n"), _amc_line("1")),
    "header after frames": (TINY_AMC.replace("\n2\n", "\n:DEGREES\n2\n"), _amc_line("2")),
    "empty": ("", 1),
    "blank": ("\n\n  \n", 1),
    "only header": (":FULLY-SPECIFIED\n:DEGREES\n", 3),
    "binary": (b"#!OML\n1\nroot \xff\xfe\x00\x01 junk", 3),
    "latin-1 junk": ("1\nroot \u00e9\u00e8 1 2 3 4 5\n".encode("latin-1"), 2),
}


@pytest.mark.parametrize("case", sorted(BAD_AMC))
def test_malformed_amc_names_file_and_line(tmp_path, case):
    asf = _tiny_asf(tmp_path / "tiny.asf")
    text, line = BAD_AMC[case]
    path = _write(tmp_path / "bad.amc", text)
    with pytest.raises(MotionFormatError) as err:
        read_amc(path, asf=asf)
    assert err.value.line == line and f"bad.amc, line {line}:" in str(err.value)


def test_latin1_header_is_fine(tmp_path):
    """HDM05 headers name a Latin-1 path ("f\\xfcr Bonn"): not an error."""
    asf = _tiny_asf(tmp_path / "tiny.asf")
    text = TINY_AMC.replace("#!OML:ASF tiny.asf", "#!OML:ASF X:\\f\u00fcr Bonn\\x.ASF").replace("\n", "\r\n")
    m = read_amc(_write(tmp_path / "x.amc", text.encode("latin-1")), asf=asf)
    assert m.n_frames == 2


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mangled_files_fail_cleanly(tmp_path, data):
    """Lines dropped, duplicated or overwritten with junk: a clean error or a valid parse."""
    asf_path = _tiny_asf(tmp_path / "tiny.asf")
    for base, name in ((_GOOD_ASF, "m.asf"), (TINY_AMC, "m.amc")):
        lines = base.split("\n")
        for _ in range(data.draw(st.integers(1, 3))):
            i = data.draw(st.integers(0, len(lines) - 1))
            op = data.draw(st.sampled_from(["drop", "dup", "junk"]))
            if op == "drop":
                del lines[i]
            elif op == "dup":
                lines.insert(i, lines[i])
            else:
                lines[i] = data.draw(st.text(max_size=12))
        path = _write(tmp_path / name, "\n".join(lines).encode("utf-8", "surrogatepass"))
        try:
            read_asf(path) if name.endswith(".asf") else read_amc(path, asf=asf_path)
        except (MotionFormatError, NotMotionFile):
            pass
