"""Imitation rewards: pure functions of arrays returning the total and each term, chosen from
a small registry by name (``REWARDS``).

The paper's reward r = w_p r_p + w_v r_v + w_e r_e + w_vf r_vf:
  r_p  = exp(-k_p * sum_i angle(R_i^T R^_i)^2)   body orientations (rad), all 24 bodies
  r_v  = exp(-k_v * ||q' - q^'||^2)              joint velocities (rad/s, root m/s and rad/s)
  r_e  = exp(-k_e * sum_i ||x_i - x^_i||^2)      body positions (m), world frame
  r_vf = exp(-k_vf * ||e||^2)                    residual forces in body weights
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from controller.motion.vecmath import rotation_angles


@dataclass(frozen=True)
class RewardWeights:
    w_pose: float = 0.3       # orientation term
    w_vel: float = 0.1        # joint velocity term
    w_pos: float = 0.5        # body position term
    w_rfc: float = 0.1        # residual force term
    k_pose: float = 2.0
    k_vel: float = 0.005
    k_pos: float = 5.0
    k_rfc: float = 1.0


def imitation_reward(*, xmat: np.ndarray, xmat_ref: np.ndarray, qvel: np.ndarray,
                     qvel_ref: np.ndarray, xpos: np.ndarray, xpos_ref: np.ndarray,
                     residual: np.ndarray, weights: RewardWeights = RewardWeights()):
    """The paper's four-term reward (arrays as in the module docstring) for one state, or a
    batch along leading dimensions (then each term is an array); ``residual`` holds the
    residual force magnitudes (body weights; a last dimension of 0 without RFC)."""
    w = weights
    angles = rotation_angles(xmat, xmat_ref)
    dv, dx, e = qvel - qvel_ref, xpos - xpos_ref, np.asarray(residual)
    terms = {
        "pose": np.exp(-w.k_pose * (angles * angles).sum(axis=-1)),
        "vel": np.exp(-w.k_vel * (dv * dv).sum(axis=-1)),
        "pos": np.exp(-w.k_pos * (dx * dx).sum(axis=(-2, -1))),
        "rfc": np.exp(-w.k_rfc * (e * e).sum(axis=-1)),
    }
    total = (w.w_pose * terms["pose"] + w.w_vel * terms["vel"] + w.w_pos * terms["pos"]
             + w.w_rfc * terms["rfc"])
    return total, terms


REWARDS: dict[str, Callable[..., tuple]] = {
    "imitation": imitation_reward,
}
"""Rewards by name (``EnvConfig.reward``). Every entry takes the keyword arguments the
environment passes (``xmat``, ``xmat_ref``, ``qvel``, ``qvel_ref``, ``xpos``, ``xpos_ref``,
``residual``, ``weights``) and returns the total and a dict of its terms."""


def get_reward(name: str) -> Callable[..., tuple]:
    if name not in REWARDS:
        raise ValueError(f"unknown reward {name!r}; expected one of {sorted(REWARDS)}")
    return REWARDS[name]
