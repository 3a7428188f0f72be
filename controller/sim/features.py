"""The policy's observation: the character-centric features T_E of the paper (differences to
the next reference frame) plus the current state and the design, all in the character's
heading frame (yaw removed), so one policy serves any heading and, through D, any body.

Layout (``OBS_LAYOUT``, in order; 24 bodies in SMPL order, "6D" = first two columns of a
rotation matrix):
  root_height 1 | root_rot 6 | body_pos 69 (bodies 1..23 relative to the root) |
  body_rot 138 (bodies 1..23, 6D) | root_vel 3 | root_ang_vel 3 (root frame) | hinge_vel 69 |
  ref_root_height 1 | ref_root_rot 6 | ref_pos_diff 72 | ref_rot_diff 144 (R^T R_ref, 6D) |
  ref_vel_diff 72 | ref_hinges 69 | ref_hinge_diff 69 | design 121 (normalised to [-1, 1])
"""
from __future__ import annotations

import numpy as np

from bodies.design import FIELDS
from controller.motion.vecmath import wrap_angle

N_BODIES = 24
N_HINGES = 69
OBS_LAYOUT: tuple[tuple[str, int], ...] = (
    ("root_height", 1), ("root_rot", 6), ("body_pos", 3 * (N_BODIES - 1)),
    ("body_rot", 6 * (N_BODIES - 1)), ("root_vel", 3), ("root_ang_vel", 3), ("hinge_vel", N_HINGES),
    ("ref_root_height", 1), ("ref_root_rot", 6), ("ref_pos_diff", 3 * N_BODIES),
    ("ref_rot_diff", 6 * N_BODIES), ("ref_vel_diff", 3 * N_BODIES), ("ref_hinges", N_HINGES),
    ("ref_hinge_diff", N_HINGES), ("design", len(FIELDS)),
)
OBS_DIM = sum(n for _, n in OBS_LAYOUT)


def obs_slices() -> dict[str, slice]:
    """Where each named feature lies in the observation vector."""
    out, start = {}, 0
    for name, n in OBS_LAYOUT:
        out[name] = slice(start, start + n)
        start += n
    return out


def observation(*, heading: np.ndarray, xpos: np.ndarray, xmat: np.ndarray, xvel: np.ndarray,
                root_ang_vel: np.ndarray, hinges: np.ndarray, hinge_vel: np.ndarray,
                ref_xpos: np.ndarray, ref_xmat: np.ndarray, ref_xvel: np.ndarray,
                ref_hinges: np.ndarray, design: np.ndarray) -> np.ndarray:
    """(..., OBS_DIM) features from the current state and the next reference frame, for one
    state or a batch (leading dimensions). ``heading`` (..., 3, 3) is the yaw rotation of the
    current root; positions (..., 24, 3) m, rotations (..., 24, 3, 3), body velocities
    (..., 24, 3) m/s, hinge angles/velocities (..., 69) rad, rad/s, design (..., 121).
    (Vectors and rotations go into the heading frame in one product each: this runs every
    control step.)"""
    n = N_BODIES
    lead = xpos.shape[:-2]
    flat = lambda x: x.reshape(*lead, -1)
    vectors = np.concatenate([xpos[..., 1:, :] - xpos[..., :1, :], xvel[..., :1, :],
                              ref_xpos - xpos, ref_xvel - xvel], axis=-2)
    v = vectors @ heading                                   # rows: heading^T @ vector
    Ht = np.swapaxes(heading, -1, -2)[..., None, :, :]
    rots = Ht @ np.concatenate([xmat, ref_xmat[..., :1, :, :]], axis=-3)   # (..., 25, 3, 3)
    six = flat(rots[..., :, :2])                            # (..., 25 * 6)
    rot_diff = np.swapaxes(xmat, -1, -2) @ ref_xmat
    return np.concatenate([
        xpos[..., 0, 2:3], six[..., :6], flat(v[..., :n - 1, :]), six[..., 6:6 * n],
        flat(v[..., n - 1, :]),
        root_ang_vel, hinge_vel,
        ref_xpos[..., 0, 2:3], six[..., 6 * n:], flat(v[..., n:2 * n, :]),
        flat(rot_diff[..., :, :2]), flat(v[..., 2 * n:, :]), ref_hinges,
        wrap_angle(ref_hinges - hinges), design,
    ], axis=-1)
