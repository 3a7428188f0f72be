"""Metrics against values worked out by hand on small arrays."""
import numpy as np
import pytest

from controller.sim.metrics import (accel_error, imitation_metrics, max_joint_distance,
                                    mean_joint_distance, mpjpe, mpjpe_g, succeeded, succeeded_max,
                                    success_rate)


def _pair():
    ref = np.zeros((3, 2, 3))
    ref[:, 1] = [0.0, 0.0, 1.0]           # joint 1 one metre above the root
    pred = ref.copy()
    pred[:, :, 0] += 0.1                   # the whole body 10 cm off in x
    pred[:, 1, 1] += 0.03                  # joint 1 another 3 cm off in y
    return pred, ref


def test_mpjpe_is_root_relative_and_global_is_not():
    pred, ref = _pair()
    # root-relative: the root errs 0, joint 1 errs 3 cm -> mean 15 mm
    assert mpjpe(pred, ref) == pytest.approx(15.0)
    # global: root 100 mm, joint 1 sqrt(100^2 + 30^2) mm
    assert mpjpe_g(pred, ref) == pytest.approx((100.0 + np.hypot(100.0, 30.0)) / 2)


def test_acceleration_error_uses_second_differences():
    ref = np.zeros((4, 1, 3))
    pred = ref.copy()
    pred[:, 0, 2] = [0.0, 0.001, 0.004, 0.009]    # z = t^2 mm: second difference 2 mm/frame^2
    assert accel_error(pred, ref) == pytest.approx(2.0)
    assert accel_error(pred[:2], ref[:2]) == 0.0
    # a constant offset and a constant velocity have no acceleration error
    moved = ref + np.arange(4)[:, None, None] * 0.01 + 0.5
    assert accel_error(moved, ref) == pytest.approx(0.0, abs=1e-9)


def test_success_threshold_and_rate():
    ref = np.zeros((5, 2, 3))
    pred = ref.copy()
    pred[3] += [0.3, 0.4, 0.0]                    # 0.5 m off at frame 3: exactly the threshold
    np.testing.assert_allclose(mean_joint_distance(pred, ref), [0, 0, 0, 0.5, 0])
    assert succeeded(pred, ref)
    pred[3] += [0.0, 0.0, 0.01]
    assert not succeeded(pred, ref)
    assert not succeeded(ref, ref, fell=True)
    assert success_rate([True, False, True, True]) == 0.75
    assert success_rate([]) == 0.0
    m = imitation_metrics(ref, ref)
    assert m == {"success": True, "success_max": True, "mpjpe": 0.0, "mpjpe_g": 0.0, "accel": 0.0}


def test_the_largest_distance_rule_fails_a_clip_the_mean_rule_passes():
    """UHC's rule: one joint of 24 0.6 m off (the mean 25 mm) fails it; at 0.5 m it holds."""
    ref = np.zeros((4, 24, 3))
    pred = ref.copy()
    pred[2, 7] = [0.0, 0.6, 0.0]
    np.testing.assert_allclose(max_joint_distance(pred, ref), [0, 0, 0.6, 0])
    assert succeeded(pred, ref) and not succeeded_max(pred, ref)
    assert imitation_metrics(pred, ref)["success_max"] is False
    pred[2, 7] = [0.0, 0.3, 0.4]
    assert succeeded_max(pred, ref) and not succeeded_max(pred, ref, fell=True)
    assert not succeeded_max(pred, ref, threshold_m=0.4)


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="expected two"):
        mpjpe(np.zeros((3, 2, 3)), np.zeros((3, 3, 3)))
