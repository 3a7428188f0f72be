"""The paper's imitation metrics, pure functions of joint positions (metres in, mm out).

pred, ref: (T, J, 3) joint positions of the simulated body and of the reference, joint 0 the
root (pelvis). As in UHC: MPJPE is root-relative, MPJPE-g global, the acceleration error compares
second differences per frame (mm/frame^2), and a clip succeeds when the mean joint distance
never exceeds the termination threshold (0.5 m) and the body did not fall (``success_max``:
when no joint's distance ever does, UHC's own rule).
"""
from __future__ import annotations

import numpy as np

FAIL_DISTANCE_M = 0.5
"""Mean global joint distance (m) past which an imitation counts as failed."""


def _check(pred: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred, ref = np.asarray(pred, dtype=float), np.asarray(ref, dtype=float)
    if pred.shape != ref.shape or pred.ndim != 3 or pred.shape[2] != 3:
        raise ValueError(f"expected two (T, J, 3) arrays of one shape, got {pred.shape} and {ref.shape}")
    return pred, ref


def mpjpe(pred: np.ndarray, ref: np.ndarray) -> float:
    """Mean per-joint position error after subtracting each frame's root, mm."""
    pred, ref = _check(pred, ref)
    return float(1000.0 * np.linalg.norm((pred - pred[:, :1]) - (ref - ref[:, :1]), axis=-1).mean())


def mpjpe_g(pred: np.ndarray, ref: np.ndarray) -> float:
    """Mean per-joint position error in the world frame, mm."""
    pred, ref = _check(pred, ref)
    return float(1000.0 * np.linalg.norm(pred - ref, axis=-1).mean())


def accel_error(pred: np.ndarray, ref: np.ndarray) -> float:
    """Mean difference of joint accelerations (second differences), mm/frame^2; 0 for < 3 frames."""
    pred, ref = _check(pred, ref)
    if pred.shape[0] < 3:
        return 0.0
    acc = lambda x: x[:-2] - 2.0 * x[1:-1] + x[2:]
    return float(1000.0 * np.linalg.norm(acc(pred) - acc(ref), axis=-1).mean())


def mean_joint_distance(pred: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(T,) mean global joint distance per frame, metres (the termination test)."""
    pred, ref = _check(pred, ref)
    return np.linalg.norm(pred - ref, axis=-1).mean(axis=1)


def max_joint_distance(pred: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(T,) largest global joint distance per frame, metres (UHC's termination test)."""
    pred, ref = _check(pred, ref)
    return np.linalg.norm(pred - ref, axis=-1).max(axis=1)


def succeeded_max(pred: np.ndarray, ref: np.ndarray, *, threshold_m: float = FAIL_DISTANCE_M,
                  fell: bool = False) -> bool:
    """UHC's success rule: no joint ever farther than ``threshold_m`` from its reference, and
    no fall. Stricter than ``succeeded`` (a largest distance is at least the mean)."""
    return (not fell) and bool(np.all(max_joint_distance(pred, ref) <= threshold_m))


def succeeded(pred: np.ndarray, ref: np.ndarray, *, threshold_m: float = FAIL_DISTANCE_M,
              fell: bool = False) -> bool:
    """True when the body never strayed past ``threshold_m`` (mean joint distance) nor fell."""
    return (not fell) and bool(np.all(mean_joint_distance(pred, ref) <= threshold_m))


def success_rate(outcomes) -> float:
    """Fraction of clips imitated successfully (an empty list gives 0)."""
    outcomes = np.asarray(list(outcomes), dtype=bool)
    return float(outcomes.mean()) if outcomes.size else 0.0


def imitation_metrics(pred: np.ndarray, ref: np.ndarray, *, fell: bool = False,
                      threshold_m: float = FAIL_DISTANCE_M) -> dict[str, float | bool]:
    """All of the above for one clip: success (mean rule), success_max (UHC's largest-distance
    rule), mpjpe, mpjpe_g, accel (mm)."""
    return {"success": succeeded(pred, ref, threshold_m=threshold_m, fell=fell),
            "success_max": succeeded_max(pred, ref, threshold_m=threshold_m, fell=fell),
            "mpjpe": mpjpe(pred, ref), "mpjpe_g": mpjpe_g(pred, ref), "accel": accel_error(pred, ref)}
