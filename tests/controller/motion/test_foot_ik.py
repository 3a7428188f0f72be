"""Leg IK that plants a standing foot where lowering the clip cannot (``controller.motion.foot_ik``)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bodies import JOINTS
from controller.motion.clip import Clip
from controller.motion.foot_ik import lower_foot
from controller.motion.importing import import_clip
from controller.motion.kinematics import global_matrices, joint_positions
from controller.motion.clip_checks import check_clip
from controller.motion.retarget import default_body
from shared_data import SHARED_MOTIONS, requires_shared

HIP, KNEE, ANKLE = (JOINTS.index(f"L_{j}") for j in ("Hip", "Knee", "Ankle"))


def _bent_leg_clip(T: int = 3) -> Clip:
    rot = np.zeros((T, len(JOINTS), 4))
    rot[..., 0] = 1.0
    rot[:, HIP] = Rotation.from_euler("x", -40, degrees=True).as_quat(scalar_first=True)  # forward
    rot[:, KNEE] = Rotation.from_euler("x", 70, degrees=True).as_quat(scalar_first=True)
    return Clip(name="bent", category="test", fps=30.0, root_pos=np.tile([0.0, 0.0, 1.0], (T, 1)), rot=rot)


def test_the_ankle_goes_down_by_the_drop_with_hip_and_foot_orientation_kept():
    body = default_body()
    clip = _bent_leg_clip()
    drop = np.array([0.0, 0.05, 0.12])
    out = lower_foot(clip, body, side="L", drop_m=drop)
    before, after = joint_positions(clip, body), joint_positions(out, body)
    np.testing.assert_allclose(after[:, ANKLE, 2], before[:, ANKLE, 2] - drop, atol=2e-3)
    np.testing.assert_allclose(after[:, HIP], before[:, HIP], atol=1e-12)
    np.testing.assert_allclose(global_matrices(out.rot)[:, ANKLE], global_matrices(clip.rot)[:, ANKLE],
                               atol=1e-9)
    np.testing.assert_array_equal(out.rot[0], clip.rot[0])         # no drop, no change
    # the other leg and the upper body are untouched
    others = [j for j in range(len(JOINTS)) if j not in (HIP, KNEE, ANKLE)]
    np.testing.assert_allclose(out.rot[:, others], clip.rot[:, others], atol=1e-12)


def test_a_straight_leg_cannot_reach_further_and_keeps_its_pose():
    body = default_body()
    rot = np.zeros((2, len(JOINTS), 4))
    rot[..., 0] = 1.0
    clip = Clip(name="straight", category="test", fps=30.0, root_pos=np.tile([0.0, 0.0, 1.0], (2, 1)),
                rot=rot)
    out = lower_foot(clip, body, side="L", drop_m=np.array([0.1, 0.1]))
    # a straight leg is already at full reach: the knee would have to hyperextend past -5 deg
    assert joint_positions(out, body)[:, ANKLE, 2] == pytest.approx(joint_positions(clip, body)[:, ANKLE, 2], abs=2e-3)


def test_bad_drops_are_rejected():
    body, clip = default_body(), _bent_leg_clip()
    with pytest.raises(ValueError, match="side"):
        lower_foot(clip, body, side="X", drop_m=np.zeros(3))
    with pytest.raises(ValueError, match="drop_m"):
        lower_foot(clip, body, side="L", drop_m=np.array([0.0, -0.1, 0.0]))


@requires_shared
def test_lying_with_the_knees_up_plants_the_feet():
    """HDM05 lieDownFloor: our thicker torso reaches the floor first; before the leg IK the
    standing feet hung up to 11 cm above it."""
    clip = import_clip(next(SHARED_MOTIONS.rglob("HDM_mm_lieDownFloor_015_120.amc")))
    check = check_clip(clip, default_body())
    assert check.stance_frames > 100 and check.stance_foot_max_m <= 0.03
    assert check.within_limits == 1.0
