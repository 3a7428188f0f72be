"""BVH import and export: the team's real CMU and salsa files, the conventions pinned on small
hand-written files, the write/read round trip, and every kind of broken file."""
import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from controller.motion.formats.bvh import (CMU_UNIT, BvhData, bvh_to_source, find_joint_map, parse_bvh, read_bvh,
                            rest_height, write_bvh)
from controller.motion.source import MotionFormatError, SourceMotion, source_fk
from shared_data import SHARED_MOTIONS, requires_shared

CMU_DIR = SHARED_MOTIONS / "cmu_bvh" / "samples"
SALSA_DIR = SHARED_MOTIONS / "cmu_bvh" / "salsa"
CMU_FILES = ("02_01.bvh", "01_14.bvh", "131_03.bvh")
SALSA_FILES = tuple(f"60_{k:02d}_scaled.bvh" for k in (1, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12, 13, 14, 15))


@functools.lru_cache(maxsize=None)
def _parsed(path: str) -> BvhData:
    return parse_bvh(path)


@functools.lru_cache(maxsize=None)
def _read(path: str, keep: bool = False) -> SourceMotion:
    return bvh_to_source(_parsed(path), keep_reference_frame=keep)


def _angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angle between quaternion arrays (..., 4), radians (sign free)."""
    return (Rotation.from_quat(q1.reshape(-1, 4)).inv() * Rotation.from_quat(q2.reshape(-1, 4))).magnitude()


def _index(m: SourceMotion) -> dict[str, int]:
    return {n: k for k, n in enumerate(m.joint_names)}


def _leg(m: SourceMotion) -> float:
    r, i = m.rest_positions, _index(m)
    h, k, a = (r[i[m.joint_map[n]]] for n in ("L_Hip", "L_Knee", "L_Ankle"))
    return float(np.linalg.norm(k - h) + np.linalg.norm(a - k))


# ---------------------------------------------------------------------------------- real files

@requires_shared
@pytest.mark.parametrize("name", CMU_FILES)
def test_cmu_samples_parse_in_metres_y_up_at_120fps(name):
    path = str(CMU_DIR / name)
    data, m = _parsed(path), _read(path)
    assert len(m.joint_names) == 31 and m.parents[0] == -1
    assert data.fps == 120.0 and m.fps == 120.0       # header ".0083333" is 1/120 printed short
    assert m.up_axis == "y" and m.fmt == "bvh" and m.name == name[:-4]
    scale = float(np.linalg.norm(m.rest_positions[5] - m.rest_positions[4])
                  / np.linalg.norm(data.rest_positions()[5] - data.rest_positions()[4]))
    assert scale == pytest.approx(CMU_UNIT, rel=1e-9)  # inferred, not given
    leg = _leg(m)
    assert 0.78 < leg < 0.88                          # hip-knee-ankle, metres
    assert 1.4 < leg / 0.49 < 2.0                     # the stature the unit was chosen by
    # The rest pose's own extent is shorter (no soles, CMU BVH's missing thorax length): measured
    # 1.42 (02_01), 1.45 (01_14), 1.37 m (131_03).
    assert 1.3 < rest_height(data, "y") * scale < 1.5
    head, feet = m.rest_positions[_index(m)["Head"]], m.rest_positions[[_index(m)[m.joint_map[a]] for a in ("L_Ankle", "R_Ankle")]]
    assert np.all(head[1] - feet[:, 1] > 0.9)         # head well above the feet along +Y
    assert not [w for w in m.warnings if "unit" in w]  # an unambiguous choice: no warning
    # The first frame's hips are where a standing person's are (01_14 starts on a climbing frame).
    assert 0.85 < m.root_positions[0, 1] < (2.0 if name == "01_14.bvh" else 1.05)


@requires_shared
@pytest.mark.parametrize("name", SALSA_FILES)
def test_salsa_files_parse_in_metres(name):
    path = str(SALSA_DIR / name)
    data, m = _parsed(path), _read(path)
    assert len(m.joint_names) == 43 and m.joint_names[0] == "hip"
    assert m.fps == 120.0                            # what the header says (the true rate is 60)
    assert m.up_axis == "y"
    np.testing.assert_allclose(m.rest_positions, data.rest_positions())  # already metres
    # A small figure: 1.19 m rest extent, leg 0.64 m (stature ~1.31 m): the unit is a guess.
    assert rest_height(data, "y") == pytest.approx(1.193, abs=0.01)
    assert _leg(m) == pytest.approx(0.642, abs=0.01)
    assert any("unit guessed" in w and "metres" in w for w in m.warnings)
    assert 0.6 < m.root_positions[0, 1] < 0.7        # standing hips


@requires_shared
def test_joint_maps_of_the_three_namings():
    cmu = _read(str(CMU_DIR / "02_01.bvh")).joint_map
    expected = {"Pelvis": "Hips", "Spine1": "LowerBack", "Spine2": "Spine", "Spine3": "Spine1",
                "Neck": "Neck", "Head": "Head"}
    for s, side in (("L", "Left"), ("R", "Right")):
        expected.update({f"{s}_Hip": f"{side}UpLeg", f"{s}_Knee": f"{side}Leg",
                         f"{s}_Ankle": f"{side}Foot", f"{s}_Toe": f"{side}ToeBase",
                         f"{s}_Collar": f"{side}Shoulder", f"{s}_Shoulder": f"{side}Arm",
                         # the wrist's flexion sits at FingerBase, at the same point as Hand
                         f"{s}_Elbow": f"{side}ForeArm", f"{s}_Wrist": f"{side}FingerBase",
                         f"{s}_Hand": f"{side}HandIndex1"})
    assert cmu == expected

    max3ds = _read(str(CMU_DIR / "131_03.bvh")).joint_map
    expected = {"Pelvis": "Hips", "Spine1": "lowerback", "Spine2": "Chest", "Spine3": "Chest2",
                "Neck": "lowerneck", "Head": "Head"}
    for s, side in (("L", "Left"), ("R", "Right")):
        expected.update({f"{s}_Hip": f"{side}Hip", f"{s}_Knee": f"{side}Knee",
                         f"{s}_Ankle": f"{side}Ankle", f"{s}_Toe": f"{side}Toe",
                         f"{s}_Collar": f"{side}Collar", f"{s}_Shoulder": f"{side}Shoulder",
                         f"{s}_Elbow": f"{side}Elbow", f"{s}_Wrist": f"{s[0].lower()}hand",
                         f"{s}_Hand": f"{s}Fingers"})
    assert max3ds == expected

    salsa = _read(str(SALSA_DIR / "60_10_scaled.bvh")).joint_map
    expected = {"Pelvis": "hip", "Spine1": "abdomen", "Spine3": "chest", "Neck": "neck", "Head": "head"}
    for s, a in (("L", "l"), ("R", "r")):
        expected.update({f"{s}_Hip": f"{a}Thigh", f"{s}_Knee": f"{a}Shin", f"{s}_Ankle": f"{a}Foot",
                         f"{s}_Collar": f"{a}Collar", f"{s}_Shoulder": f"{a}Shldr",
                         f"{s}_Elbow": f"{a}ForeArm", f"{s}_Wrist": f"{a}Hand", f"{s}_Hand": f"{a}Mid1"})
    assert salsa == expected


@requires_shared
def test_left_is_the_performers_left():
    # Y up, toes towards +Z: the performer's left is +X in both skeletons.
    for path in (CMU_DIR / "02_01.bvh", SALSA_DIR / "60_10_scaled.bvh"):
        m = _read(str(path))
        i = _index(m)
        for part in ("Hip", "Shoulder", "Wrist"):
            assert m.rest_positions[i[m.joint_map[f"L_{part}"]], 0] > m.rest_positions[i[m.joint_map[f"R_{part}"]], 0]
        assert not [w for w in m.warnings if "left" in w]


@requires_shared
def test_cmu_tpose_first_frame_is_dropped():
    path = str(CMU_DIR / "02_01.bvh")
    kept, dropped = _read(path, keep=True), _read(path)
    assert kept.n_frames == 344 and dropped.n_frames == 343
    assert any("frame 0 dropped" in w for w in dropped.warnings)
    np.testing.assert_allclose(dropped.global_rotations, kept.global_rotations[1:])
    # frame 0 is the T-pose (root unrotated), at frame 1's root position
    assert _angle(kept.global_rotations[0, 0], np.array([0, 0, 0, 1.0]))[0] < 1e-9
    np.testing.assert_allclose(kept.root_positions[0], kept.root_positions[1])
    assert _read(str(CMU_DIR / "131_03.bvh")).n_frames == 1102   # a file without one keeps all


@requires_shared
def test_0201_walks_forward_at_constant_hip_height_on_alternating_feet():
    m = _read(str(CMU_DIR / "02_01.bvh"))
    pos = source_fk(m)
    i = _index(m)
    hips = pos[:, 0]
    duration = (m.n_frames - 1) / m.fps
    speed = np.linalg.norm(hips[-1, [0, 2]] - hips[0, [0, 2]]) / duration
    assert 0.8 <= speed < 2.0                                    # measured 1.18 m/s at 120 fps
    assert hips[:, 1].std() < 0.03 and 0.9 < hips[:, 1].min() and hips[:, 1].max() < 1.05
    left = pos[:, [i["LeftFoot"], i["LeftToeBase"]], 1].min(axis=1)
    right = pos[:, [i["RightFoot"], i["RightToeBase"]], 1].min(axis=1)
    lowest = np.minimum(left, right)
    # The lower foot is always on the floor (a walk has no flight phase). The floor is a line
    # rising ~5 cm over the 3.4 m walked (the file's ground is tilted ~0.9 deg), so fit it.
    t = np.arange(m.n_frames) / m.fps
    slope, _ = np.polyfit(t, lowest, 1)
    floor_gap = lowest - np.polyval(np.polyfit(t, lowest, 1), t)
    assert abs(slope * duration) < 0.1 and np.abs(floor_gap).max() < 0.02
    # ... and the lower foot changes side at least four times (steps of ~0.5 s)
    side = np.where(left < right, 1, -1)
    assert np.count_nonzero(np.diff(side[::10])) >= 4
    # a stance foot is still: the lower foot moves < 0.5 m/s on most frames
    foot_speed = np.where(left[1:] < right[1:],
                          np.linalg.norm(np.diff(pos[:, i["LeftFoot"]], axis=0), axis=1),
                          np.linalg.norm(np.diff(pos[:, i["RightFoot"]], axis=0), axis=1)) * m.fps
    assert np.median(foot_speed) < 0.5


def _axis(a: str, deg: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotation matrices about axis a, written out by hand."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    o, z = np.ones_like(c), np.zeros_like(c)
    m = {"X": [[o, z, z], [z, c, -s], [z, s, c]], "Y": [[c, z, s], [z, o, z], [-s, z, c]],
         "Z": [[c, -s, z], [s, c, z], [z, z, o]]}[a]
    return np.moveaxis(np.array(m), -1, 0)


def _direct_fk(data: BvhData, scale: float) -> np.ndarray:
    """(T, J, 3) metres: x_j = x_p + G_p offset_j, G_j = G_p R_c1 R_c2 R_c3 (channels in listed
    order), the root at its position channels; independent of controller.motion.formats.bvh's rotations."""
    T, J = data.n_frames, len(data.joint_names)
    G = np.empty((T, J, 3, 3))
    x = np.empty((T, J, 3))
    col = 0
    for j in range(J):
        R = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
        t = np.broadcast_to(data.offsets[j], (T, 3)).copy()
        for ch in data.channels[j]:
            if ch.endswith("rotation"):
                R = R @ _axis(ch[0], data.values[:, col])
            else:
                t[:, "XYZ".index(ch[0])] = data.values[:, col]
            col += 1
        p = data.parents[j]
        G[:, j] = R if p < 0 else G[:, p] @ R
        x[:, j] = t if p < 0 else x[:, p] + np.einsum("tij,tj->ti", G[:, p], t)
    return x * scale


@requires_shared
@pytest.mark.parametrize("path,scale", [(CMU_DIR / "131_03.bvh", CMU_UNIT),
                                        (SALSA_DIR / "60_10_scaled.bvh", 1.0)])
def test_source_fk_equals_direct_bvh_fk(path, scale):
    data, m = _parsed(str(path)), _read(str(path), keep=True)
    assert m.n_frames == data.n_frames
    np.testing.assert_allclose(source_fk(m), _direct_fk(data, scale), atol=1e-9)
    np.testing.assert_allclose(m.root_positions[0], np.array(data.values[0, :3]) * scale)


@requires_shared
@pytest.mark.parametrize("order", ["XYZ", "YXZ", "XZY"])
def test_channel_order_is_read_from_the_header(tmp_path, order):
    path = str(CMU_DIR / "02_01.bvh")
    src, data = _read(path), _parsed(path)
    out = write_bvh(tmp_path / "reordered.bvh", data, rotation_order=order)
    text = out.read_text()
    rot = " ".join(f"{a}rotation" for a in order)
    assert f"CHANNELS 6 Xposition Yposition Zposition {rot}" in text
    assert "Zrotation Yrotation Xrotation" not in text
    back = read_bvh(out)
    assert parse_bvh(out).channels[3] == tuple(f"{a}rotation" for a in order)
    assert not np.allclose(parse_bvh(out).values, data.values)     # other numbers ...
    assert _angle(back.global_rotations, src.global_rotations).max() < 1e-6  # ... same rotations
    np.testing.assert_allclose(back.root_positions, src.root_positions, atol=1e-6)


def _assert_same_motion(a: SourceMotion, b: SourceMotion) -> None:
    assert a.joint_names == b.joint_names and a.parents == b.parents
    assert a.fps == b.fps and a.up_axis == b.up_axis and a.joint_map == b.joint_map
    assert a.n_frames == b.n_frames
    np.testing.assert_allclose(a.rest_positions, b.rest_positions, atol=1e-9)
    np.testing.assert_allclose(a.root_positions, b.root_positions, atol=1e-6)
    assert _angle(a.global_rotations, b.global_rotations).max() < 1e-6


@requires_shared
@pytest.mark.parametrize("path", [CMU_DIR / "02_01.bvh", SALSA_DIR / "60_10_scaled.bvh"])
def test_write_read_round_trip(tmp_path, path):
    src = _read(str(path))
    # the parsed file, in its own units and channels
    again = read_bvh(write_bvh(tmp_path / "same.bvh", _parsed(str(path))))
    _assert_same_motion(src, again)
    assert again.warnings == src.warnings
    # the SourceMotion itself, in metres (End Sites are not in it: only joints come back)
    again = read_bvh(write_bvh(tmp_path / "metres.bvh", src))
    _assert_same_motion(src, again)
    assert parse_bvh(tmp_path / "metres.bvh").channels[1] == ("Zrotation", "Xrotation", "Yrotation")


@requires_shared
def test_reading_is_fast():
    import time
    t = time.perf_counter()
    read_bvh(SALSA_DIR / "60_09_scaled.bvh")                         # 2575 frames x 132 channels
    assert time.perf_counter() - t < 2.0


# ------------------------------------------------------------------------- small written files

def _bvh_text(joints, frames, frame_time="0.0333333"):
    """BVH text: joints are (name, parent index, offset, channels, end site offset or None),
    parents before children; frames (T, C)."""
    kids = {k: [c for c, j in enumerate(joints) if j[1] == k] for k in range(len(joints))}
    out = ["HIERARCHY"]

    def emit(k, depth):
        name, parent, off, chans, end = joints[k]
        pad = "  " * depth
        out.extend([f"{pad}{'ROOT' if parent < 0 else 'JOINT'} {name}", f"{pad}{{",
                    f"{pad}  OFFSET {off[0]} {off[1]} {off[2]}",
                    f"{pad}  CHANNELS {len(chans)} {' '.join(chans)}"])
        for c in kids[k]:
            emit(c, depth + 1)
        if end is not None:
            out.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {end[0]} {end[1]} {end[2]}", f"{pad}  }}"])
        out.append(f"{pad}}}")

    emit(0, 0)
    frames = np.atleast_2d(frames)
    out += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {frame_time}"]
    out += [" ".join(f"{v:.10g}" for v in row) for row in frames]
    return "\n".join(out) + "\n"


ROT = ("Zrotation", "Xrotation", "Yrotation")
ROOT6 = ("Xposition", "Yposition", "Zposition") + ROT


def _tiny_skeleton(unit=0.01, names=None, up="y"):
    """A 9-joint standing human (metres / unit = file units), Y or Z up, facing +Z (or -Y)."""
    n = names or ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg",
                  "RightFoot", "Spine", "Head"]
    spec = [(n[0], -1, (0, 0.95, 0), ROOT6, None),
            (n[1], 0, (0.1, -0.05, 0), ROT, None), (n[2], 1, (0, -0.44, 0), ROT, None),
            (n[3], 2, (0, -0.42, 0), ROT, (0, -0.04, 0.15)),
            (n[4], 0, (-0.1, -0.05, 0), ROT, None), (n[5], 4, (0, -0.44, 0), ROT, None),
            (n[6], 5, (0, -0.42, 0), ROT, (0, -0.04, 0.15)),
            (n[7], 0, (0, 0.3, 0), ROT, None), (n[8], 7, (0, 0.3, 0), ROT, (0, 0.2, 0))]
    out = []
    for name, p, off, ch, end in spec:
        off = np.array(off, float)
        end = None if end is None else np.array(end, float)
        if up == "z":  # (x, y, z) -> (x, -z, y): Y-up to Z-up
            off = np.array([off[0], -off[2], off[1]])
            end = None if end is None else np.array([end[0], -end[2], end[1]])
        out.append((name, p, tuple(off / unit), ch, None if end is None else tuple(end / unit)))
    return out


def _write(tmp_path, text, name="m.bvh"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("unit", [1.0, 0.01, 0.001, 0.0254, CMU_UNIT])
def test_unit_inferred_from_the_skeleton(tmp_path, unit):
    joints = _tiny_skeleton(unit)
    frames = np.zeros((3, 6 + 3 * 8))
    frames[:, :3] = np.array([0.0, 0.95, 0.0]) / unit
    m = read_bvh(_write(tmp_path, _bvh_text(joints, frames)))
    assert m.rest_positions[_index(m)["LeftFoot"]] == pytest.approx([0.1, 0.95 - 0.91, 0.0], abs=1e-9)
    np.testing.assert_allclose(m.root_positions, [[0, 0.95, 0]] * 3, atol=1e-9)
    assert m.warnings == [] and m.fps == 30.0
    # an explicit scale wins
    m2 = read_bvh(tmp_path / "m.bvh", scale=unit * 2)
    assert m2.rest_positions[_index(m2)["Head"], 1] == pytest.approx(2 * 1.55)


def test_up_axis_detected_from_the_rest_pose(tmp_path):
    frames = np.zeros((2, 30))
    m = read_bvh(_write(tmp_path, _bvh_text(_tiny_skeleton(up="z"), frames)))
    assert m.up_axis == "z"
    # a skeleton standing on its head along -Y is a Y-down world: turned to +Y up, with a warning
    upside = [(n, p, (o[0], -o[1], o[2]), c, e and (e[0], -e[1], e[2])) for n, p, o, c, e in _tiny_skeleton()]
    m = read_bvh(_write(tmp_path, _bvh_text(upside, frames), "upside.bvh"))
    assert m.up_axis == "y" and any("up is -Y" in w for w in m.warnings)
    head, feet = m.rest_positions[_index(m)["Head"]], m.rest_positions[_index(m)["LeftFoot"]]
    assert head[1] - feet[1] == pytest.approx(1.51)
    # a rest whose feet-to-head line is off every axis cannot say which way is up
    tilted = [(n, p, (o[0] + o[1], o[1], o[2] + o[1]), c, e) for n, p, o, c, e in _tiny_skeleton()]
    with pytest.raises(MotionFormatError, match=r"tilted\.bvh.*up axis"):
        read_bvh(_write(tmp_path, _bvh_text(tilted, frames), "tilted.bvh"))


def test_euler_channels_compose_in_listed_order_about_parent_axes(tmp_path):
    # root ZXY at (30, 40, 50) deg, left hip XYZ at (10, 20, 70): R = R_c1 R_c2 R_c3.
    joints = _tiny_skeleton(1.0)
    joints[0] = joints[0][:3] + (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"), None)
    joints[1] = joints[1][:3] + (("Xrotation", "Yrotation", "Zrotation"), None)
    frame = np.zeros(30)
    frame[:6] = [1, 2, 3, 30, 40, 50]
    frame[6:9] = [10, 20, 70]
    m = read_bvh(_write(tmp_path, _bvh_text(joints, np.stack([frame, frame]))), scale=1.0)
    R0 = _axis("Z", np.array([30.0]))[0] @ _axis("X", np.array([40.0]))[0] @ _axis("Y", np.array([50.0]))[0]
    R1 = R0 @ _axis("X", np.array([10.0]))[0] @ _axis("Y", np.array([20.0]))[0] @ _axis("Z", np.array([70.0]))[0]
    np.testing.assert_allclose(Rotation.from_quat(m.global_rotations[0, 0]).as_matrix(), R0, atol=1e-12)
    np.testing.assert_allclose(Rotation.from_quat(m.global_rotations[0, 1]).as_matrix(), R1, atol=1e-12)
    knee = np.array([1, 2, 3]) + R0 @ [0.1, -0.05, 0] + R1 @ [0, -0.44, 0]
    np.testing.assert_allclose(source_fk(m)[0, 2], knee, atol=1e-12)


def test_position_channels_on_joints_and_offset_conventions(tmp_path):
    joints = _tiny_skeleton(1.0)
    # the left knee carries position channels (its OFFSET's values: a MotionBuilder habit)
    joints[2] = joints[2][:3] + (("Xposition", "Yposition", "Zposition", "Yrotation", "Xrotation", "Zrotation"), None)
    frames = np.zeros((2, 33))
    frames[:, :3] = [0.5, 0.95, 0.2]          # absolute root position (replaces the OFFSET)
    frames[:, 9:12] = [0, -0.44, 0]
    frames[:, 12:15] = [0, 30, 0]             # the knee's rotation channels follow its positions
    m = read_bvh(_write(tmp_path, _bvh_text(joints, frames)), scale=1.0)
    np.testing.assert_allclose(m.root_positions, [[0.5, 0.95, 0.2]] * 2)
    assert Rotation.from_quat(m.global_rotations[0, 2]).magnitude() == pytest.approx(np.radians(30))
    assert m.warnings == []
    # root displacements from the OFFSET (near zero at frame 0) are added to it
    frames[:, :3] = [[0.0, 0.0, 0.0], [0.3, 0.01, 0.0]]
    m = read_bvh(_write(tmp_path, _bvh_text(joints, frames)), scale=1.0)
    np.testing.assert_allclose(m.root_positions, [[0, 0.95, 0], [0.3, 0.96, 0]])
    # a knee translation away from its OFFSET cannot be carried (fixed bone lengths): a warning
    frames[:, 9:12] = [0, -0.5, 0]
    m = read_bvh(_write(tmp_path, _bvh_text(joints, frames)), scale=1.0)
    assert any("LeftLeg" in w and "ignored" in w for w in m.warnings)


def test_mixamo_names_and_a_reference_joint_above_the_hips(tmp_path):
    names = ["mixamorig:Hips", "mixamorig:LeftUpLeg", "mixamorig:LeftLeg", "mixamorig:LeftFoot",
             "mixamorig:RightUpLeg", "mixamorig:RightLeg", "mixamorig:RightFoot",
             "mixamorig:Spine", "mixamorig:Head"]
    joints = [("Reference", -1, (0, 0, 0), ROOT6, None)]
    joints += [(n, p + 1, o, ROT if p >= 0 else ROT, e) for n, p, o, c, e in _tiny_skeleton(0.01, names)]
    frames = np.zeros((2, 6 + 27))
    frames[:, :3] = [100, 0, 0]           # the reference moves 1 m along x and turns 90 deg about y
    frames[:, 5] = 90
    m = read_bvh(_write(tmp_path, _bvh_text(joints, frames)))
    assert m.joint_names[0] == "mixamorig:Hips" and len(m.joint_names) == 9
    assert m.joint_map["Pelvis"] == "mixamorig:Hips" and m.joint_map["L_Knee"] == "mixamorig:LeftLeg"
    assert m.joint_map["Spine3"] == "mixamorig:Spine" and m.joint_map["Head"] == "mixamorig:Head"
    assert any("Reference" in w for w in m.warnings)
    # the hips' OFFSET (0, 0.95, 0) turned by the reference's 90 deg, then moved 1 m
    np.testing.assert_allclose(m.root_positions[0], [1.0, 0.95, 0.0], atol=1e-12)
    assert Rotation.from_quat(m.global_rotations[0, 0]).magnitude() == pytest.approx(np.pi / 2)


def test_find_joint_map_on_other_namings():
    # Unreal-style suffixed sides with twist bones; a chain of 4 spine joints.
    names = ["pelvis", "thigh_l", "thigh_twist_01_l", "calf_l", "foot_l", "ball_l", "thigh_r", "calf_r",
             "foot_r", "spine_01", "spine_02", "spine_03", "spine_04", "clavicle_l", "upperarm_l",
             "lowerarm_l", "hand_l", "middle_01_l", "neck_01", "head"]
    parents = [-1, 0, 1, 2, 3, 4, 0, 6, 7, 0, 9, 10, 11, 12, 13, 14, 15, 16, 12, 18]
    got = {k: names[v] for k, v in find_joint_map(names, parents).items()}
    assert got == {"Pelvis": "pelvis", "L_Hip": "thigh_l", "L_Knee": "calf_l", "L_Ankle": "foot_l",
                   "L_Toe": "ball_l", "R_Hip": "thigh_r", "R_Knee": "calf_r", "R_Ankle": "foot_r",
                   "Spine1": "spine_01", "Spine2": "spine_03", "Spine3": "spine_04",
                   "L_Collar": "clavicle_l", "L_Shoulder": "upperarm_l", "L_Elbow": "lowerarm_l",
                   "L_Wrist": "hand_l", "L_Hand": "middle_01_l", "Neck": "neck_01", "Head": "head"}


@settings(max_examples=25, deadline=None, derandomize=True)
@given(orders=st.lists(st.permutations("XYZ"), min_size=9, max_size=9),
       seed=st.integers(0, 2**31 - 1), out_order=st.permutations("XYZ"))
def test_any_channel_orders_round_trip(tmp_path_factory, orders, seed, out_order):
    rng = np.random.default_rng(seed)
    joints = [j[:3] + ((("Xposition", "Yposition", "Zposition") if k == 0 else ())
                       + tuple(f"{a}rotation" for a in o), j[4])
              for k, (j, o) in enumerate(zip(_tiny_skeleton(), orders))]
    frames = rng.uniform(-180, 180, (4, 30))
    frames[:, :3] = [0, 95, 0] + rng.normal(0, 5, (4, 3))
    folder = tmp_path_factory.mktemp("orders")
    src = read_bvh(_write(folder, _bvh_text(joints, frames), "a.bvh"), keep_reference_frame=True)
    expected = Rotation.from_euler("".join(orders[0]), frames[:, 3:6], degrees=True)
    assert (expected.inv() * Rotation.from_quat(src.global_rotations[:, 0])).magnitude().max() < 1e-8
    back = read_bvh(write_bvh(folder / "b.bvh", parse_bvh(folder / "a.bvh"),
                              rotation_order="".join(out_order)), keep_reference_frame=True)
    _assert_same_motion(src, back)


# ----------------------------------------------------------------------------------- bad files

def _good_text():
    return _bvh_text(_tiny_skeleton(), np.zeros((3, 30)))


def _replace_line(text, n, new):
    lines = text.split("\n")
    lines[n - 1] = new
    return "\n".join(lines)


def _line_of(text, start):
    return next(i + 1 for i, s in enumerate(text.split("\n")) if s.strip().startswith(start))


GOOD = _good_text()
MOTION_LINE = _line_of(GOOD, "MOTION")
ROW1 = MOTION_LINE + 3
BAD_FILES = {
    "empty": (b"", "empty file", 1),
    "blank": (b"  \n\n\t\n", "empty file", 1),
    "binary": (b"HIERARCHY\nROOT Hips\n\x00\x01\x02\xff", "binary", 3),
    "junk": (bytes(range(128, 256)) * 10, "not a BVH file", 1),
    "not_bvh": (b"hello world\nthis is a readme\n", "not a BVH file", 1),
    "truncated_hierarchy": ("\n".join(GOOD.split("\n")[:20]).encode(), "hierarchy ends inside", 20),
    "missing_motion": (GOOD[:GOOD.index("MOTION")].encode(), "no MOTION section", None),
    "short_row": (_replace_line(GOOD, ROW1 + 1, "0 " * 29).encode(), "has 29 values", ROW1 + 1),
    "long_row": (_replace_line(GOOD, ROW1, "0 " * 31).encode(), "has 31 values", ROW1),
    "non_number": (_replace_line(GOOD, ROW1 + 2, "0 " * 12 + "abc " + "0 " * 17).encode(), "'abc' is not a finite number", ROW1 + 2),
    "nan": (_replace_line(GOOD, ROW1, "nan " + "0 " * 29).encode(), "'nan' is not a finite", ROW1),
    "fewer_rows": (GOOD.replace("Frames: 3", "Frames: 5").encode(), "only 3 frame rows", None),
    "more_rows": (GOOD.replace("Frames: 3", "Frames: 2").encode(), "more frame rows", ROW1 + 2),
    "frames_not_int": (GOOD.replace("Frames: 3", "Frames: 3.5").encode(), "not a whole number", MOTION_LINE + 1),
    "no_frames_line": (GOOD.replace("Frames: 3", "Fames: 3").encode(), "expected 'Frames: N'", MOTION_LINE + 1),
    "zero_frame_time": (GOOD.replace("Frame Time: 0.0333333", "Frame Time: 0").encode(), "not positive", MOTION_LINE + 2),
    "negative_frame_time": (GOOD.replace("Frame Time: 0.0333333", "Frame Time: -0.01").encode(), "not positive", MOTION_LINE + 2),
    "bad_frame_time": (GOOD.replace("Frame Time: 0.0333333", "Frame Time: fast").encode(), "not a number", MOTION_LINE + 2),
    "unknown_channel": (GOOD.replace("Xrotation", "Wrotation", 1).encode(), "unknown channel 'Wrotation'", 5),
    "channel_count": (GOOD.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 4 Zrotation Xrotation Yrotation", 1).encode(), "lists 4 channels but only 3 before 'JOINT'", 10),
    "bad_offset": (GOOD.replace("OFFSET 10.0", "OFFSET ten", 1).encode(), "'ten' is not a number", 8),
    "duplicate_joint": (GOOD.replace("RightUpLeg", "LeftUpLeg").encode(), "appears twice", None),
    "second_root": (GOOD.replace("MOTION", "ROOT Other\n{\n}\nMOTION").encode(), "a second ROOT", MOTION_LINE),
    "zero_frames": (GOOD.replace("Frames: 3", "Frames: 0").encode(), "more frame rows", ROW1),
    "unknown_skeleton": (GOOD.replace("Left", "Port").replace("Right", "Starboard").encode(), "unknown skeleton", None),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_malformed_files_raise_motion_format_error(tmp_path, case):
    content, message, line = BAD_FILES[case]
    path = tmp_path / f"bad_{case}.bvh"
    path.write_bytes(content)
    with pytest.raises(MotionFormatError) as info:
        read_bvh(path)
    text = str(info.value)
    assert f"bad_{case}.bvh" in text and message in text, text
    if line is not None:
        assert f"line {line}:" in text and info.value.line == line, text


def test_missing_file_and_bad_scale(tmp_path):
    with pytest.raises(MotionFormatError, match="nothing.bvh.*cannot read"):
        read_bvh(tmp_path / "nothing.bvh")
    path = _write(tmp_path, GOOD)
    with pytest.raises(ValueError, match="scale"):
        read_bvh(path, scale=-1.0)


def test_huge_junk_line_fails_fast(tmp_path):
    import time
    path = tmp_path / "big.bvh"
    path.write_text("x" * 5_000_000)
    t = time.perf_counter()
    with pytest.raises(MotionFormatError, match="not a BVH file"):
        read_bvh(path)
    assert time.perf_counter() - t < 2.0
