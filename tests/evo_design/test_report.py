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
