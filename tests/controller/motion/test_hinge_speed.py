"""Hinge paths a joint can follow (``controller.motion.hinge_speed``)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bodies import JOINTS
from controller.motion.clip import Clip
from controller.motion.hinge_speed import limit_hinge_speed
from controller.motion.importing import ImportOptions, import_clip
from controller.motion.kinematics import hinge_angles
from controller.motion.retarget import default_body
from shared_data import SHARED_MOTIONS, requires_shared

SHOULDER = JOINTS.index("L_Shoulder")


def _clip(rot: np.ndarray) -> Clip:
    T = rot.shape[0]
    return Clip(name="synthetic", category="test", fps=30.0, root_pos=np.tile([0.0, 0.0, 1.0], (T, 1)),
                rot=rot)


def _spinning_shoulder(T: int = 30) -> np.ndarray:
    """The left shoulder 2 deg from its Euler singularity (middle hinge z at -88 deg), its outer
    hinges y and x turning together by 150 deg between frames 14 and 16: at z = -90 deg the
    rotation depends on y - x only, so the arm hardly moves while two hinges spin at 55 rad/s."""
    rot = np.zeros((T, len(JOINTS), 4))
    rot[..., 0] = 1.0
    swing = np.deg2rad(np.interp(np.arange(T), [0, 14, 16, T - 1], [-20.0, -10.0, 140.0, 150.0]))
    euler = np.stack([swing - np.deg2rad(40.0), np.full(T, np.deg2rad(-88.0)), swing], axis=1)
    rot[:, SHOULDER] = Rotation.from_euler("YZX", euler).as_quat(scalar_first=True)
    return rot


def _speeds(clip: Clip, joint: str) -> np.ndarray:
    h = hinge_angles(clip)
    return np.abs(np.diff(np.stack([h[f"{joint}_{a}"] for a in "xyz"], axis=1), axis=0)) * clip.fps


def test_a_spin_near_the_singularity_is_spread_with_little_change_of_the_arm():
    body = default_body()
    clip = _clip(_spinning_shoulder())
    assert _speeds(clip, "L_Shoulder").max() > 40.0
    slowed, report = limit_hinge_speed(clip, body, max_speed=15.0)
    assert report.max_speed_before > 40.0 and report.max_speed_after < 15.5
    assert _speeds(slowed, "L_Shoulder").max() < 15.5            # as the body will read it
    # near the singularity a slow path costs the arm little: under 10 deg at worst
    change = (Rotation.from_quat(slowed.rot[:, SHOULDER], scalar_first=True).inv()
              * Rotation.from_quat(clip.rot[:, SHOULDER], scalar_first=True)).magnitude()
    assert 0.0 < change.max() < np.deg2rad(10.0)
    assert report.max_rotation_change_rad == pytest.approx(change.max(), abs=1e-6)
    # frames far from the spin and every other joint are untouched, bit for bit
    far = np.r_[0:5, 26:30]
    np.testing.assert_array_equal(slowed.rot[far], clip.rot[far])
    others = [i for i in range(len(JOINTS)) if i != SHOULDER]
    np.testing.assert_array_equal(slowed.rot[:, others], clip.rot[:, others])
    assert 0 < report.frames_changed < 20 and report.stretches == 1


def test_a_clip_within_the_speed_is_returned_as_it_is():
    rot = _spinning_shoulder()
    rot[:, SHOULDER] = rot[0, SHOULDER]
    clip = _clip(rot)
    same, report = limit_hinge_speed(clip, default_body())
    assert same is clip and report.frames_changed == 0 and report.stretches == 0


@pytest.mark.parametrize("kwargs", [{"max_speed": 0.0}, {"max_speed": float("nan")},
                                    {"speed_weight": -1.0}])
def test_bad_options_are_refused(kwargs):
    with pytest.raises(ValueError, match="must be"):
        limit_hinge_speed(_clip(_spinning_shoulder()), default_body(), **kwargs)


@requires_shared
def test_cleaning_slows_the_arm_circles_and_the_body_held_on_them_follows():
    """HDM05's backward arm circles switch a shoulder's Euler solution within a frame (111
    rad/s); held on the reference by the guide forces the body lost both hands (81 mm MPJPE)."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "scripts"))
    from guided_ceiling import guided

    path = SHARED_MOTIONS / "hdm05" / "amc" / "HDM_mm_rotateArmsBothBackward1Reps_013_120.amc"
    raw = import_clip(path)
    cleaned = import_clip(path, options=ImportOptions(clean_contacts=True))
    assert max(_speeds(raw, j).max() for j in ("L_Shoulder", "R_Shoulder")) > 90.0
    assert max(_speeds(cleaned, j).max() for j in ("L_Shoulder", "R_Shoulder")) < 17.0
    assert cleaned.meta["hinge_speed"]["frames_changed"] > 0
    assert guided(raw)["mpjpe"] > 60.0 and guided(cleaned)["mpjpe"] < 30.0
