"""Clips: import, retargeting quality on real clips, kinematics against MuJoCo, mirroring,
resampling, the AMASS layout, categories, split and the cache."""
import json
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bodies import JOINTS, Design, build_humanoid
from controller.motion.formats.amass import read_amass, write_amass
from controller.motion.clip import Clip, mirror, resample
from controller.motion.importing import ImportOptions, import_clip
from controller.motion.kinematics import clip_qpos, fit_to_body, hinge_angles, joint_positions, leg_length
from controller.motion.library import ClipCache, MotionLibrary, assign_splits, builtin_motion_files, import_paths
from controller.motion.clip_checks import check_clip
from controller.motion.retarget import default_body, retarget
from controller.motion.source import MotionFormatError
from shared_data import SHARED_MOTIONS, requires_shared

BUILTIN = {p.stem: p for p in builtin_motion_files()}


@pytest.fixture(scope="module")
def walk():
    return import_clip(BUILTIN["humanoid3d_walk"])


def test_builtin_clips_are_the_15_deepmimic_ones():
    assert len(BUILTIN) == 15 and "humanoid3d_cartwheel" in BUILTIN


def test_walk_moves_forward_at_walking_speed_on_level_feet(walk):
    body = default_body()
    check = check_clip(walk, body)
    assert walk.fps == 30.0 and walk.category == "walk" and walk.source_fps == pytest.approx(30.0, rel=1e-3)
    assert 1.0 <= check.root_speed_m_s <= 1.8
    assert 0.8 <= check.pelvis_min_m and check.pelvis_max_m <= 1.1
    assert check.stance_frames >= 20 and check.stance_foot_max_m <= 0.03
    assert check.lowest_point_m == pytest.approx(0.0, abs=1e-9)
    assert check.within_limits >= 0.99
    # the walk goes the way the body faces: the feet point along the direction of travel
    pos = joint_positions(walk, body)
    travel = walk.root_pos[-1, :2] - walk.root_pos[0, :2]
    toe_ahead = (pos[:, JOINTS.index("L_Toe")] - pos[:, JOINTS.index("L_Ankle")])[:, :2].mean(axis=0)
    assert travel @ toe_ahead / (np.linalg.norm(travel) * np.linalg.norm(toe_ahead)) > 0.9


def test_fk_matches_mujoco_kinematics(walk):
    body = default_body()
    m, d = body.model, mujoco.MjData(body.model)
    qpos = clip_qpos(walk, body)
    ours = joint_positions(walk, body)
    for t in range(0, walk.n_frames, 5):
        d.qpos[:] = qpos[t]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.xpos[body.body_ids], ours[t], atol=1e-6)
        G = Rotation.from_quat(d.xquat[body.body_ids], scalar_first=True)
        ref = Rotation.from_quat(walk.rot[t, 0], scalar_first=True)
        assert (G[0] * ref.inv()).magnitude() < 1e-6


def test_knee_flexes_backwards_in_the_walk(walk):
    knee = hinge_angles(walk)["L_Knee_x"]
    assert knee.max() > np.deg2rad(40) and knee.min() > np.deg2rad(-1)


def test_mirror_twice_is_identity_and_swaps_sides(walk):
    m = mirror(walk)
    assert m.name == "humanoid3d_walk_mirror" and m.mirrored
    back = mirror(m)
    assert back.name == walk.name and not back.mirrored
    np.testing.assert_allclose(back.rot, walk.rot)
    np.testing.assert_allclose(back.root_pos, walk.root_pos)
    body = default_body()
    a, b = joint_positions(walk, body), joint_positions(m, body)
    flip = np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(b[:, JOINTS.index("R_Ankle")], a[:, JOINTS.index("L_Ankle")] * flip, atol=1e-9)
    np.testing.assert_allclose(b[:, JOINTS.index("Head")], a[:, JOINTS.index("Head")] * flip, atol=1e-9)


def test_resample_keeps_frames_at_common_times_and_slerps_between(walk):
    clip60 = resample(walk, 60.0)
    assert clip60.n_frames == 2 * walk.n_frames - 1
    back = resample(clip60, 30.0)
    np.testing.assert_allclose(back.root_pos, walk.root_pos, atol=1e-9)
    ang = (Rotation.from_quat(back.rot.reshape(-1, 4), scalar_first=True)
           * Rotation.from_quat(walk.rot.reshape(-1, 4), scalar_first=True).inv()).magnitude()
    assert ang.max() < 1e-9
    mid = Rotation.from_quat(clip60.rot[1, 4], scalar_first=True)
    a, b = (Rotation.from_quat(walk.rot[k, 4], scalar_first=True) for k in (0, 1))
    halfway = a * Rotation.from_rotvec((a.inv() * b).as_rotvec() / 2)
    assert (mid * halfway.inv()).magnitude() < 1e-9


def test_clip_npz_round_trip(tmp_path, walk):
    walk.save(tmp_path / "w.npz")
    z = np.load(tmp_path / "w.npz")
    assert {"name", "category", "fps", "root_pos", "rot"} <= set(z.files)
    assert z["rot"].shape == (walk.n_frames, 24, 4)
    back = Clip.load(tmp_path / "w.npz")
    np.testing.assert_array_equal(back.rot, walk.rot)
    assert (back.name, back.category, back.fps) == (walk.name, walk.category, walk.fps)


def test_amass_layout_with_known_rotations(tmp_path):
    T = 20
    poses = np.zeros((T, 156))                  # SMPL-H: 52 joints x 3
    poses[:, :3] = Rotation.from_euler("x", 90, degrees=True).as_rotvec()   # stand up in Z-up
    poses[:, 3 * 4:3 * 4 + 3] = [0.6, 0.0, 0.0]                             # L_Knee +0.6 rad about x
    poses[:, 3 * 16:3 * 16 + 3] = [0.0, 0.0, -1.2]                          # L_Shoulder down
    trans = np.zeros((T, 3))
    trans[:, 1] = -np.linspace(0.0, 1.9, T)                                 # 1 m/s along -Y, facing -Y
    write_amass(tmp_path / "walkish.npz", poses=poses, trans=trans, fps=10.0)
    motion = read_amass(tmp_path / "walkish.npz")
    assert motion.fps == 10.0 and motion.up_axis == "z"
    clip = resample(retarget(motion, category="test"), 30.0)
    angles = hinge_angles(clip)
    assert angles["L_Knee_x"] == pytest.approx(np.full(clip.n_frames, 0.6), abs=2e-3)
    # SMPL's canonical axes conjugated into ours: -1.2 rad about canonical z (forward) lowers
    # the left arm, which is +y (backward axis) in ours.
    assert angles["L_Shoulder_y"] == pytest.approx(np.full(clip.n_frames, 1.2), abs=2e-3)
    assert Rotation.from_quat(clip.rot[:, 0], scalar_first=True).magnitude().max() < 0.02
    scale = leg_length(default_body().geometry.joints) / 0.78
    speed = np.linalg.norm(clip.root_pos[-1, :2] - clip.root_pos[0, :2]) / clip.seconds
    assert speed == pytest.approx(1.0 * scale, rel=1e-6)


def test_amass_errors_name_the_file(tmp_path):
    np.savez(tmp_path / "bad.npz", poses=np.zeros((5, 7)), trans=np.zeros((5, 3)), mocap_framerate=30.0)
    with pytest.raises(MotionFormatError, match=r"bad\.npz.*'poses' has shape"):
        read_amass(tmp_path / "bad.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(MotionFormatError, match="junk.npz: not a readable"):
        read_amass(tmp_path / "junk.npz")


def test_fit_to_another_body_scales_strides(walk):
    tall = build_humanoid(Design({"height": 1.2}))
    fitted = fit_to_body(walk, tall)
    base_stride = np.linalg.norm(walk.root_pos[-1, :2] - walk.root_pos[0, :2])
    stride = np.linalg.norm(fitted.root_pos[-1, :2] - fitted.root_pos[0, :2])
    assert stride / base_stride == pytest.approx(1.2, rel=1e-6)
    assert check_clip(fitted, tall).lowest_point_m == pytest.approx(0.0, abs=1e-9)


def test_split_is_stratified_deterministic_and_keeps_mirrors_together(walk):
    clips = []
    for cat, n in (("a", 30), ("b", 10), ("c", 3)):
        clips += [Clip(name=f"{cat}{k}", category=cat, fps=30.0, root_pos=walk.root_pos[:2],
                       rot=walk.rot[:2]) for k in range(n)]
    clips += [mirror(c) for c in clips]
    split = assign_splits(clips)
    test = [n for n, s in split.items() if s == "test" and not n.endswith("_mirror")]
    val = [n for n, s in split.items() if s == "val" and not n.endswith("_mirror")]
    assert sum(n.startswith("a") for n in test) == 3 and sum(n.startswith("b") for n in test) == 1
    assert sum(n.startswith("a") for n in val) == 3 and sum(n.startswith("b") for n in val) == 1
    assert not any(n.startswith("c") for n in test + val) and not set(test) & set(val)
    # the test split is the one assigned before the validation split existed
    assert {n for n, s in assign_splits(clips, val_fraction=0.0).items() if s == "test"} == \
        {n for n, s in split.items() if s == "test"}
    assert all(split[n + "_mirror"] == split[n] for n in split if not n.endswith("_mirror"))
    assert assign_splits(list(reversed(clips))) == split


def test_scene_clips_are_flagged_at_import_and_kept_out_of_the_splits(walk, tmp_path):
    """The import stores the scene verdict in the clip (and its file); the library gives a
    clip that stands 0.5 m up the split "scene" without moving any other clip between train
    and test; ``include_scene`` gives it its train/test place back; a checkpoint's recorded
    split is seen the same way."""
    from dataclasses import replace
    assert walk.meta["scene"] is False and walk.meta["high_stretch_s"] == 0.0
    walk.save(tmp_path / "walk.npz")
    again = Clip.load(tmp_path / "walk.npz")
    assert again.meta == json.loads(json.dumps(walk.meta))       # meta round-trips
    others = [replace(walk, name=f"w{k}", meta={}) for k in range(12)]
    up = replace(walk, name="on_a_box", root_pos=walk.root_pos + [0.0, 0.0, 0.5], meta={})
    assert walk.seconds > 1.0           # up for longer than SCENE_MIN_S
    apart = MotionLibrary(others + [up], mirrored=True)
    kept = MotionLibrary(others + [up], mirrored=True, include_scene=True)
    assert apart.split["on_a_box"] == apart.split["on_a_box_mirror"] == "scene"
    assert apart.names("scene") == ["on_a_box", "on_a_box_mirror"] == apart.scene_names()
    assert kept.split["on_a_box"] in ("train", "val", "test") and kept.names("scene") == []
    assert kept.scene_names() == ["on_a_box", "on_a_box_mirror"]
    assert {n: s for n, s in apart.split.items() if not n.startswith("on_a_box")} == \
        {n: s for n, s in kept.split.items() if not n.startswith("on_a_box")}
    recorded = {"on_a_box": "train", "w0": "test", "elsewhere": "train"}
    assert apart.stored_split(recorded) == {"on_a_box": "scene", "w0": "test", "elsewhere": "train"}
    assert kept.stored_split(recorded) == recorded
    with pytest.raises(ValueError, match="'scene'"):
        apart.names("validation")


def test_a_clip_file_with_meta_that_is_not_json_names_the_file(walk, tmp_path):
    path = tmp_path / "bad.npz"
    walk.save(path)
    with np.load(path) as z:
        arrays = dict(z)
    arrays["meta"] = np.array("{not json")
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=r"bad\.npz: meta is not JSON"):
        Clip.load(path)


def test_folder_import_reports_bad_files_and_skips_non_motion(tmp_path):
    folder = tmp_path / "mix"
    folder.mkdir()
    shutil.copy(BUILTIN["humanoid3d_jump"], folder / "humanoid3d_jump.txt")  # a copy in tmp only
    (folder / "README.md").write_text("about these clips")
    (folder / "index.csv").write_text("a,b\n")
    (folder / "humanoid3d_broken.txt").write_text('{"Frames": [[0.03, 1, 2]]}')
    (folder / "notes.txt").write_text("plain notes")
    report = import_paths([folder], cache=tmp_path / "cache")
    s = report.summary()
    assert (s["imported"], s["failed"], s["skipped"]) == (1, 1, 3)
    assert "humanoid3d_broken.txt, frame 0: expected 44 values, got 3" in report.failed[0][1]


def test_cache_hits_and_invalidates_on_change(tmp_path):
    src = tmp_path / "humanoid3d_jump.txt"
    shutil.copy(BUILTIN["humanoid3d_jump"], src)
    cache = ClipCache(tmp_path / "cache")
    first = cache.load(src, ImportOptions())
    entries = list((tmp_path / "cache").glob("*.npz"))
    assert len(entries) == 1
    again = cache.load(src, ImportOptions())
    np.testing.assert_array_equal(again.rot, first.rot)
    data = json.loads(src.read_text())
    data["Frames"] = data["Frames"][:-5]
    src.write_text(json.dumps(data))
    shorter = cache.load(src, ImportOptions())
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2 and shorter.n_frames < first.n_frames


def test_cache_code_signature_walks_every_motion_module(tmp_path):
    """The cache key's code hash covers every module of controller/motion, formats/ included,
    found by walking the folder: editing any of them, or adding one, changes it."""
    from controller.motion import library

    here = Path(library.__file__).resolve().parent
    assert library._code_signature() == library._code_signature(here) == library._IMPORTER_CODE_SIG
    copy = tmp_path / "motion"
    shutil.copytree(here, copy, ignore=shutil.ignore_patterns("__pycache__"))
    base = library._code_signature(copy)
    assert base == library._IMPORTER_CODE_SIG
    for module in ("formats/asf_file.py", "formats/amc_file.py", "formats/bvh_file.py", "clip.py"):
        original = (copy / module).read_bytes()
        (copy / module).write_bytes(original + b"# edited\n")
        assert library._code_signature(copy) != base, module
        (copy / module).write_bytes(original)
    assert library._code_signature(copy) == base
    (copy / "formats" / "new_format.py").write_text("")
    assert library._code_signature(copy) != base


def test_library_categories_and_lookup():
    library, report = MotionLibrary.load(mirrored=True)
    assert report.summary()["failed"] == 0 and len(library) == 30
    assert set(library.categories()["kick"]) == {"humanoid3d_kick", "humanoid3d_spinkick",
                                                 "humanoid3d_kick_mirror", "humanoid3d_spinkick_mirror"}
    with pytest.raises(KeyError, match="no clip named 'humanoid3d_moonwalk'"):
        library["humanoid3d_moonwalk"]


@requires_shared
def test_deepmimic_quaternions_are_normalised_on_load():
    from controller.motion.formats.deepmimic import read_deepmimic
    motion = read_deepmimic(SHARED_MOTIONS / "deepmimic" / "data" / "motions" / "humanoid3d_sideflip.txt")
    norms = np.linalg.norm(motion.global_rotations, axis=-1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-9)


@requires_shared
def test_every_shared_motion_file_imports(tmp_path):
    report = import_paths([SHARED_MOTIONS], cache=tmp_path / "cache", jobs=2)
    s = report.summary()
    assert s["failed"] == 0, report.failed[:3]
    assert s["imported"] == 277
    assert s["categories"]["dance"] >= 17 and s["categories"]["cartwheel"] == 2
    skipped = {p.rsplit("/", 1)[-1] for p, _ in report.skipped}
    assert {"humanoid3d.txt", "cmu_index_with_fps.csv", "HDM_bd.asf", "README.md"} <= skipped


@requires_shared
def test_real_clips_from_three_formats_pass_the_quality_checks():
    body = default_body()
    walk = check_clip(import_clip(SHARED_MOTIONS / "cmu_bvh" / "samples" / "02_01.bvh"), body)
    assert 1.0 <= walk.root_speed_m_s <= 1.8 and 0.8 <= walk.pelvis_min_m <= walk.pelvis_max_m <= 1.1
    assert walk.within_limits >= 0.99 and walk.stance_frames > 40 and walk.stance_foot_max_m <= 0.03
    jog = check_clip(import_clip(SHARED_MOTIONS / "hdm05" / "amc" / "HDM_mm_jogLeftCircle4StepsRstart_011_120.amc"), body)
    assert jog.within_limits >= 0.99 and jog.stance_foot_max_m <= 0.03 and jog.root_speed_m_s > 1.2
    for name in ("humanoid3d_cartwheel", "humanoid3d_crawl", "humanoid3d_walk"):
        assert check_clip(import_clip(BUILTIN[name]), body).within_limits >= 0.99, name


@requires_shared
def test_a_hop_leaves_the_ground_and_comes_back():
    from controller.motion.contacts import foot_heights
    clip = import_clip(SHARED_MOTIONS / "hdm05" / "amc" / "HDM_bd_hopBothLegs1hops_001_120.amc")
    feet = foot_heights(clip, default_body())
    low = np.minimum(feet["L"], feet["R"])
    top = int(np.argmax(low))
    assert low[top] > 0.15                          # both feet well clear of the floor
    assert low[:top].min() < 0.03 and low[top:].min() < 0.03   # and on it before and after


@requires_shared
def test_salsa_takes_its_true_rate_from_the_cmu_table():
    clip = import_clip(SHARED_MOTIONS / "cmu_bvh" / "salsa" / "60_01_scaled.bvh")
    assert clip.source_fps == 60.0 and clip.category == "dance"
    clip = import_clip(SHARED_MOTIONS / "cmu_amc" / "amc" / "88_01.amc")
    assert clip.source_fps == 60.0 and clip.category == "flip"


def test_fps_override(tmp_path):
    src = BUILTIN["humanoid3d_walk"]
    fast = import_clip(src, options=ImportOptions(fps=60.0))
    normal = import_clip(src)
    assert fast.source_fps == 60.0
    assert fast.seconds == pytest.approx(normal.seconds / 2, abs=1 / 30)


def test_index_file_lists_clips_relative_to_itself(tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    for name in ("humanoid3d_walk", "humanoid3d_kick"):
        shutil.copy(BUILTIN[name], folder / f"{name}.txt")
    (tmp_path / "mine.list").write_text("# my clips\nclips/humanoid3d_walk.txt\nclips/humanoid3d_kick.txt  # a kick\n")
    library, report = MotionLibrary.load([tmp_path / "mine.list"], cache=None)
    assert sorted(library.clips) == ["humanoid3d_kick", "humanoid3d_walk"]
    assert library.categories() == {"kick": ["humanoid3d_kick"], "walk": ["humanoid3d_walk"]}
