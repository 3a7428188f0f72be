"""MAP-Elites (``evo_design.search.map_elites``): one feasible elite per cell of the height x
mass grid, the best design of its cell, measured as ``bodies.measures`` measures it; a killed
search resumes where an uninterrupted one ends; ``search --method map-elites`` writes the
archive's CSV and pictures."""
import csv
import json
import math

import numpy as np
import pytest

import fault_hooks
from bodies import FIELDS
from bodies.measures import measure
from cli_runner import run

WALK_STEPS = 37          # the built-in walk: 38 frames
CONSTRAINTS = (("height_m", 1.70, 1.95), ("bmi", 19.0, 30.0))
"""Tight enough, with the height scale fixed, that some designs are infeasible."""


@pytest.fixture(scope="module")
def walk():
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    return [lib["humanoid3d_walk"]]


def _config(emitter: str, budget: int):
    from evo_design.search.map_elites import MapElitesConfig
    return MapElitesConfig(budget=budget, emitter=emitter, emitters=2, popsize=3, cells=(4, 3),
                           sigma0=0.6, seed=4, symmetric=True, preset="human",
                           fixed=(("height", 1.0),), constraints=CONSTRAINTS)


def _search(ckpt, clips, out, *, emitter, budget, resume=False, kill_after=None):
    from evo_design.evaluator import Evaluator, EvaluatorConfig, ResultStore
    from evo_design.search.map_elites import map_elites_search
    _seen, on_result = fault_hooks.kill_after(kill_after)
    ev = Evaluator(EvaluatorConfig(checkpoint=str(ckpt), jobs=1),
                   store=ResultStore(out / "pairs.jsonl"))
    result = map_elites_search(clips, evaluator=ev, config=_config(emitter, budget),
                               state_path=out / "state.pkl", resume=resume, on_result=on_result)
    return result, ev


def _cell(value: float, lo: float, hi: float, n: int) -> int:
    return min(int((value - lo) / (hi - lo) * n), n - 1)


@pytest.mark.parametrize("emitter", ["es", "iso"])
def test_each_cell_keeps_its_best_feasible_design_measured_as_measure_does(
        tiny_controller, walk, tmp_path, emitter):
    from evo_design.search.common import INFEASIBLE, SearchSpace
    from evo_design.search.map_elites import descriptor_ranges
    budget = WALK_STEPS * (1 + 6 * 3)          # the start design and three batches of 2 x 3
    result, ev = _search(tiny_controller, walk, tmp_path, emitter=emitter, budget=budget)
    config = _config(emitter, budget)
    space = SearchSpace.of(config)
    (hlo, hhi), (mlo, mhi) = ranges = descriptor_ranges(config.constraints)
    assert ranges == ((1.70, 1.95), (19.0 * 1.70 ** 2, 30.0 * 1.95 ** 2))
    assert result.ranges == ranges and result.cells == (4, 3) and result.popsize == 6
    assert len(result.history) == 19 and result.steps == budget and result.generations == 3
    infeasible = [e for e in result.history if e.error.startswith(INFEASIBLE)]
    assert infeasible                           # the test would not see them kept out otherwise

    best_of: dict[tuple[int, int], float] = {}  # every cell's best feasible design, from history
    for e in result.history:
        if e.error.startswith(INFEASIBLE):
            continue
        m = measure(space.design(np.array(e.x)))
        if hlo <= m.height_m <= hhi and mlo <= m.mass_kg <= mhi:
            cell = (_cell(m.height_m, hlo, hhi, 4), _cell(m.mass_kg, mlo, mhi, 3))
            best_of[cell] = max(best_of.get(cell, -math.inf), e.objective)
    assert len(result.elites) == len(best_of) >= 2
    assert len({e.cell for e in result.elites}) == len(result.elites)
    for elite in result.elites:
        ev_ = elite.evaluation
        assert not ev_.error.startswith(INFEASIBLE)
        assert result.history[ev_.index] is ev_
        m = measure(space.design(np.array(ev_.x)))
        assert (elite.height_m, elite.mass_kg) == pytest.approx((m.height_m, m.mass_kg), rel=1e-12)
        i, j = elite.cell
        assert hlo + i * (hhi - hlo) / 4 <= elite.height_m <= hlo + (i + 1) * (hhi - hlo) / 4
        assert mlo + j * (mhi - mlo) / 3 <= elite.mass_kg <= mlo + (j + 1) * (mhi - mlo) / 3
        assert ev_.objective == best_of[elite.cell]
        assert ev_.ret == pytest.approx(ev_.objective)          # the episode objective
    assert [e.evaluation.objective for e in result.elites] == sorted(
        (e.evaluation.objective for e in result.elites), reverse=True)
    assert result.best == space.design(np.array(result.elites[0].evaluation.x))
    assert result.best_objective == max(best_of.values())


def test_a_killed_search_resumes_repeating_nothing_and_ends_where_a_whole_one_does(
        tiny_controller, walk, tmp_path):
    budget = WALK_STEPS * (1 + 6 * 3)
    whole, ev = _search(tiny_controller, walk, tmp_path / "whole", emitter="es", budget=budget)
    ran = ev.evaluations
    with pytest.raises(fault_hooks.Kill):       # killed in the second batch
        _search(tiny_controller, walk, tmp_path / "cut", emitter="es", budget=budget,
                kill_after=9)
    store = tmp_path / "cut" / "pairs.jsonl"
    before = [json.loads(line) for line in store.read_text().splitlines()]
    simulated = sum(not p["error"].startswith("infeasible:") for p in before)
    resumed, ev = _search(tiny_controller, walk, tmp_path / "cut", emitter="es", budget=budget,
                          resume=True)
    assert len(before) == 9 and ev.evaluations == ran - simulated   # nothing finished ran again
    pairs = [json.loads(line) for line in store.read_text().splitlines()]
    assert len(pairs) == 19 == len({(p["design"], p["clip"]) for p in pairs})
    assert [e.x for e in resumed.history] == [e.x for e in whole.history]
    assert [e.objective for e in resumed.history] == [e.objective for e in whole.history]
    assert [(e.cell, e.evaluation.index) for e in resumed.elites] == \
        [(e.cell, e.evaluation.index) for e in whole.elites]
    assert resumed.best == whole.best

    longer, ev = _search(tiny_controller, walk, tmp_path / "cut", emitter="es",
                         budget=budget + 6 * WALK_STEPS, resume=True)   # more budget: one batch
    assert len(longer.history) == 25 and longer.generations == 4


def test_search_command_writes_the_archive_and_its_pictures(tiny_controller, tmp_path):
    import imageio.v3 as iio
    out = tmp_path / "me"
    args = ["search", "--clip", "humanoid3d_walk", "--method", "map-elites", "--budget",
            str(WALK_STEPS * 13), "--popsize", "3", "--emitters", "2", "--cells", "5", "4",
            "--emitter", "iso", "--sigma0", "0.6", "--seed", "2", "--out", str(out),
            "--checkpoint", str(tiny_controller), "--jobs", "2", "--test-clips", "1",
            "--no-progress"]
    proc = run(*args)
    assert "parsimony: not run for map-elites" in proc.stderr
    result = json.loads((out / "result.json").read_text())
    archive = result["archive"]
    assert archive["cells"] == [5, 4] and archive["emitter"] == "iso"
    assert archive["ranges"] == [[1.4, 1.95], [pytest.approx(17 * 1.4 ** 2), pytest.approx(35 * 1.95 ** 2)]]
    with open(out / "archive.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == archive["elites"] >= 1 and archive["succeeding"] == sum(
        float(r["success_rate"]) >= 1 for r in rows)
    columns = list(rows[0])
    assert columns[:5] == ["height_m", "mass_kg", "success_rate", "mpjpe", "return"]
    assert columns[-len(FIELDS):] == [f.key for f in FIELDS]
    history = list(csv.DictReader(open(out / "history.csv")))
    assert len(history) == 13
    for r in rows:
        h = history[int(r["index"])]
        assert not h["error"] and h["objective"] == r["objective"]
        assert all(h[f.key] == r[f.key] for f in FIELDS)
    assert len({(r["cell_height"], r["cell_mass"]) for r in rows}) == len(rows)
    assert result["search"]["best_objective"] == pytest.approx(float(rows[0]["objective"]), rel=1e-5)
    assert result["parsimony"] is None
    assert iio.imread(out / "archive.png").std() > 5
    elites = iio.imread(out / "elites.png")
    assert elites.std() > 10 and elites.shape[1] == 320 * min(8, len(rows))

    other = run("search", "--clip", "humanoid3d_walk", "--emitter", "es", "--out",
                str(tmp_path / "c"), "--checkpoint", str(tiny_controller), check=False)
    assert other.returncode == 2 and "--emitter is for --method map-elites" in other.stderr
