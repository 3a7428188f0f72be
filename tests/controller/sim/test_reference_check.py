"""``controller.sim.reference_check`` (``evo-design motion check``): penetration against an
independent convex-hull computation, the T-pose, joint-limit excess of a known angle, the scene
rule on a lifted clip, and the rule's margin over the team's library."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from bodies import JOINTS
from controller.motion.clip import Clip
from controller.motion.kinematics import global_matrices, joint_positions
from controller.motion.library import builtin_motion_files, import_paths
from controller.motion.retarget import default_body
from controller.motion.scene import SCENE_HEIGHT_M, SCENE_MIN_S, scene_stretch
from controller.sim.reference_check import aggregate, check_reference
from shared_data import SHARED_MOTIONS, requires_shared

BUILTIN = {p.stem: p for p in builtin_motion_files()}


@pytest.fixture(scope="module")
def body():
    return default_body()


def _pose(body, local: dict[str, Rotation], name: str = "pose") -> Clip:
    """One frame: the T-pose standing where the model stands, ``local`` rotations set."""
    rot = np.zeros((1, len(JOINTS), 4))
    rot[..., 0] = 1.0
    for joint, r in local.items():
        rot[0, JOINTS.index(joint)] = r.as_quat(scalar_first=True)
    return Clip(name=name, category="test", fps=30.0, root_pos=body.model.qpos0[None, :3], rot=rot)


def _hull_depth_mm(body, clip: Clip, a: str, b: str) -> float:
    """Penetration depth of segments a and b (mm), computed without MuJoCo: the distance from
    the origin to the surface of the convex hull of their posed points' Minkowski difference."""
    G = global_matrices(clip.rot)
    P = joint_positions(clip, body, globals_=G)

    def world(name):
        i = JOINTS.index(name)
        return P[0, i] + (body.hull_points[i] - body.geometry.joints[i]) @ G[0, i].T

    diff = (world(a)[:, None] - world(b)[None]).reshape(-1, 3)
    return 1000.0 * float(np.min(-ConvexHull(diff).equations[:, 3]))


def test_a_tpose_does_not_penetrate(body):
    check = check_reference(_pose(body, {}), body)
    assert check.max_penetration_mm == 0.0 and check.worst_pair is None
    assert check.joint_limit_excess_deg == 0.0 and check.joint_limit_hinge is None
    assert check.cleaned is False and check.moved_mm == 0.0 and not check.scene
    assert check.stance_frames == 0 and check.stance_foot_median_mm is None   # one frame: no stance


@pytest.mark.parametrize("push_rad, depth_range", [(0.5, (15.0, 35.0)), (0.7, (60.0, 100.0))])
def test_a_hand_pushed_into_the_belly_penetrates_by_the_hulls_overlap(body, push_rad, depth_range):
    # the arm hangs, the elbow bends the forearm forward, the shoulder swings the hand in
    clip = _pose(body, {"L_Shoulder": Rotation.from_euler("YZX", [1.3, 0.6, push_rad]),
                        "L_Elbow": Rotation.from_euler("Z", -1.8)})
    check = check_reference(clip, body)
    assert check.worst_pair == "Spine1-L_Wrist" and check.worst_frame == 0
    expected = _hull_depth_mm(body, clip, "Spine1", "L_Wrist")
    assert depth_range[0] < expected < depth_range[1]
    assert check.max_penetration_mm == pytest.approx(expected, abs=0.5)
    assert check.p95_penetration_mm == check.max_penetration_mm       # one frame
    assert check.before["max_penetration_mm"] == check.max_penetration_mm   # nothing cleaned


def test_penetration_percentile_counts_frames_without_overlap_as_zero(body):
    belly = _pose(body, {"L_Shoulder": Rotation.from_euler("YZX", [1.3, 0.6, 0.7]),
                         "L_Elbow": Rotation.from_euler("Z", -1.8)})
    tpose = _pose(body, {})
    frames = 20     # one frame in twenty overlaps: the 95th percentile interpolates to 5 %
    clip = replace(tpose, root_pos=np.repeat(tpose.root_pos, frames, 0),
                   rot=np.concatenate([belly.rot] + [tpose.rot] * (frames - 1)))
    check = check_reference(clip, body)
    peak = check_reference(belly, body).max_penetration_mm
    assert check.max_penetration_mm == peak and check.worst_frame == 0
    assert check.p95_penetration_mm == pytest.approx(0.05 * peak, abs=0.02)
    assert check.penetrating_frames == 1


def test_joint_limit_excess_is_the_angle_past_the_limit(body):
    lo, hi = np.degrees(body.model.jnt_range[body.model.joint("L_Knee_x").id])
    check = check_reference(_pose(body, {"L_Knee": Rotation.from_euler("X", hi + 10.0, degrees=True)}), body)
    assert check.joint_limit_hinge == "L_Knee_x"
    assert check.joint_limit_excess_deg == pytest.approx(10.0, abs=1e-3)
    inside = check_reference(_pose(body, {"L_Knee": Rotation.from_euler("X", hi - 1.0, degrees=True)}), body)
    assert inside.joint_limit_excess_deg == 0.0


@pytest.fixture(scope="module")
def builtin_clips():
    report = import_paths([BUILTIN[n] for n in ("humanoid3d_dance_b", "humanoid3d_backflip",
                                                "humanoid3d_walk")])
    assert not report.failed
    return {c.name: c for c in report.clips}


def test_a_clip_lifted_off_the_floor_is_a_scene_clip(body, builtin_clips):
    dance = builtin_clips["humanoid3d_dance_b"]
    lifted = replace(dance, root_pos=dance.root_pos + [0.0, 0.0, 1.5])
    on_floor, up = check_reference(dance, body), check_reference(lifted, body)
    assert not on_floor.scene and on_floor.high_stretch_s == 0.0
    assert up.scene and up.high_stretch_s == pytest.approx(dance.seconds + 1 / dance.fps, abs=1e-3)
    # the same poses: lifting changes neither the overlaps nor the angles
    assert up.max_penetration_mm == on_floor.max_penetration_mm
    assert up.joint_limit_excess_deg == on_floor.joint_limit_excess_deg
    summary = aggregate([on_floor, up], [{"spec": "x.bvh", "error": "x.bvh: broken"}])
    assert summary["clips"] == 2 and summary["scene"] == [dance.name]
    assert summary["failed"] == [{"spec": "x.bvh", "error": "x.bvh: broken"}]


def test_a_walk_stands_on_the_floor(body, builtin_clips):
    walk = builtin_clips["humanoid3d_walk"]
    check = check_reference(walk, body)
    assert check.stance_frames > walk.n_frames // 2       # planted by the import
    assert check.stance_foot_median_mm == pytest.approx(0.0, abs=1.0)
    assert check.stance_foot_max_mm < 5.0
    up = check_reference(replace(walk, root_pos=walk.root_pos + [0.0, 0.0, 0.3]), body)
    assert up.stance_foot_median_mm == pytest.approx(300.0, abs=1.0)


def test_a_flip_leaves_the_floor_but_is_no_scene_clip(body, builtin_clips):
    flip = builtin_clips["humanoid3d_backflip"]
    stretch_s, highest_m = scene_stretch(flip, body)
    assert 0.2 < stretch_s < SCENE_MIN_S and highest_m > SCENE_HEIGHT_M   # airborne, briefly
    assert not check_reference(flip, body).scene


SCENE_CONTENDERS = ("cmu_bvh/samples/01_14.bvh", "cmu_amc/amc/88_01.amc", "cmu_amc/amc/90_11.amc",
                    "deepmimic/data/motions/humanoid3d_sideflip.txt",
                    "hdm05/amc/HDM_bd_hopBothLegs1hops_004_120.amc")
"""01_14 (a climbing frame) and the library's clips that stay off the floor longest otherwise
(a backflip, a handspring, a side flip, a hop; measured over all 277 clips of ../shared)."""


@requires_shared
def test_only_01_14_of_the_library_is_a_scene_clip(body):
    """The rule's margin: 01_14 stays above the height 3.5 s in one stretch, no other clip of
    the library over 0.45 s."""
    report = import_paths([SHARED_MOTIONS / p for p in SCENE_CONTENDERS])
    assert len(report.clips) == len(SCENE_CONTENDERS) and not report.failed
    stretches = {c.name: scene_stretch(c, body)[0] for c in report.clips}
    assert stretches.pop("01_14") > 3.0
    assert max(stretches.values()) < 0.5
    assert [c.name for c in report.clips if check_reference(c, body).scene] == ["01_14"]
    assert [c.name for c in report.clips if c.meta["scene"]] == ["01_14"]     # flagged at import
