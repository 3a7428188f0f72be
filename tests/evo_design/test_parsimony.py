"""The parsimony pass returns the fields that buy nothing to the base design's values and
keeps those that do (a judge whose score depends on two known fields), within its steps."""
import numpy as np
import pytest

from controller.motion.clip import Clip
from evo_design.evaluator import PairResult, design_key
from evo_design.search.cma import CmaConfig
from evo_design.search.common import SearchSpace, score_design
from evo_design.search.parsimony import simplify


class TwoFieldJudge:
    """An evaluator whose episode return is 10 at gear.L_Hip = 2 and size.Spine1 = 1.5 (and
    less the farther either is), whatever the other fields: only those two buy imitation."""

    def __init__(self) -> None:
        self.calls, self.designs = 0, 0

    def evaluate(self, designs, clips, on_result=None):
        self.calls += 1
        self.designs += len(designs)
        rows = []
        for d in designs:
            ret = 10.0 - 4.0 * abs(d["gear.L_Hip"] - 2.0) - 4.0 * abs(d["size.Spine1"] - 1.5)
            rows.append([PairResult(design=design_key(d), clip=c.name, category="walk",
                                    frames=c.n_frames, steps=c.n_frames - 1, success=ret > 8.0,
                                    mpjpe=30.0, mpjpe_g=40.0, accel=5.0, resets=0,
                                    first_failure=-1, ret=ret, episode_return=ret)
                         for c in clips])
        return rows


@pytest.fixture
def clip():
    T = 11
    return Clip(name="walkish", category="walk", fps=30.0, root_pos=np.zeros((T, 3)),
                rot=np.tile([1.0, 0.0, 0.0, 0.0], (T, 24, 1)))


def _found(space, rng):
    """A found design: the two useful fields at their best, 30 others wandered off."""
    x = space.x0().copy()
    keys = space.keys
    for i in rng.choice(len(x), 30, replace=False):
        x[i] = np.clip(x[i] + rng.choice([-0.5, 0.5]), -1, 1)
    target = space.design(x).with_values({"gear.L_Hip": 2.0, "size.Spine1": 1.5})
    full = target.normalized(symmetric=True)
    return full, keys


def test_the_pass_resets_what_does_not_matter_and_keeps_what_does(clip):
    space, judge, config = SearchSpace(symmetric=True), TwoFieldJudge(), CmaConfig(symmetric=True, preset="free")
    x, keys = _found(space, np.random.default_rng(0))
    row = judge.evaluate([space.design(x)], [clip])[0]
    best = score_design(5, 3, 100, x, row, "episode")
    base = score_design(0, -1, 10, space.x0(), judge.evaluate([space.design(space.x0())], [clip])[0],
                        "episode").objective
    assert best.objective == pytest.approx(10.0) and base < 8.0
    out = simplify(x, best, base, space=space, evaluator=judge, clips=[clip], config=config,
                   steps=10 * 60)
    design = space.design(out.x)
    assert design["gear.L_Hip"] == 2.0 and design["size.Spine1"] == pytest.approx(1.5)
    moved = [k for k, a, b in zip(keys, out.x, space.x0()) if abs(a - b) > 0.05]
    assert sorted(moved) == ["gear.L_Hip", "size.Spine1"] and out.moved_after == 2
    assert out.moved_before > 25 and out.objective == pytest.approx(10.0)
    assert out.steps == 10 * len(out.evaluations) <= 600
    assert judge.designs == len(out.evaluations) + 2      # every design scored once, and counted


def test_the_pass_stops_within_its_steps_and_keeps_the_gain(clip):
    space, judge, config = SearchSpace(symmetric=True), TwoFieldJudge(), CmaConfig(symmetric=True, preset="free")
    x, _ = _found(space, np.random.default_rng(1))
    best = score_design(5, 3, 100, x, judge.evaluate([space.design(x)], [clip])[0], "episode")
    out = simplify(x, best, 2.0, space=space, evaluator=judge, clips=[clip], config=config,
                   steps=35)                                # room for three designs
    assert out.steps <= 35 and len(out.evaluations) <= 3
    assert out.objective >= best.objective - 0.05 * (best.objective - 2.0)
    assert out.moved_after <= out.moved_before
    nothing = simplify(x, best, 2.0, space=space, evaluator=judge, clips=[clip], config=config,
                       steps=9)                             # no room for one
    assert nothing.evaluations == [] and np.array_equal(nothing.x, x)
