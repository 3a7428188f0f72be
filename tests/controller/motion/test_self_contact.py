"""Cleaning (``controller.motion.self_contact``, ``importing.clean_contacts``): a pose that
interpenetrates is moved out of it by little, a standing foot stays, a clean clip is untouched,
and ``motion check --clean-contacts``' record says what it cost."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bodies import JOINTS
from controller.motion.clip import Clip
from controller.motion.contacts import stance_masks
from controller.motion.importing import clean_contacts
from controller.motion.kinematics import clip_qpos, joint_positions
from controller.motion.library import builtin_motion_files, import_paths
from controller.motion.retarget import default_body
from controller.motion.self_contact import _clip_from_qpos, clean_self_contact
from controller.sim.reference_check import check_reference, penetrations

BELLY = {"L_Shoulder": Rotation.from_euler("YZX", [1.3, 0.6, 0.7]),
         "L_Elbow": Rotation.from_euler("Z", -1.8)}
"""The left hand swung into the belly: ~80 mm deep into Spine1 (test_reference_check.py)."""


@pytest.fixture(scope="module")
def body():
    return default_body()


@pytest.fixture(scope="module")
def walk():
    path = next(p for p in builtin_motion_files() if p.stem == "humanoid3d_walk")
    return import_paths([path]).clips[0]


def _pose_clip(body, local: dict, frames: int, name: str = "pose") -> Clip:
    rot = np.zeros((frames, len(JOINTS), 4))
    rot[..., 0] = 1.0
    for joint, r in local.items():
        rot[:, JOINTS.index(joint)] = r.as_quat(scalar_first=True)
    return Clip(name=name, category="test", fps=30.0,
                root_pos=np.repeat(body.model.qpos0[None, :3], frames, 0), rot=rot)


def _depth_mm(clip, body) -> np.ndarray:
    return penetrations(clip_qpos(clip, body), body.model).depth_m * 1000.0


def test_the_qpos_round_trip_is_exact(body, walk):
    q = clip_qpos(walk, body)
    back = _clip_from_qpos(walk, q, np.ones(walk.n_frames, bool), body)
    np.testing.assert_allclose(back.root_pos, walk.root_pos, atol=1e-12)
    dots = np.abs(np.sum(back.rot * walk.rot, axis=-1))        # the same rotations
    assert dots.min() > 1 - 1e-12


def test_a_hand_in_the_belly_comes_out_by_little(body):
    clip = _pose_clip(body, BELLY, frames=5)
    assert _depth_mm(clip, body).min() > 50.0
    cleaned, report = clean_self_contact(clip, body)
    after = _depth_mm(cleaned, body)
    assert after.max() < 1.0 and report.max_depth_after_m * 1000 < 1.0
    assert report.frames_changed == 5 and report.max_depth_before_m * 1000 > 50.0
    # the least change: the hand leaves the belly, the rest of the body hardly moves
    before_j, after_j = (joint_positions(c, body) for c in (clip, cleaned))
    moved = np.linalg.norm(after_j - before_j, axis=2)[0] * 1000.0     # (24,) mm, frame 0
    hand = [JOINTS.index(j) for j in ("L_Elbow", "L_Wrist", "L_Hand")]
    assert moved[hand].max() > 20.0
    legs = [JOINTS.index(j) for j in ("L_Knee", "R_Knee", "L_Ankle", "R_Ankle")]
    assert moved[legs].max() < 5.0
    assert 1.0 < report.moved_mean_m * 1000 < 40.0


def test_a_clip_without_overlap_is_returned_untouched(body):
    clip = _pose_clip(body, {}, frames=3)
    cleaned, report = clean_self_contact(clip, body)
    assert cleaned is clip and report.frames_changed == 0 and report.moved_max_m == 0.0


def test_frames_far_from_an_overlap_keep_their_poses_bit_for_bit(body):
    belly, tpose = _pose_clip(body, BELLY, 1), _pose_clip(body, {}, 1)
    frames = 30
    clip = replace(tpose, root_pos=np.repeat(tpose.root_pos, frames, 0),
                   rot=np.concatenate([belly.rot] * 3 + [tpose.rot] * (frames - 3)))
    cleaned, report = clean_self_contact(clip, body)
    assert report.frames_changed == 3 and _depth_mm(cleaned, body).max() < 1.0
    far = slice(3 + 9, frames)                 # beyond the smoothing's reach (4 std of 2 frames)
    np.testing.assert_array_equal(cleaned.rot[far], clip.rot[far])
    np.testing.assert_array_equal(cleaned.root_pos[far], clip.root_pos[far])


def test_a_standing_foot_stays_where_it_stands(body, walk):
    # the walk with its left hand swung into the belly from frame 10 to 20
    rot = walk.rot.copy()
    for joint, r in BELLY.items():
        rot[10:20, JOINTS.index(joint)] = r.as_quat(scalar_first=True)
    clip = replace(walk, rot=rot)
    cleaned, report, _ = clean_contacts(clip, body)
    assert report.frames_changed >= 10 and _depth_mm(cleaned, body).max() < 2.0
    ankles = [JOINTS.index(j) for j in ("L_Ankle", "R_Ankle")]
    shift = np.linalg.norm(joint_positions(cleaned, body)[:, ankles]
                           - joint_positions(clip, body)[:, ankles], axis=2)
    stance = stance_masks(clip, body)
    standing = np.stack([stance["L"], stance["R"]], axis=1)
    assert standing.sum() > 30
    # standing feet held (and planted again); a swinging foot may be lifted off the floor, or
    # moved where the hand's swing, slowed to a hinge speed a joint can follow, meets the thigh
    assert shift[standing].max() * 1000 < 10.0
    record = check_reference(cleaned, body, before=clip)
    assert record.cleaned and record.before["max_penetration_mm"] > 50.0
    assert record.max_penetration_mm < 2.0 and 0.0 < record.moved_mm < record.moved_max_mm


def test_a_hand_under_the_floor_comes_out_by_the_arm(body):
    """Lying on the back with the left arm swung 15 deg down: the hand ~94 mm under the floor.
    Cleaning lifts it out by the left arm alone (the heavy torso and the other limbs stay);
    with ``floor`` off the pose is left as it is (no segment overlaps another)."""
    from controller.motion.self_contact import CleaningOptions
    from controller.sim.reference_check import floor_penetration
    rot = np.zeros((3, len(JOINTS), 4))
    rot[..., 0] = 1.0
    rot[:, 0] = Rotation.from_euler("x", -90, degrees=True).as_quat(scalar_first=True)
    rot[:, JOINTS.index("L_Shoulder")] = Rotation.from_euler("z", 15, degrees=True).as_quat(scalar_first=True)
    root = np.repeat(body.model.qpos0[None, :3], 3, 0)
    root[:, 2] = 0.13                              # the back just above the floor
    clip = Clip(name="lying", category="test", fps=30.0, root_pos=root, rot=rot)
    depth, segment = floor_penetration(clip, body)
    assert segment == "L_Hand" and 0.08 < depth < 0.11 and _depth_mm(clip, body).max() == 0.0
    cleaned, report = clean_self_contact(clip, body)
    assert floor_penetration(cleaned, body)[0] < 0.001 and report.frames_changed == 3
    moved = np.linalg.norm(joint_positions(cleaned, body) - joint_positions(clip, body), axis=2)[0] * 1000
    arm = [JOINTS.index(j) for j in ("L_Shoulder", "L_Elbow", "L_Wrist", "L_Hand")]
    assert moved[arm].max() > 50.0
    assert np.delete(moved, arm).max() < 5.0        # the collar and neck by 4 mm at most
    kept, none = clean_self_contact(clip, body, options=CleaningOptions(floor=False))
    assert kept is clip and none.frames_changed == 0


def test_a_foot_sliding_on_the_floor_is_lifted_off_it_and_the_standing_one_stays(body, walk):
    """A reference foot that skims the floor at speed drags in the simulation (friction holds
    it while the reference slides on): the walk's swinging feet come out at the clearance."""
    import mujoco
    from controller.motion.self_contact import CleaningOptions, _Poser, _sliding_feet
    options = CleaningOptions()
    poser = _Poser(body, options)
    sliding = _sliding_feet(walk, body, poser, options.swing_speed_m_s)
    m, d = body.model, mujoco.MjData(body.model)

    def gaps(clip):
        out = {}
        for t, (q, feet) in enumerate(zip(clip_qpos(clip, body), sliding)):
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            for b in feet:
                out[t, b] = mujoco.mj_geomDistance(m, d, m.body_geomadr[b], poser._floor, 1.0, None)
        return out

    before = gaps(walk)
    assert len(before) > 20 and min(before.values()) < options.swing_clearance_m - 0.005
    cleaned, report = clean_self_contact(walk, body)
    assert report.frames_changed > 0
    assert min(gaps(cleaned).values()) > options.swing_clearance_m - 0.001
    stance = stance_masks(walk, body)
    ankles = [JOINTS.index(j) for j in ("L_Ankle", "R_Ankle")]
    shift = np.linalg.norm(joint_positions(cleaned, body)[:, ankles]
                           - joint_positions(walk, body)[:, ankles], axis=2)
    standing = np.stack([stance["L"], stance["R"]], axis=1)
    assert shift[standing].max() * 1000 < 5.0
