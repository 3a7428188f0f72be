"""What a pair scores to a search (``evo_design.objectives``): each objective on results with
known numbers, and the ranking the ``close`` objective is for."""
import math

import pytest

from evo_design.evaluator import PairResult, failed_result, summarize_pairs
from evo_design.objectives import CLOSE_SCALE_MM, OBJECTIVES


def _pair(*, success, episode_return, ret=None, mpjpe_judged=50.0, frames=101):
    return PairResult(design="{}", clip="c", category="k", frames=frames, steps=frames - 1,
                      success=success, mpjpe=mpjpe_judged * 0.8, mpjpe_g=80.0, accel=5.0,
                      resets=0 if success else 1, first_failure=-1 if success else 60,
                      ret=episode_return if ret is None else ret, episode_return=episode_return,
                      mpjpe_judged=mpjpe_judged)


def test_episode_and_clip_are_the_two_returns():
    failing = _pair(success=False, episode_return=30.0, ret=55.0)
    assert failing.objective("episode") == 30.0 and failing.objective("clip") == 55.0
    assert failing.objective() == 30.0                     # the paper's is the default


def test_close_adds_a_bonus_only_for_a_clip_got_through():
    failing = _pair(success=False, episode_return=30.0, ret=55.0)
    assert failing.objective("close") == 30.0
    passing = _pair(success=True, episode_return=50.0, mpjpe_judged=CLOSE_SCALE_MM)
    assert passing.objective("close") == pytest.approx(50.0 + 100 * math.exp(-1.0))
    perfect = _pair(success=True, episode_return=50.0, mpjpe_judged=0.0)
    assert perfect.objective("close") == pytest.approx(50.0 + 100.0)   # one per control step


def test_close_ranks_a_closer_passing_body_above_a_higher_return():
    """The case it is for (``88_01`` at 500k): more return, farther from the clip."""
    far = _pair(success=True, episode_return=54.3, mpjpe_judged=78.7)
    near = _pair(success=True, episode_return=50.7, mpjpe_judged=66.2)
    almost = _pair(success=False, episode_return=60.0)      # fails, though late and with more
    assert far.objective("episode") > near.objective("episode")
    assert near.objective("close") > far.objective("close") > almost.objective("close")


def test_the_error_is_judged_in_base_body_heights_not_metres():
    """A small body's errors in metres are small because it is: the bonus uses ``mpjpe_judged``."""
    small = _pair(success=True, episode_return=50.0, mpjpe_judged=70.0)
    small.mpjpe = 40.0
    assert small.objective("close") == pytest.approx(50.0 + 100 * math.exp(-0.7))


def test_a_pair_that_could_not_run_scores_zero_everywhere():
    broken = failed_result("{}", type("C", (), {"name": "c", "category": "k", "n_frames": 10})(),
                           "design does not compile: test")
    assert all(broken.objective(k) == 0.0 for k in OBJECTIVES)
    nan = _pair(success=True, episode_return=float("nan"))
    assert nan.objective("close") == 0.0 and nan.objective("episode") == 0.0
    s = summarize_pairs([broken, _pair(success=True, episode_return=5.0, mpjpe_judged=0.0)],
                        objective="close")
    assert s["objective"] == pytest.approx(105.0) and s["return"] == pytest.approx(5.0)


def test_an_unknown_objective_is_refused_by_name():
    with pytest.raises(ValueError, match="objective must be one of.*'close'.*got 'mpjpe'"):
        _pair(success=True, episode_return=1.0).objective("mpjpe")
    from evo_design.errors import SettingError
    from evo_design.search.cma import CmaConfig
    with pytest.raises(SettingError, match="objective must be one of"):
        CmaConfig(objective="mpjpe")


def test_a_design_scores_its_targets_objective_plus_the_weighted_keep_clips():
    """CMA-ES's and PPO's score of one design (``search.common.score_design``) with ``close``."""
    import numpy as np
    from evo_design.search.common import score_design
    target = _pair(success=True, episode_return=50.0, mpjpe_judged=0.0)
    keep = _pair(success=False, episode_return=20.0)
    e = score_design(3, 1, 500, np.zeros(2), [target, keep], "close", n_target=1, keep_weight=0.5)
    assert e.objective == pytest.approx(150.0 + 0.5 * 20.0) and e.keep_return == 20.0
    assert e.success_rate == 1.0 and e.mpjpe == pytest.approx(0.0)
