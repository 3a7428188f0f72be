"""Guide forces for training only: a spring-damper pulling every body towards the reference,
plus its weight held up, all scaled by ``strength`` in [0, 1].

At strength 1 a body can hardly fall, so early episodes run the whole window and the policy
learns to track with its PD targets; training anneals the strength to 0 (``controller.train.ppo``
stages), so the shipped controller never has it, and evaluation never uses it. It is not the
policy's action, so the residual-force reward term does not see it.
"""
from __future__ import annotations

import numpy as np

from controller.motion.vecmath import cross

GUIDE_STIFFNESS = 100.0   # 1/s^2 per kg: (10 rad/s)^2, slow next to the 1/30 s control step
GUIDE_DAMPING = 20.0      # 1/s per kg: critical damping at that stiffness


def guide_wrench(*, strength: float, mass: np.ndarray, xpos: np.ndarray, xvel: np.ndarray,
                 xpos_target: np.ndarray, xvel_target: np.ndarray, xipos: np.ndarray,
                 gravity: np.ndarray, stiffness: float = GUIDE_STIFFNESS,
                 damping: float = GUIDE_DAMPING) -> np.ndarray:
    """(N, 6) world-frame wrenches at the COMs of N bodies (force N, torque N*m): the force
    ``strength * m (k (x* - x) + c (v* - v) - g)`` acts at each body's joint (``xpos``), whose
    offset from the COM (``xipos``) gives the torque. Positions m, velocities m/s, masses kg."""
    force = (strength * mass)[:, None] * (stiffness * (xpos_target - xpos)
                                          + damping * (xvel_target - xvel) - gravity)
    return np.concatenate([force, cross(xpos - xipos, force)], axis=1)
