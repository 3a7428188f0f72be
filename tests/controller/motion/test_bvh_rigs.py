"""BVH from the animation pipelines' rigs: Mixamo, HumanIK/MotionBuilder, Rokoko, Character
Creator/iClone, Unreal, Blender Rigify and Daz files, written here from the built-in walk
(``rig_bvh_files``), each map to the SMPL joints, fold their helper bones, find their unit and
up axis, take a standing rest from the data when their rest frames are turned onto the bones,
and import to the same clip."""
import functools
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from controller.motion.formats.bvh import chain_helpers, find_joint_map, parse_bvh, read_bvh, write_bvh
from controller.motion.formats.rigs import identify_rig
from controller.motion.importing import import_clip
from controller.motion.kinematics import joint_positions
from controller.motion.library import builtin_motion_files
from controller.motion.rest_pose import pose_angles
from controller.motion.retarget import default_body
from controller.motion.source import MotionFormatError, rebase_rest, source_fk, turn_world
from rig_bvh_files import RIGS, WORLDS, write_rig_bvh

SAME_CLIP_MM = 20.0
"""Two files of one motion import to clips whose root-relative joint positions differ by less
than this, mean and max over joints and frames (the issue's bound)."""

FAMILIES = {"mixamo": "Mixamo", "humanik": "HumanIK / MotionBuilder / Rokoko",
            "rokoko": "HumanIK / MotionBuilder / Rokoko", "cc": "Character Creator / iClone",
            "unreal": "Unreal mannequin", "rigify": "Blender Rigify", "daz": "Daz Genesis"}


@functools.lru_cache(maxsize=1)
def _walk():
    path = next(p for p in builtin_motion_files() if p.stem == "humanoid3d_walk")
    return import_clip(path)


@functools.lru_cache(maxsize=None)
def _rig(key):
    return RIGS[key](default_body())


def _write(tmp_path, key, name=None, **kw):
    return write_rig_bvh(tmp_path / f"{name or key}.bvh", _rig(key), _walk(), default_body(), **kw)


def _relative(clip):
    p = joint_positions(clip, default_body())
    return p - p[:, :1]


def _difference_mm(a, b):
    """(mean, max) distance, mm, between two clips' root-relative joint positions after the one
    turn about the vertical that best aligns them (rigs face different ways: Unreal's +Y)."""
    pa, pb = _relative(a), _relative(b)
    assert pa.shape == pb.shape
    x = pa[..., :2].reshape(-1, 2)
    y = pb[..., :2].reshape(-1, 2)
    yaw = np.arctan2(np.sum(y[:, 0] * x[:, 1] - y[:, 1] * x[:, 0]), np.sum(y[:, 0] * x[:, 0] + y[:, 1] * x[:, 1]))
    pb = Rotation.from_euler("z", yaw).apply(pb.reshape(-1, 3)).reshape(pa.shape)
    d = np.linalg.norm(pa - pb, axis=-1) * 1000.0
    return float(d.mean()), float(d.max())


@functools.lru_cache(maxsize=1)
def _reference(tmp_dir):
    """The walk through Mixamo's rig (world-aligned rest frames, cm, Y up): the clip every
    other file is compared with."""
    from pathlib import Path
    return import_clip(write_rig_bvh(Path(tmp_dir) / "reference.bvh", _rig("mixamo"), _walk(), default_body()))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return _reference(str(tmp_path_factory.mktemp("reference")))


# ------------------------------------------------------------------------------------- names

@pytest.mark.parametrize("key", sorted(RIGS))
def test_each_family_maps_its_names_and_folds_helper_bones(tmp_path, key):
    rig = _rig(key)
    assert identify_rig(rig.names()).name == FAMILIES[key]
    m = read_bvh(_write(tmp_path, key))
    assert m.joint_map == rig.expected
    # every SMPL joint found; no helper bone, finger beyond the middle finger's base or toe
    # beyond the toe base is mapped: they fold into their segment
    assert len(m.joint_map) == 24
    helpers = {j.name for j in rig.joints if j.helper}
    assert bool(helpers) == (key in ("humanik", "cc", "unreal", "daz"))
    assert not helpers & set(m.joint_map.values())
    below = {j.name for j in rig.joints if j.segment in ("L_Hand", "R_Hand", "L_Toe", "R_Toe", "Head")
             and j.name not in rig.expected.values()}      # finger joints, toes, face bones
    assert below and not below & set(m.joint_map.values())


def test_the_rig_tables_do_not_claim_other_namings():
    """CMU's, 3ds Max's and the salsa files' names stay with the rule alone (no family)."""
    assert identify_rig(["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot"]).name.startswith("HumanIK")
    assert identify_rig(["Bip01", "Bip01 Pelvis", "Bip01 L Thigh", "Bip01 L Calf"]) is None
    assert identify_rig(["hip", "lThigh", "lShin", "lFoot", "abdomen", "chest"]) is None


# ------------------------------------------------------------------------------ same motion

@pytest.mark.parametrize("key", sorted(RIGS))
def test_each_family_imports_to_the_same_walk(tmp_path, key, reference):
    """Measured (mean / max mm over joints and frames): 0.00 / 0.00 for the world-aligned rigs
    (Rokoko, Rigify, Daz), 3.30 / 4.28 for the rigs whose rest frames are turned onto the bones
    (HumanIK in inches, Character Creator, Unreal after its 180 deg turn) before issue 40, whose
    rest was then the walk's most standing frame; 3.54 / 5.87 now that their rest is the T-pose
    built from the offsets (``rest_pose.standing_from_offsets``, bone twists from that frame)."""
    path = _write(tmp_path, key)
    clip = import_clip(path)
    assert clip.n_frames == reference.n_frames
    mean, worst = _difference_mm(clip, reference)
    assert mean < SAME_CLIP_MM and worst < SAME_CLIP_MM, (mean, worst)
    m = read_bvh(path)
    assert m.rest_pose["source"] == ("offsets" if _rig(key).turned_frames else "zero pose"), m.rest_pose
    print(key, m.rest_pose, f"{mean:.2f} / {worst:.2f} mm")


def test_helper_bones_inside_the_chain_are_listed_and_side_ones_are_not(tmp_path):
    """Daz's twist bones sit between the bend bone and the next joint; CC_Base's neck twist
    between its neck and head; every other family's helper bones hang off the limb."""
    expected = {"daz": {f"{s}{b}Bend": ([f"{s}{b}Twist"], f"{s}{n}") for s in "lr"
                        for b, n in (("Thigh", "Shin"), ("Shldr", "ForearmBend"), ("Forearm", "Hand"))},
                "cc": {"CC_Base_NeckTwist01": (["CC_Base_NeckTwist02"], "CC_Base_Head")}}
    for key in RIGS:
        data = parse_bvh(_write(tmp_path, key))
        found = chain_helpers(data, find_joint_map(data.joint_names, data.parents))
        names = data.joint_names
        assert {names[m]: ([names[h] for h in chain], names[k]) for m, (chain, k) in found.items()} \
            == expected.get(key, {}), key


def test_a_twist_bone_inside_the_chain_is_folded_into_its_segment(tmp_path, reference):
    """The same walk through Daz's rig written both ways a twist bone inside the chain is used:
    as a skinning aid whose extra twist the next joint undoes (``rig_bvh_files``), and as the
    bone that carries its segment's twist (the bend bone's twist locked, as Daz's are: the bend
    bone's local rotation without the twist, the next joint's relative to the twist bone).
    Both import to the world-aligned walk: the segment's rotation is read from the bone that
    leaves the next joint least twisted (``bvh.fold_chain_helpers``)."""
    path = _write(tmp_path, "daz")
    data = parse_bvh(path)
    local = data.local_rotations()
    for m, (chain, k) in chain_helpers(data, find_joint_map(data.joint_names, data.parents)).items():
        (h,) = chain
        twist = Rotation.from_quat(local[:, h])
        local[:, m] = (Rotation.from_quat(local[:, m]) * twist.inv()).as_quat()
        local[:, k] = (twist * Rotation.from_quat(local[:, k])).as_quat()
    values = data.values.copy()
    for j in range(len(data.joint_names)):
        rot = [(c[0], col) for c, col in zip(data.channels[j], data.columns(j)) if c.endswith("rotation")]
        values[:, [col for _, col in rot]] = Rotation.from_quat(local[:, j]).as_euler(
            "".join(a for a, _ in rot), degrees=True)
    carried = write_bvh(tmp_path / "daz_twist_carried.bvh", replace(data, values=values))
    for file in (path, carried):
        mean, worst = _difference_mm(import_clip(file), reference)
        assert mean < SAME_CLIP_MM and worst < SAME_CLIP_MM, (file.name, mean, worst)
        print(file.name, f"{mean:.2f} / {worst:.2f} mm")


def test_a_rotated_rest_rig_with_a_t_pose_frame_takes_it_as_rest(tmp_path, reference):
    """Character Creator's rig (turned rest frames, twist and share bones, cm, Y up) starting
    with a T-pose bind frame: that frame is the rest and is then dropped, and the clip is the
    world-aligned rig's to within rounding."""
    path = _write(tmp_path, "cc", "cc_tpose", t_pose_frame=True)
    m = read_bvh(path)
    assert any(w.startswith("rest pose taken from frame 0 (a T-pose)") for w in m.warnings), m.warnings
    assert any(w.startswith("frame 0 dropped") for w in m.warnings), m.warnings
    mean, worst = _difference_mm(import_clip(path), reference)
    assert worst < 0.1, (mean, worst)


@pytest.mark.parametrize("seed", [1, 2])
def test_how_the_rest_frames_were_baked_does_not_matter(tmp_path, seed, reference):
    """One rig (Character Creator's) baked world-aligned and turned onto its bones with two
    random rolls: the same clip."""
    aligned = import_clip(_write(tmp_path, "cc", "cc_aligned", turned_frames=False))
    turned = import_clip(_write(tmp_path, "cc", f"cc_turned{seed}", turned_frames=True, seed=seed))
    assert max(_difference_mm(aligned, reference)) < 0.1
    mean, worst = _difference_mm(turned, aligned)
    assert mean < SAME_CLIP_MM and worst < SAME_CLIP_MM, (mean, worst)


@pytest.mark.parametrize("world, turned", [(w, True) for w in sorted(WORLDS)] + [("-y", False), ("+x", False)])
def test_up_axis_of_either_sign_is_found(tmp_path, world, turned, reference):
    """Mixamo's rig in every world (Y or Z up of either sign, X up, Unreal's facing), its rest
    frames turned onto the bones, with a T-pose frame: the same clip."""
    path = _write(tmp_path, "mixamo", "mixamo_world", world=world, turned_frames=turned, t_pose_frame=True)
    m = read_bvh(path)
    assert m.up_axis == ("y" if world[1] == "y" else "z")
    assert any("world is turned" in w for w in m.warnings) == (world[0] == "-" or world[1] == "x")
    mean, worst = _difference_mm(import_clip(path), reference)
    assert worst < 0.1, (world, mean, worst)


@pytest.mark.parametrize("key", ["humanik", "cc", "unreal", "rokoko", "rigify"])
def test_unit_is_found_from_the_skeleton(tmp_path, key):
    """Inches (HumanIK), cm (CC, Unreal), m (Rokoko, Rigify): the leg comes out in metres."""
    m = read_bvh(_write(tmp_path, key))
    index = {n: k for k, n in enumerate(m.joint_names)}
    r = m.rest_positions
    leg = sum(np.linalg.norm(r[index[m.joint_map[b]]] - r[index[m.joint_map[a]]])
              for a, b in (("L_Hip", "L_Knee"), ("L_Knee", "L_Ankle")))
    body = default_body().geometry.joints
    assert leg == pytest.approx(np.linalg.norm(body[4] - body[1]) + np.linalg.norm(body[7] - body[4]), abs=1e-6)
    assert not [w for w in m.warnings if "unit" in w]


# ------------------------------------------------------------------------------- rest pose

def test_zero_pose_of_turned_frames_is_not_standing_and_the_data_has_a_t_pose(tmp_path):
    for turned in (False, True):
        path = _write(tmp_path, "unreal", f"unreal_{turned}", turned_frames=turned, t_pose_frame=True)
        data = parse_bvh(path)
        m = read_bvh(path, keep_reference_frame=True)
        index = {n: k for k, n in enumerate(data.joint_names)}
        joints = {smpl: index[src] for smpl, src in m.joint_map.items()}
        zero = pose_angles(data.rest_positions()[None], joints)
        assert zero.standing()[0] == (not turned)
        fk = source_fk(m)
        index = {n: k for k, n in enumerate(m.joint_names)}
        frames = pose_angles(fk, {smpl: index[src] for smpl, src in m.joint_map.items()})
        assert np.flatnonzero(frames.t_pose()).tolist() == [0]        # the bind frame only
        assert frames.standing()[1:].any()                             # the walk's double stances


def test_rebase_and_turn_keep_the_motion(tmp_path):
    m = read_bvh(_write(tmp_path, "cc", turned_frames=True), keep_reference_frame=True)
    fk = source_fk(m)
    r = rebase_rest(m, 7)
    np.testing.assert_allclose(source_fk(r), fk, atol=1e-9)
    assert Rotation.from_quat(r.global_rotations[7]).magnitude().max() < 1e-9
    turn = Rotation.from_euler("xyz", [30, -50, 110], degrees=True)
    t = turn_world(r, turn, "z")
    np.testing.assert_allclose(source_fk(t), turn.apply(fk.reshape(-1, 3)).reshape(fk.shape), atol=1e-9)


# --------------------------------------------------------------------------------- failures

def test_an_unmappable_rig_fails_naming_the_missing_segments(tmp_path):
    text = _write(tmp_path, "mixamo", "bones").read_text()
    # Blender's default names for an unnamed armature's legs: no side, no body word
    for k, old in enumerate(("LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot")):
        text = text.replace(f"mixamorig:{old}\n", f"Bone.00{k}\n").replace(f"mixamorig:{old}\t", f"Bone.00{k}\t")
    path = tmp_path / "bones.bvh"
    path.write_text(text)
    with pytest.raises(MotionFormatError) as info:
        read_bvh(path)
    message = str(info.value)
    assert "bones.bvh" in message and "unknown skeleton (Mixamo names)" in message, message
    assert "no joint found for SMPL's Pelvis, L_Hip, R_Hip, L_Knee, L_Ankle (nor for" in message, message
    assert all(f" {k}," in message for k in ("R_Knee", "R_Ankle", "L_Toe", "R_Toe")), message
    assert "L_Elbow" not in message.split("; joints:")[0]   # the arms were found
