"""A finished search's checks on known before/after numbers (evo_design.report)."""
import math

import pytest

from evo_design.report import search_checks


def _report(base_target, best_target, base_test, best_test):
    part = lambda s, m: {"success_rate": s, "mpjpe": m}
    return {"base": {"target": part(*base_target), "test_split": part(*base_test)},
            "best": {"target": part(*best_target), "test_split": part(*best_test)}}


def test_a_good_body_passes_both_checks():
    # the DeepMimic cartwheel, CMA-ES at 50k steps (docs/results.md, session 10)
    c = search_checks(_report((0.0, 95.7), (1.0, 51.2), (0.964, 41.5), (0.893, 45.0)))
    assert c["mpjpe_drop"] == pytest.approx(1 - 51.2 / 95.7)
    assert c["test_kept"] == pytest.approx(0.893 / 0.964)
    assert c["keeps_general_motion"] and c["tracks_closer"] and c["warnings"] == []


def test_the_climbing_frame_giant_gets_both_warnings():
    # 01_14: a 2.75 m, 186 kg body, return 4.30 -> 4.98 (docs/results.md, session 10)
    c = search_checks(_report((0.0, 73.4), (0.0, 167.2), (0.964, 41.5), (0.107, 172.7)))
    assert not c["keeps_general_motion"] and not c["tracks_closer"]
    assert c["mpjpe_drop"] == pytest.approx(1 - 167.2 / 73.4) and c["mpjpe_drop"] < 0
    assert len(c["warnings"]) == 2
    assert "11%" in c["warnings"][0] and "--keep-weight" in c["warnings"][0]
    assert "73.4 -> 167.2" in c["warnings"][1]


def test_keep_bar_edges_and_a_base_that_fails_the_test_split():
    at_bar = search_checks(_report((0, 100), (1, 60), (0.5, 40), (0.45, 40)))
    assert at_bar["test_kept"] == pytest.approx(0.9) and at_bar["keeps_general_motion"]
    below = search_checks(_report((0, 100), (1, 60), (0.5, 40), (0.44, 40)))
    assert not below["keeps_general_motion"] and len(below["warnings"]) == 1
    none = search_checks(_report((0, 100), (1, 60), (0.0, 40), (0.0, 40)))
    assert math.isnan(none["test_kept"]) and none["keeps_general_motion"]
    with pytest.raises(ValueError, match="keep_bar"):
        search_checks(_report((0, 100), (1, 60), (1, 40), (1, 40)), keep_bar=1.5)
    with pytest.raises(ValueError, match="missing 'target'"):
        search_checks({"base": {}})


def test_the_plausibility_figures_of_known_bodies():
    from bodies import Design
    from evo_design.report import before_after_table, plausibility
    base = Design.default()
    p = plausibility(base)
    assert p["bmi"] == pytest.approx(p["mass_kg"] / p["height_m"] ** 2)
    assert (p["asymmetry"], p["fields_moved"], p["strength_per_kg"]) == (0.0, 0, 1.0)
    assert p["density_min"] == p["density_max"] == pytest.approx(1000.0)
    # a body scaled to 0.8 has its mass and, by the strength law, every torque limit at 0.512x
    small = plausibility(Design.default().with_values({"height": 0.8}), base)
    assert small["height_m"] == pytest.approx(0.8 * p["height_m"], rel=1e-9)
    assert small["mass_kg"] == pytest.approx(0.512 * p["mass_kg"], rel=1e-6)
    assert small["strength_per_kg"] == pytest.approx(1.0, rel=1e-6)
    strong = plausibility(Design.default().with_values({"gear.all": 1.5}), base)
    assert strong["strength_per_kg"] == pytest.approx(1.5, rel=1e-9)
    assert small["fields_moved"] == 1
    odd = plausibility(Design.default().with_values({"gear.L_Hip": 2.0, "weight": 1.2}), base)
    assert odd["asymmetry"] == pytest.approx(0.5) and odd["asymmetry_field"] == "gear.{L,R}_Hip"
    assert odd["fields_moved"] == 2
    # a search's --fix fields are the user's: left out of the count (a symmetric search's R_
    # twin of a fixed L_ field too), the fields the search moved still counted
    from evo_design.report import searched_out
    fixed = searched_out({"beta.gender": 1.0, "gear.L_Hip": 2.0}, symmetric=True)
    assert fixed == ("beta.gender", "gear.L_Hip", "gear.R_Hip")
    user = Design.default().with_values({"beta.gender": 1.0, "gear.L_Hip": 2.0, "gear.R_Hip": 2.0,
                                         "weight": 1.2})
    assert plausibility(user, base)["fields_moved"] == 4
    assert plausibility(user, base, fixed=fixed)["fields_moved"] == 1
    assert searched_out((("gear.all", 2.0),), symmetric=False) == tuple(
        sorted(k for k in base.as_flat() if k.startswith("gear.")))
    assert odd["density_min"] == odd["density_max"] == pytest.approx(1200.0)
    report = {label: {part: {"clips": 1, "success_rate": 1.0, "mpjpe": 30.0, "mpjpe_g": 40.0,
                             "accel": 5.0, "return": 10.0} for part in ("target", "test_split")}
              for label in ("base", "best")}
    table = before_after_table(report, {"base": p, "best": odd})
    assert "left/right difference" in table and "(gear.{L,R}_Hip)" in table
    assert "strength per kg" in table and "1200" in table
