"""The parsimony pass returns the fields that buy nothing to the base design's values and
keeps those that do (a judge whose score depends on two known fields), within its steps."""
import numpy as np
import pytest

from bodies import FIELDS
from bodies.design import SYMMETRIC_KEYS
from bodies.measures import measure
from controller.motion.clip import Clip
from evo_design.evaluator import PairResult, design_key
from evo_design.search.cma import CmaConfig
from evo_design.search.common import SearchSpace, score_design
from evo_design.constraints import Constraint, satisfied
from evo_design.search.parsimony import DESIGNS, default_designs, simplify


class TwoFieldJudge:
    """An evaluator whose episode return is 10 at gear.L_Hip = 2 and size.Spine1 = 1.5 (and
    less the farther either is), whatever the other fields: only those two buy imitation."""

    def __init__(self) -> None:
        self.calls, self.designs, self.seen = 0, 0, []

    def evaluate(self, designs, clips, on_result=None):
        self.calls += 1
        self.designs += len(designs)
        self.seen += list(designs)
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
    return full[[SYMMETRIC_KEYS.index(k) for k in keys]], keys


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


def test_under_constraints_every_reset_is_scored_feasible_and_fields_still_return(clip):
    """The issue's constrained search (--constrain height_m=1.65:1.95 --fix beta.gender=1):
    each reset is projected onto the constraints as the search's designs are (a shorter
    found body's length and height resets put it back inside 1.65-1.95 m through the height
    scale), the fixed gender never counts as moved, and the fields still go back."""
    cons = (("height_m", 1.65, 1.95),)
    space = SearchSpace(symmetric=True, fixed=(("beta.gender", 1.0),), constraints=cons)
    judge, config = TwoFieldJudge(), CmaConfig(symmetric=True)
    x, keys = _found(space, np.random.default_rng(2))
    bounds = {f.key: (f.low, f.high) for f in FIELDS}
    for key, v in (("height", 0.85), ("length.Knee", 0.8), ("length.Hip", 0.8)):
        lo, hi = bounds[key]
        x[keys.index(key)] = 2 * (v - lo) / (hi - lo) - 1
    found, why = space.resolve(x)
    assert why == "" and found.height > 0.85           # projected up onto 1.65 m
    assert measure(found).height_m == pytest.approx(1.65)
    best = score_design(5, 3, 100, x, judge.evaluate([found], [clip])[0], "episode")
    assert best.objective == pytest.approx(10.0)
    out = simplify(x, best, 2.0, space=space, evaluator=judge, clips=[clip], config=config,
                   designs=40)
    assert len(out.evaluations) <= 40 and not any(e.error for e in out.evaluations)
    assert all(satisfied(d, [Constraint(*c) for c in cons]) and d["beta.gender"] == 1.0
               for d in judge.seen)
    design = space.design(out.x)
    assert satisfied(design, [Constraint(*c) for c in cons])
    assert design["gear.L_Hip"] == 2.0 and design["size.Spine1"] == pytest.approx(1.5)
    moved = [k for k, a, b in zip(keys, out.x, space.x0()) if a != b]
    assert sorted(moved) == ["gear.L_Hip", "size.Spine1"] and out.moved_after == 2
    assert out.fields_after == 3                        # gear.{L,R}_Hip and size.Spine1
    assert out.fields_before >= 40 and out.objective == pytest.approx(10.0)
    start = space.design(space.x0())
    assert start["beta.gender"] == 1.0 and design["beta.gender"] == 1.0   # fixed, not counted


def test_the_budget_is_a_count_of_designs_whatever_the_clip_costs(clip):
    """The default: DESIGNS designs, at most half of what the search scored; on a 901-frame
    clip the pass scores as many designs as on an 11-frame one (a tenth of a 20,000-step
    search bought 2 there)."""
    assert DESIGNS == 96
    assert default_designs(409) == 96 and default_designs(150) == 75 and default_designs(5) == 2 and default_designs(0) == 0
    long = Clip(name="salsaish", category="dance", fps=30.0, root_pos=np.zeros((901, 3)),
                rot=np.tile([1.0, 0.0, 0.0, 0.0], (901, 24, 1)))
    space, config = SearchSpace(symmetric=True), CmaConfig(symmetric=True)
    x, _ = _found(space, np.random.default_rng(0))
    spent = []
    for c in (clip, long):
        judge = TwoFieldJudge()
        best = score_design(5, 3, 100, x, judge.evaluate([space.design(x)], [c])[0], "episode")
        out = simplify(x, best, 2.0, space=space, evaluator=judge, clips=[c], config=config,
                       designs=12)
        assert len(out.evaluations) == 12 and out.steps == 12 * (c.n_frames - 1)
        spent.append((out.moved_after, out.objective))
    assert spent[0] == spent[1]                          # the same pass, whatever the cost
    capped = simplify(x, best, 2.0, space=space, evaluator=TwoFieldJudge(), clips=[long],
                      config=config, designs=12, steps=3 * 900)    # --parsimony-steps caps it
    assert len(capped.evaluations) == 3
