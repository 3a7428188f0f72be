"""Small array helpers used on every control step (on arrays of a few dozen numbers, the
per-call overhead of numpy's own versions dominates)."""
from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis of two (..., 3) arrays."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped into [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def rotation_angles(R: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
    """(..., ) angle (rad) of the rotation between each pair of (..., 3, 3) matrices."""
    trace = (R * R_ref).sum(axis=(-2, -1))   # trace(R^T R_ref)
    return np.arccos(np.minimum(np.maximum(0.5 * (trace - 1.0), -1.0), 1.0))
