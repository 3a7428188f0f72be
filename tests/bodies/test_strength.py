"""The strength law (``bodies.strength``): torque limits follow the size of what moves, not the
tissue's mass, and the base body keeps its motors."""
import numpy as np
import pytest

from bodies import ACTUATED_JOINTS, Design, build_humanoid
from bodies.measures import measure
from bodies.skeleton import BASE_GEAR, hinge_names
from bodies.strength import LIMIT_RANGE, MUSCLE_SEGMENT, strength_factors, torque_limits


@pytest.fixture(scope="module")
def base():
    return build_humanoid(Design.default())


def _ratio(design: Design, base) -> np.ndarray:
    return build_humanoid(design).model.actuator_gear[:, 0] / base.model.actuator_gear[:, 0]


def test_the_base_body_keeps_its_motors(base):
    assert strength_factors(Design.default()) == {j: 1.0 for j in ACTUATED_JOINTS}
    for j in ACTUATED_JOINTS:
        for hinge in hinge_names(j):
            assert base.model.actuator(hinge).gear[0] == BASE_GEAR[j]


def test_tissue_mass_leaves_strength_alone(base):
    heavy = Design.default().with_values({"weight": 1.2, "density.L_Hip": 2500.0,
                                          "beta.weight": 1.0})
    np.testing.assert_array_equal(_ratio(heavy, base), 1.0)
    lean = Design.default().with_values({"beta.weight": 0.2})  # between grid values
    np.testing.assert_allclose(_ratio(lean, base), 1.0, rtol=1e-12)


def test_uniform_scale_is_cubed_and_strength_per_kg_kept(base):
    for s in (0.8, 1.2):
        r = _ratio(Design.default().with_values({"height": s}), base)
        np.testing.assert_allclose(r, s ** 3, rtol=1e-9)
    m0, m = measure(Design.default()), measure(Design.default().with_values({"height": 0.8}))
    assert m.torque_nm / m.mass_kg == pytest.approx(m0.torque_nm / m0.mass_kg, rel=1e-6)


def test_a_thicker_thigh_strengthens_the_knee_only(base):
    limits = torque_limits(Design.default().with_values({"size.L_Hip": 1.3}))
    assert MUSCLE_SEGMENT["L_Knee"] == "L_Hip"
    for j in ACTUATED_JOINTS:
        expected = BASE_GEAR[j] * (1.3 ** 3 if j == "L_Knee" else 1.0)
        assert limits[j] == pytest.approx(expected, rel=1e-9), j


def test_a_longer_shank_is_not_stronger_a_longer_pelvis_is(base):
    np.testing.assert_allclose(_ratio(Design.default().with_values({"length.Knee": 1.3}), base),
                               1.0, rtol=1e-9)
    f = strength_factors(Design.default().with_values({"length.Pelvis": 1.2}))
    for j in ACTUATED_JOINTS:  # the pelvis is scaled whole: its cross-section by 1.2^2
        assert f[j] == pytest.approx(1.2 ** 3 if MUSCLE_SEGMENT[j] == "Pelvis" else 1.0, rel=1e-9)


def test_muscle_phenotype_and_gear_multiply(base):
    np.testing.assert_allclose(_ratio(Design.default().with_values({"beta.muscle": 1.0}), base),
                               1.25, rtol=1e-9)
    np.testing.assert_allclose(_ratio(Design.default().with_values({"beta.muscle": 0.0}), base),
                               0.8, rtol=1e-9)
    both = Design.default().with_values({"beta.muscle": 1.0, "gear.all": 2.0, "height": 0.9})
    np.testing.assert_allclose(_ratio(both, base), 1.25 * 2.0 * 0.9 ** 3, rtol=1e-9)


def test_women_of_anny_are_weaker_than_men():
    men = strength_factors(Design.default().with_values({"beta.gender": 0.0}))
    women = strength_factors(Design.default().with_values({"beta.gender": 1.0}))
    ratio = np.array([women[j] / men[j] for j in ACTUATED_JOINTS])
    assert np.all(ratio < 0.9) and np.all(ratio > 0.5)


def test_a_limit_stays_inside_the_range_the_controller_knows():
    big = Design.default().with_values({"height": 1.25, "size.Spine3": 2.0, "length.Spine3": 1.5,
                                        "gear.all": 4.0})
    f, limits = strength_factors(big), torque_limits(big)
    assert f["Neck"] > 20  # the law alone, before the clip
    assert limits["Neck"] == LIMIT_RANGE[1] * BASE_GEAR["Neck"]
    weak = Design.default().with_values({"height": 0.8, "size.all": 0.6, "gear.all": 0.25})
    assert all(v == pytest.approx(LIMIT_RANGE[0] * BASE_GEAR[j]) for j, v in torque_limits(weak).items())
