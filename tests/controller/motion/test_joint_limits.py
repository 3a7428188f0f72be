"""Projection of clips onto the skeleton's joint limits (``controller.motion.joint_limits``)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bodies import JOINTS
from controller.motion.clip import Clip
from controller.motion.importing import ImportOptions, import_clip
from controller.motion.joint_limits import clamp_circular, joint_bounds, project_rotations, project_to_limits
from controller.motion.kinematics import global_matrices, hinge_angles, limit_violations
from controller.motion.retarget import default_body
from shared_data import SHARED_MOTIONS, requires_shared

KNEE, ANKLE = JOINTS.index("L_Knee"), JOINTS.index("L_Ankle")


def _clip(rot: np.ndarray) -> Clip:
    T = rot.shape[0]
    return Clip(name="synthetic", category="test", fps=30.0, root_pos=np.tile([0.0, 0.0, 1.0], (T, 1)),
                rot=rot)


def _rest(T: int) -> np.ndarray:
    rot = np.zeros((T, len(JOINTS), 4))
    rot[..., 0] = 1.0
    return rot


def test_circular_clamp_takes_the_nearer_bound_around_the_circle():
    lo, hi = np.deg2rad([-5.0]), np.deg2rad([160.0])
    angles = np.deg2rad([[-150.0], [-20.0], [170.0], [90.0]])   # -150 is 210 deg of flexion
    out = np.rad2deg(clamp_circular(angles, lo, hi))[:, 0]
    np.testing.assert_allclose(out, [160.0, -5.0, 160.0, 90.0])


def test_an_overbent_knee_stops_at_its_limit_and_the_foot_keeps_its_orientation():
    rot = _rest(3)
    rot[1, KNEE] = Rotation.from_euler("x", 200, degrees=True).as_quat(scalar_first=True)
    rot[2, KNEE] = Rotation.from_euler("x", 90, degrees=True).as_quat(scalar_first=True)
    out, changed = project_rotations(rot, joint_bounds(default_body()))
    assert changed.tolist() == [False, True, False]
    np.testing.assert_array_equal(out[[0, 2]], rot[[0, 2]])     # frames in range untouched
    knee = hinge_angles(_clip(out))["L_Knee_x"]
    assert np.rad2deg(knee[1]) == pytest.approx(160.0, abs=0.01)
    # the 40 deg the knee lost went to the ankle, whose range (-50, 60) takes it
    assert np.rad2deg(hinge_angles(_clip(out))["L_Ankle_x"][1]) == pytest.approx(40.0, abs=0.01)
    G0, G1 = global_matrices(rot), global_matrices(out)
    np.testing.assert_allclose(G1[1, ANKLE], G0[1, ANKLE], atol=1e-9)


def test_projection_leaves_every_hinge_of_random_poses_in_range():
    rng = np.random.default_rng(3)
    rot = Rotation.random(20 * len(JOINTS), random_state=rng).as_quat(scalar_first=True)
    rot = rot.reshape(20, len(JOINTS), 4)
    body = default_body()
    clip, cost = project_to_limits(_clip(rot), body)
    assert cost.frames_changed == 20 and cost.max_joint_move_m > 0.1
    for t in range(20):     # unrelated poses: each one reachable on its own
        alone = _clip(clip.rot[t:t + 1])
        assert not np.any(np.stack(list(limit_violations(alone, body).values()))), t


def _smooth_random_motion(T: int, seed: int, rate: float) -> np.ndarray:
    """(T, 24, 4) local rotations, each joint turning steadily about a random axis at up to
    ``rate`` rad a frame (0.1: 3 rad/s at 30 Hz, a fast limb): a continuous motion that leaves
    the limits far."""
    rng = np.random.default_rng(seed)
    axes = Rotation.random(len(JOINTS), random_state=rng).apply([1.0, 0.0, 0.0])
    start = Rotation.random(len(JOINTS), random_state=rng)
    rate = rng.uniform(-rate, rate, len(JOINTS))                     # rad per frame
    rot = np.zeros((T, len(JOINTS), 4))
    for t in range(T):
        rot[t] = (Rotation.from_rotvec(axes * (rate * t)[:, None]) * start).as_quat(scalar_first=True)
    return rot


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_projection_of_a_continuous_motion_is_idempotent_and_in_range(seed):
    body = default_body()
    rot = _smooth_random_motion(40, seed=seed, rate=0.1)
    clip, cost = project_to_limits(_clip(rot), body)
    assert cost.frames_changed > 20
    assert not np.any(np.stack(list(limit_violations(clip, body).values())))
    again, changed = project_rotations(clip.rot, joint_bounds(body))
    assert not changed.any()
    np.testing.assert_array_equal(again, clip.rot)


def test_a_raised_arm_past_the_shoulders_range_keeps_its_hinges_continuous():
    """A left arm swung forward-up through the shoulder's singular pose (pointing straight
    ahead) and twisted past the twist's range: the hinges may not jump between frames."""
    rot = _rest(31)
    shoulder = JOINTS.index("L_Shoulder")
    for t in range(31):
        r = (Rotation.from_euler("z", -10 - 3.0 * t, degrees=True)     # swing forward
             * Rotation.from_euler("x", 90 + 2.0 * t, degrees=True))    # twist, out past 100
        rot[t, shoulder] = r.as_quat(scalar_first=True)
    out, changed = project_rotations(rot, joint_bounds(default_body()))
    assert changed.any()
    angles = hinge_angles(_clip(out))
    for hinge in ("L_Shoulder_x", "L_Shoulder_y", "L_Shoulder_z"):
        step = np.rad2deg(np.abs(np.diff(angles[hinge])))
        assert step.max() < 20.0, (hinge, step.max())


@requires_shared
def test_hdm05_squat_with_a_knee_past_200_degrees_imports_inside_the_limits():
    path = next(SHARED_MOTIONS.rglob("HDM_dg_squat1Reps_026_120.amc"))
    body = default_body()
    raw = import_clip(path, options=ImportOptions(project_limits=False))
    assert np.any(np.stack(list(limit_violations(raw, body).values())), axis=0).mean() > 0.5
    clip = import_clip(path)
    assert not np.any(np.stack(list(limit_violations(clip, body).values())))


@pytest.mark.parametrize("name", ["humanoid3d_dance_b", "humanoid3d_crawl"])
def test_imported_arm_motion_has_no_hinge_jump_past_90_degrees(name):
    """The DeepMimic dance_b and crawl raise the arms past the shoulder's range: chosen frame
    by frame, their hinges jumped 11 and 4 times by up to 179 deg between frames (30 Hz)."""
    from controller.motion.library import builtin_motion_files
    from controller.motion.vecmath import wrap_angle
    path = next(p for p in builtin_motion_files() if p.stem == name)
    clip = import_clip(path)
    steps = {h: np.rad2deg(np.abs(wrap_angle(np.diff(a)))).max() for h, a in hinge_angles(clip).items()}
    worst = max(steps, key=steps.get)
    assert steps[worst] < 90.0, (worst, steps[worst])


def test_the_fitshinge_matrices_equal_scipys_euler_rotations():
    from controller.motion.joint_limits import hinge_matrices
    angles = np.random.default_rng(5).uniform(-np.pi, np.pi, (20, 3))
    for order in ("xyz", "xzy", "yzx", "zyx"):
        for a in angles:
            np.testing.assert_allclose(hinge_matrices(order, a),
                                       Rotation.from_euler(order.upper(), a).as_matrix(), atol=1e-14)
