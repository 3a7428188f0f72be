"""The design search: evaluator (loky, in-process and Dask), CMA-ES with resume, and the
``search``, ``evaluate`` and ``categories`` commands, all with the tiny real controller."""
import csv
import hashlib
import json

import numpy as np
import pytest

from bodies import BodyBuildError, Design
from controller.sim.env import base_height
import fault_hooks
from cli_runner import run

WALK_STEPS = 37          # the built-in walk: 38 frames


@pytest.fixture(scope="module")
def clips():
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    return [lib["humanoid3d_walk"], lib["humanoid3d_run"]]


def _evaluator(ckpt, jobs=1, store=None, scheduler=None):
    from evo_design.evaluator import Evaluator, EvaluatorConfig
    return Evaluator(EvaluatorConfig(checkpoint=str(ckpt), jobs=jobs, scheduler=scheduler),
                     store=store)


def _numbers(r):
    row = r.row()
    row.pop("seconds")
    return row


def test_evaluator_scores_a_known_design_as_the_controller_evaluation_does(tiny_controller, clips):
    from controller.checkpoint import Controller
    from controller.rollouts import evaluate_clip
    design = Design({"gear.all": 1.5, "height": 1.1})
    with _evaluator(tiny_controller) as ev:
        grid = ev.evaluate([design, Design.default()], clips)
    assert [[r.clip for r in row] for row in grid] == [["humanoid3d_walk", "humanoid3d_run"]] * 2
    assert ev.evaluations == 4 and ev.steps == 2 * (37 + 23)
    walk = grid[0][0]
    assert (walk.frames, walk.steps) == (38, WALK_STEPS)
    assert Design.from_json(json.dumps(json.loads(walk.design))) == design
    # the same numbers as the controller's own evaluation of that design
    ref = evaluate_clip(Controller.load(tiny_controller), clips[0], design=design,
                        relative_positions=True)            # the evaluator's default
    assert walk.success == ref.success and walk.resets == ref.resets
    assert walk.mpjpe == pytest.approx(ref.mpjpe) and walk.ret == pytest.approx(ref.ret)
    assert 0.0 < walk.episode_return <= walk.ret and walk.mpjpe > 0 and not walk.error
    if ref.resets:
        assert walk.first_failure == ref.first_failure and walk.episode_return < walk.ret
    assert grid[0][0].mpjpe != grid[1][0].mpjpe      # the body matters
    # what the search compares: errors in base-body heights (the default body's are its own)
    from bodies import build_humanoid
    scale = base_height() / build_humanoid(design).height_m
    assert scale < 0.95 and walk.mpjpe_judged == pytest.approx(walk.mpjpe * scale)
    assert grid[1][0].mpjpe_judged == pytest.approx(grid[1][0].mpjpe)


def test_broken_and_diverging_designs_fail_with_a_reason_and_the_batch_goes_on(
        tiny_controller, clips, monkeypatch):
    from controller.sim import env
    real_build, real_body = env.build_humanoid, env._Body.__init__

    def build(design):                     # a design MuJoCo refuses
        if design["height"] == 0.85:
            raise BodyBuildError("MuJoCo cannot compile this design's humanoid: test")
        return real_build(design)

    def body(self, humanoid, config):      # a design whose physics blows up (dt x 200)
        real_body(self, humanoid, config)
        if humanoid.design["height"] == 0.9:
            self.model.opt.timestep *= 200

    monkeypatch.setattr(env, "build_humanoid", build)
    monkeypatch.setattr(env._Body, "__init__", body)
    designs = [{"weight": 9.0}, Design({"height": 0.85}), Design({"height": 0.9}), Design.default()]
    with _evaluator(tiny_controller) as ev:          # in this process: the patches apply
        grid = ev.evaluate(designs, clips[:1])
    invalid, broken, diverged, base = (row[0] for row in grid)
    assert "invalid design" in invalid.error and "'weight' = 9.0 is outside" in invalid.error
    assert "does not compile" in broken.error
    assert diverged.diverged and diverged.error.startswith("simulation diverged at frame")
    for r in (invalid, broken, diverged):
        assert not r.success and r.objective() == 0.0 and r.steps == WALK_STEPS
    assert not base.error and base.episode_return > 0


def test_store_resumes_and_drops_a_line_cut_short(tiny_controller, clips, tmp_path):
    from evo_design.evaluator import ResultStore
    path = tmp_path / "pairs.jsonl"
    designs = [Design.default(), Design({"weight": 1.3})]
    with _evaluator(tiny_controller, store=ResultStore(path)) as ev:
        first = ev.evaluate(designs, clips)
    with open(path, "a") as fh:
        fh.write('{"design": "cut sh')                 # a kill in the middle of a line
    store = ResultStore(path)
    assert len(store) == 4
    with _evaluator(tiny_controller, store=store) as ev:
        again = ev.evaluate(designs + [Design({"weight": 0.8})], clips)
    assert ev.evaluations == 2                         # only the new design ran
    assert [_numbers(r) for r in again[0]] == [_numbers(r) for r in first[0]]
    lines = path.read_text().splitlines()
    assert len(lines) == 6 and all(json.loads(line) for line in lines)


def test_dask_cluster_gives_the_loky_results(tiny_controller, clips):
    from distributed import LocalCluster
    designs = [Design.default(), Design({"beta.muscle": 0.9, "gear.all": 2.0})]
    with _evaluator(tiny_controller, jobs=2) as ev:
        loky = ev.evaluate(designs, clips)
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        with _evaluator(tiny_controller, scheduler=cluster.scheduler_address) as ev:
            dask = ev.evaluate(designs, clips)
            again = ev.evaluate(designs, clips)       # the cluster's workers stay warm
            # the workers loaded the checkpoint from its scattered bytes, not from the path
            loaded = ev._client.run(lambda: [k[1] for k in __import__(
                "evo_design.evaluator", fromlist=["_WORKER"])._WORKER if k[0] == "controller"])
    finally:
        cluster.close()
    assert [[_numbers(r) for r in row] for row in dask] == [[_numbers(r) for r in row] for row in loky]
    assert [[_numbers(r) for r in row] for row in again] == [[_numbers(r) for r in row] for row in loky]
    assert loaded and all(keys in ([], ["sha256"]) for keys in loaded.values())
    assert any(keys == ["sha256"] for keys in loaded.values())


def _search(ckpt, clips, out, *, budget, resume=False, kill_after=None):
    from evo_design.search.cma import CmaConfig, cma_search
    from evo_design.evaluator import ResultStore
    _seen, on_result = fault_hooks.kill_after(kill_after)
    ev = _evaluator(ckpt, store=ResultStore(out / "pairs.jsonl"))
    result = cma_search(clips, evaluator=ev, config=CmaConfig(budget=budget, popsize=4, seed=3,
                                                              symmetric=True, preset="free"),
                        state_path=out / "state.pkl", resume=resume, on_result=on_result)
    return result, ev


def test_cma_resume_after_a_kill_repeats_no_evaluation_and_ends_where_a_whole_run_does(
        tiny_controller, clips, tmp_path):
    from controller.checkpoint import Controller
    from evo_design.evaluator import _WORKER
    target = clips[:1]
    budget = WALK_STEPS * (1 + 4 * 3)                  # the base design and three generations
    digest = hashlib.sha256(tiny_controller.read_bytes()).hexdigest()
    whole, ev = _search(tiny_controller, target, tmp_path / "whole", budget=budget)
    assert ev.evaluations == 13 and whole.steps == budget and whole.generations == 3
    assert whole.best_objective >= whole.base_objective > 0
    assert whole.history[0].x == pytest.approx(Design.default().normalized(symmetric=True))

    with pytest.raises(fault_hooks.Kill):                         # killed in the second generation
        _search(tiny_controller, target, tmp_path / "cut", budget=budget, kill_after=7)
    resumed, ev = _search(tiny_controller, target, tmp_path / "cut", budget=budget, resume=True)
    assert ev.evaluations == 13 - 7                    # nothing finished ran again
    assert [e.objective for e in resumed.history] == [e.objective for e in whole.history]
    assert resumed.best == whole.best
    pairs = [json.loads(line) for line in (tmp_path / "cut" / "pairs.jsonl").read_text().splitlines()]
    assert len(pairs) == 13 == len({(p["design"], p["clip"]) for p in pairs})

    # the controller is frozen: the file is untouched, the worker's copy equals a fresh load
    assert hashlib.sha256(tiny_controller.read_bytes()).hexdigest() == digest
    (used,) = [v for k, v in _WORKER.items() if k[0] == "controller"]
    fresh = Controller.load(tiny_controller)
    weights = fresh.net.state_dict()
    actor = [k for k in weights if not k.startswith("critic.")]   # the checkpoint holds no critic
    assert actor and all(np.array_equal(used.net.state_dict()[k].numpy(), weights[k].numpy())
                         for k in actor)
    assert all(np.array_equal(np.asarray(a), np.asarray(fresh.norm.state_dict()[k]))
               for k, a in used.norm.state_dict().items())
    assert not any(p.requires_grad for p in used.net.parameters())

    # more budget on resume: the search goes on from where it stopped
    longer, ev = _search(tiny_controller, target, tmp_path / "cut", budget=budget + 4 * WALK_STEPS,
                         resume=True)
    assert ev.evaluations == 4 and longer.generations == 4

    # the controller is checked by content: a copy elsewhere resumes, another controller does not
    import shutil
    from evo_design.search.common import SearchStateError
    copy = shutil.copy(tiny_controller, tmp_path / "moved.pt")
    moved, ev = _search(copy, target, tmp_path / "cut", budget=budget + 8 * WALK_STEPS, resume=True)
    assert ev.evaluations == 4 and moved.generations == 5
    other = Controller.load(tiny_controller)
    other.info["note"] = "another controller"
    other.save(tmp_path / "other.pt")
    from evo_design.evaluator import ResultStoreError
    with pytest.raises(ResultStoreError, match="pairs.jsonl, line 1: scored by another judge "
                                               r"than this run's \(controller_sha256: "):
        _search(tmp_path / "other.pt", target, tmp_path / "cut", budget=budget + 12 * WALK_STEPS,
                resume=True)
    (tmp_path / "cut" / "pairs.jsonl").unlink()        # the state alone refuses it too
    with pytest.raises(SearchStateError, match=r"state.pkl \(the saved search\): scored by "
                                               r"another judge than this run's \(controller_sha256: "):
        _search(tmp_path / "other.pt", target, tmp_path / "cut", budget=budget + 12 * WALK_STEPS,
                resume=True)


def test_cma_search_refuses_a_controller_rewritten_while_it_ran(tiny_controller, clips, tmp_path):
    import shutil
    from controller.checkpoint import Controller
    from evo_design.search.cma import CmaConfig, cma_search
    judge = shutil.copy(tiny_controller, tmp_path / "judge.pt")

    def rewrite(history):          # another file at the same path after the first generation
        other = Controller.load(judge)
        other.info["note"] = "rewritten"
        other.save(judge)

    with pytest.raises(RuntimeError, match="changed during the search"):
        cma_search(clips[:1], evaluator=_evaluator(judge),
                   config=CmaConfig(budget=WALK_STEPS * 9, popsize=4, seed=3, symmetric=True,
                                    preset="free"),
                   state_path=tmp_path / "state.pkl", on_generation=rewrite)


def test_search_ties_sides_by_default_and_keeps_fixed_fields_out(tiny_controller, tmp_path):
    from bodies.design import SYMMETRIC_KEYS
    out = tmp_path / "fixed"
    proc = run("search", "--clip", "humanoid3d_walk", "--budget", str(WALK_STEPS * 5), "--popsize",
               "4", "--out", str(out), "--checkpoint", str(tiny_controller), "--jobs", "1",
               "--test-clips", "0", "--no-progress", "--fix", "beta.gender=1", "--fix",
               "gear.L_Hip=1.5")
    assert "strength per kg" in proc.stdout and "left/right difference" in proc.stdout
    result = json.loads((out / "result.json").read_text())
    # the pass's default budget: at most half the search's 5 designs; gender never counted
    pars = result["parsimony"]
    assert pars["designs"] == 2 and 1 <= pars["evaluations"] <= 2
    assert pars["steps"] == WALK_STEPS * pars["evaluations"]
    assert result["bodies"]["best"]["fields_moved"] == pars["fields_after"]
    search = result["search"]
    assert search["symmetric"] and search["fixed"] == {"beta.gender": 1.0, "gear.L_Hip": 1.5}
    assert search["dimension"] == len(SYMMETRIC_KEYS) - 2
    best = Design.load(out / "best_design.json")
    assert best["beta.gender"] == 1.0 and best["gear.L_Hip"] == best["gear.R_Hip"] == 1.5
    assert best.is_symmetric() and result["bodies"]["best"]["asymmetry"] == 0.0
    with open(out / "history.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5
    assert {r["beta.gender"] for r in rows} == {"1"} and {r["gear.R_Hip"] for r in rows} == {"1.5"}
    assert len({r["height"] for r in rows}) > 1                          # the rest is searched
    bad = run("search", "--clip", "humanoid3d_walk", "--budget", "100", "--out",
              str(tmp_path / "bad"), "--checkpoint", str(tiny_controller), "--fix", "height=9",
              check=False)
    assert bad.returncode == 2 and "height" in bad.stderr
    bad = run("search", "--clip", "humanoid3d_walk", "--budget", "100", "--out",
              str(tmp_path / "bad"), "--checkpoint", str(tiny_controller), "--fix", "height",
              check=False)
    assert bad.returncode == 2 and "--fix 'height': expected KEY=VALUE" in bad.stderr


def test_search_keeps_every_design_inside_the_constraints(tiny_controller, tmp_path):
    from bodies.measures import measure
    out = tmp_path / "constrained"
    common = ["search", "--clip", "humanoid3d_walk", "--budget", str(WALK_STEPS * 5), "--popsize",
              "4", "--checkpoint", str(tiny_controller), "--jobs", "1", "--test-clips", "0",
              "--no-progress", "--preset", "free"]
    run(*common, "--out", str(out), "--constrain", "height_m=1.6:1.7", "--constrain",
        "bmi=20:22", "--parsimony-steps", str(WALK_STEPS * 3))
    result = json.loads((out / "result.json").read_text())
    assert result["search"]["constraints"] == {"height_m": [1.6, 1.7], "bmi": [20.0, 22.0]}
    # the parsimony pass (three designs' steps) keeps the body inside the constraints too
    pars = result["parsimony"]
    assert 1 <= pars["evaluations"] <= 3 and pars["steps"] == WALK_STEPS * pars["evaluations"]
    assert pars["moved_after"] <= pars["moved_before"]
    # and a resume of the finished search repeats it from the store: nothing is simulated again
    store = (out / "evaluations.jsonl").read_text()
    best = Design.load(out / "best_design.json")
    run(*common, "--out", str(out), "--constrain", "height_m=1.6:1.7", "--constrain",
        "bmi=20:22", "--parsimony-steps", str(WALK_STEPS * 3), "--resume")
    assert (out / "evaluations.jsonl").read_text() == store
    assert Design.load(out / "best_design.json") == best
    assert json.loads((out / "result.json").read_text())["parsimony"] == pars
    best = result["bodies"]["best"]
    assert 1.6 - 1e-6 <= best["height_m"] <= 1.7 + 1e-6 and 20 - 1e-5 <= best["bmi"] <= 22 + 1e-5
    with open(out / "history.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5 and not any(r["error"] for r in rows)
    for r in rows:               # every scored design, the start included (the CSV: 6 digits)
        d = Design({k: float(v) for k, v in r.items() if k in Design.default().as_flat()})
        m = measure(d)
        assert 1.6 * (1 - 1e-4) <= m.height_m <= 1.7 * (1 + 1e-4)
        assert 20 * (1 - 1e-4) <= m.bmi <= 22 * (1 + 1e-4)
    # a range no design reaches: each is scored infeasible with its reason, none is returned
    bad = run(*common, "--out", str(tmp_path / "none"), "--constrain", "bmi=200:210", check=False)
    assert bad.returncode == 2 and "no design the search scored meets the constraints" in bad.stderr
    lines = [json.loads(l) for l in (tmp_path / "none" / "evaluations.jsonl").read_text().splitlines()]
    assert lines and all(l["error"].startswith("infeasible: no weight scale") for l in lines)


def test_designs_resolved_in_the_workers_are_those_resolved_in_process(tiny_controller, tmp_path):
    """The human preset's projection (it measures each body) runs in the evaluator's workers:
    the same history as in one process; every evaluation keeps its resolved values, and a
    history saved without them (older states) writes the same history.csv."""
    import pickle
    from evo_design.search.common import SearchSpace, design_from_x, write_history_csv
    outs = {}
    for jobs in ("1", "2"):
        outs[jobs] = tmp_path / f"jobs{jobs}"
        run("search", "--clip", "humanoid3d_walk", "--budget", str(WALK_STEPS * 7), "--popsize",
            "6", "--sigma0", "0.6", "--checkpoint", str(tiny_controller), "--jobs", jobs,
            "--test-clips", "0", "--no-progress", "--parsimony-steps", "0", "--out",
            str(outs[jobs]))
    csv1 = (outs["1"] / "history.csv").read_text()
    assert csv1 == (outs["2"] / "history.csv").read_text() and len(csv1.splitlines()) == 8
    with open(outs["2"] / "cma_state.pkl", "rb") as fh:
        state = pickle.load(fh)
    from evo_design.search.cma import CmaConfig
    space = SearchSpace.of(CmaConfig(**state["config"]))
    history = state["history"]
    for e in history:
        assert e.values == design_from_x(np.array(e.x), space).array().tolist()
    for e in history:
        e.values = None
    write_history_csv(tmp_path / "old.csv", history, space=space)
    assert (tmp_path / "old.csv").read_text() == csv1


def test_search_under_the_human_preset_scores_only_human_bodies(tiny_controller, tmp_path):
    from evo_design.constraints import Constraint, satisfied
    from evo_design.presets import PRESETS
    out = tmp_path / "human"
    run("search", "--clip", "humanoid3d_walk", "--budget", str(WALK_STEPS * 13), "--popsize", "6",
        "--sigma0", "0.6", "--checkpoint", str(tiny_controller), "--jobs", "1", "--test-clips",
        "0", "--no-progress", "--parsimony-steps", "0", "--out", str(out))
    result = json.loads((out / "result.json").read_text())
    assert result["search"]["preset"] == "human"
    assert result["search"]["constraints"] == {"height_m": [1.4, 1.95], "bmi": [17.0, 35.0]}
    assert result["bodies"]["best"]["outside_preset"] == ""
    human = PRESETS["human"]
    with open(out / "history.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 13                         # the base body and two generations of 6
    scored = 0
    for r in rows:                 # the CSV holds 6 digits: ranges are checked to 1e-5
        d = Design({k: float(v) for k, v in r.items() if k in Design.default().as_flat()})
        if r["error"]:
            assert r["error"].startswith("infeasible: ")
            continue
        scored += 1
        assert satisfied(d, [Constraint(*c) for c in human.constraints], tol=1e-5)
        for seg, rho in d.group("density").items():
            assert 920 * (1 - 1e-5) <= rho * d.weight <= 1160 * (1 + 1e-5), seg
        for key in d.as_flat():
            lo, hi = human.field_range(key)
            assert lo - 1e-5 * max(1.0, abs(lo)) <= d[key] <= hi + 1e-5 * max(1.0, abs(hi)), key
    assert scored >= 6


def test_search_init_starts_from_a_given_design(tiny_controller, tmp_path):
    start = Design.default().with_values({"height": 0.95, "size.L_Knee": 1.1, "size.R_Knee": 1.1,
                                          "gear.all": 1.3})
    (tmp_path / "prior").mkdir()
    start.save(tmp_path / "prior" / "best_design.json")
    common = ["search", "--clip", "humanoid3d_walk", "--budget", str(WALK_STEPS * 6), "--popsize",
              "4", "--checkpoint", str(tiny_controller), "--jobs", "1", "--test-clips", "0",
              "--no-progress", "--parsimony-steps", "0"]
    for method in ("cma", "ppo"):
        out = tmp_path / method
        run(*common, "--method", method, "--init", str(tmp_path / "prior"), "--out", str(out))
        result = json.loads((out / "result.json").read_text())
        assert result["search"]["init"] == start.as_flat()
        with open(out / "history.csv") as fh:
            first = next(csv.DictReader(fh))            # the first design scored is the start
        for key in ("height", "size.L_Knee", "size.R_Knee", "gear.L_Hip", "beta.gender"):
            assert float(first[key]) == pytest.approx(start[key], rel=1e-5), (method, key)
    bad = run(*common, "--init", str(tmp_path / "nowhere"), "--out", str(tmp_path / "b"), check=False)
    assert bad.returncode == 2 and "nowhere" in bad.stderr and "best_design.json" in bad.stderr
    Design.default().with_values({"size.L_Elbow": 2.0}).save(tmp_path / "wide.json")
    bad = run(*common, "--init", str(tmp_path / "wide.json"), "--out", str(tmp_path / "w"), check=False)
    assert bad.returncode == 2 and "size.L_Elbow 2 outside 0.8:1.3" in bad.stderr
    run(*common, "--init", str(tmp_path / "wide.json"), "--preset", "free", "--out",
        str(tmp_path / "wide"))


def test_search_command_end_to_end(tiny_controller, tmp_path):
    import imageio.v3 as iio
    out = tmp_path / "search"
    args = ["search", "--clip", "humanoid3d_walk", "--budget", str(WALK_STEPS * 9), "--popsize",
            "4", "--seed", "1", "--out", str(out), "--checkpoint", str(tiny_controller),
            "--jobs", "2", "--test-clips", "1"]
    proc = run(*args)
    last = json.loads(proc.stdout.strip().splitlines()[-1])
    assert last["steps"] == WALK_STEPS * 9 and last["evaluations"] == 9
    assert "target: base -> found" in proc.stdout and "cma" in proc.stderr   # table, progress bar
    result = json.loads((out / "result.json").read_text())
    for who in ("base", "best"):
        for part in ("target", "test_split"):
            assert set(result[who][part]) >= {"success_rate", "success_rate_max", "mpjpe",
                                              "mpjpe_g", "accel", "residual_bw"}
            assert result[who][part]["success_rate_max"] <= result[who][part]["success_rate"]
        assert result[who]["target"]["residual_bw"] >= 0.0      # the tiny controller: rfc foot
    # the found body is the default parsimony pass's (at most half the search's 9 designs)
    pars = result["parsimony"]
    assert pars["designs"] == 4 and 1 <= pars["evaluations"] <= 4
    assert pars["objective_before"] == pytest.approx(result["search"]["best_objective"])
    assert result["best"]["target"]["objective"] == pytest.approx(pars["objective_after"])
    assert result["best"]["target"]["objective"] >= result["base"]["target"]["objective"]
    checks = result["checks"]
    assert checks["mpjpe_drop"] == pytest.approx(1 - result["best"]["target"]["mpjpe"]
                                                 / result["base"]["target"]["mpjpe"])
    assert checks["tracks_closer"] == (checks["mpjpe_drop"] > 0)
    assert all(f"warning: {w}" in proc.stderr for w in checks["warnings"]) and last["warnings"] == checks["warnings"]
    assert result["bodies"]["base"]["height_m"] == pytest.approx(base_height(), abs=1e-6)
    assert 20 < result["bodies"]["best"]["mass_kg"] < 300
    best = Design.load(out / "best_design.json")
    assert Design.load(out / "design.json") == best
    import mujoco
    assert mujoco.MjModel.from_xml_path(str(out / "humanoid.xml")).nu == 69
    with open(out / "history.csv") as fh:
        history = list(csv.DictReader(fh))
    assert len(history) == 9 and history[0]["generation"] == "-1"
    assert [int(h["steps"]) for h in history] == [WALK_STEPS * (k + 1) for k in range(9)]
    assert float(history[-1]["best_objective"]) == pytest.approx(result["search"]["best_objective"], rel=1e-5)
    assert iio.imread(out / "curve.png").std() > 5 and iio.imread(out / "bodies.png").std() > 10

    again = run(*args, check=False)                         # the folder holds a search
    assert again.returncode == 2 and "--resume" in again.stderr
    more = run(*[a if a != str(WALK_STEPS * 9) else str(WALK_STEPS * 13) for a in args], "--resume")
    assert json.loads(more.stdout.strip().splitlines()[-1])["evaluations"] == 13

    ppo = run("search", "--clip", "humanoid3d_walk", "--method", "ppo", "--budget", "100",
              "--out", str(tmp_path / "p"), "--checkpoint", str(tiny_controller), check=False)
    assert ppo.returncode == 2 and "too small" in ppo.stderr     # (tests/evo_design/test_search_ppo.py)
    bad = run("search", "--clip", "humanoid3d_nothing", "--out", str(tmp_path / "n"),
              "--checkpoint", str(tiny_controller), check=False)
    assert bad.returncode == 2 and "humanoid3d_nothing" in bad.stderr


def test_evaluate_command_reports_a_malformed_row_and_goes_on(tiny_controller, tmp_path):
    designs = tmp_path / "designs.csv"
    designs.write_text("weight,height,gear.all,beta.muscle\n"
                       "1.0,,,\n"                      # the base body
                       "9,1.0,1.0,0.5\n"               # out of bounds
                       "1.2,abc,,\n"                   # not a number
                       "1.1,1.0,2.0,0.5,7\n"           # a cell too many
                       "1.3,1.1,2.0,0.7\n")
    out = tmp_path / "results.csv"
    proc = run("evaluate", str(designs), "--clips", "humanoid3d_walk", "--out", str(out),
               "--checkpoint", str(tiny_controller), "--jobs", "2")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert (summary["designs"], summary["bad_rows"], summary["pairs"]) == (5, 3, 2)
    with open(out) as fh:
        rows = {int(r["line"]): r for r in csv.DictReader(fh)}
    assert sorted(rows) == [2, 3, 4, 5, 6]
    assert "line 3" in rows[3]["error"] and "'weight' = 9.0 is outside" in rows[3]["error"]
    assert "'abc' is not a number" in rows[4]["error"]
    assert "more cells than" in rows[5]["error"]
    assert rows[2]["clip"] == rows[6]["clip"] == "humanoid3d_walk"
    assert float(rows[2]["mpjpe"]) > 0 and not rows[2]["error"]
    assert rows[2]["mpjpe"] != rows[6]["mpjpe"]
    assert "designs.csv, line 4" in proc.stderr
    # each design's plausibility figures beside its pairs; none for a bad row
    from evo_design.report import plausibility
    for line, design in ((2, Design.default()), (6, Design.default().with_values(
            {"weight": 1.3, "height": 1.1, "gear.all": 2.0, "beta.muscle": 0.7}))):
        want = plausibility(design)
        for key in ("height_m", "mass_kg", "bmi", "asymmetry", "strength_per_kg", "density_min",
                    "density_max"):
            assert float(rows[line][key]) == pytest.approx(want[key], rel=1e-12), key
        assert int(rows[line]["fields_moved"]) == want["fields_moved"]
    assert int(rows[6]["fields_moved"]) == 3 + 23 and rows[3]["height_m"] == ""
    # and why a body is not a human one (the default --preset): weight 1.3 makes tissue 1300 kg/m^3
    assert rows[2]["outside_preset"] == "" and rows[6]["outside_preset"] == want["outside_preset"]
    assert "tissue density of Pelvis 1300 kg/m^3 outside 920:1160" in rows[6]["outside_preset"]


def test_evaluate_refuses_to_resume_a_file_written_before_rows_recorded_their_judge(
        tiny_controller, tmp_path):
    """Every earlier ``--out`` layout (before the body columns, before ``outside_preset``,
    before the judge's columns) records no judge: ``--resume`` exits 2 saying so (what scored
    it cannot be checked), nothing is appended, and ``--rescore`` sets it aside and starts
    over."""
    from bodies import write_designs_csv
    from evo_design.cli.evaluate_cmd import BODY_COLUMNS, PAIR_COLUMNS, RECORD_COLUMNS
    designs = tmp_path / "designs.csv"
    write_designs_csv(designs, [Design.default(), Design({"weight": 1.2, "height": 1.1})])
    args = ["evaluate", str(designs), "--clips", "humanoid3d_walk", "--checkpoint",
            str(tiny_controller), "--jobs", "1", "--no-progress"]
    run(*args, "--out", str(tmp_path / "new.csv"))
    with open(tmp_path / "new.csv") as fh:
        fresh = list(csv.DictReader(fh))
    layouts = (PAIR_COLUMNS[:-len(BODY_COLUMNS + RECORD_COLUMNS)],
               PAIR_COLUMNS[:-len(RECORD_COLUMNS) - 1], PAIR_COLUMNS[:-len(RECORD_COLUMNS)])
    for k, old in enumerate(layouts):
        path = tmp_path / f"old{k}.csv"
        with open(path, "w", newline="") as fh:   # the first pair, as an old run wrote it
            w = csv.DictWriter(fh, fieldnames=old, extrasaction="ignore")
            w.writeheader()
            w.writerow(fresh[0])
        written = path.read_text()
        proc = run(*args, "--out", str(path), "--resume", check=False)
        assert proc.returncode == 2 and path.read_text() == written
        assert f"{path}: written before scores recorded their judge" in proc.stderr
    run(*args, "--out", str(path), "--rescore")
    with open(path) as fh:
        assert list(csv.DictReader(fh)) == fresh
    assert [p.read_text() for p in tmp_path.glob("old2.rescored-*.csv")] == [written]


def test_categories_command(tiny_controller):
    proc = run("categories", "--checkpoint", str(tiny_controller))
    cats = json.loads(proc.stdout.strip().splitlines()[-1])
    assert cats == {"run": ["humanoid3d_run"], "walk": ["humanoid3d_walk"]}


def test_keep_clips_add_their_weighted_return_and_their_steps(tiny_controller, clips, tmp_path):
    """keep_weight x the return on the keep clips joins the objective; every design costs the
    keep clips' steps too; target metrics stay the targets'; a resume must keep the same clips."""
    from evo_design.search.cma import CmaConfig, cma_search
    from evo_design.search.common import SearchStateError, search_clips
    from evo_design.evaluator import summarize_pairs
    walk, keep = clips[:1], clips[1:]
    per_design = sum(c.n_frames - 1 for c in walk + keep)
    config = CmaConfig(budget=per_design * 5, popsize=4, seed=3, keep_weight=0.5,
                       symmetric=False, preset="free")
    ev = _evaluator(tiny_controller)
    result = cma_search(walk, evaluator=ev, config=config, state_path=tmp_path / "s.pkl",
                        keep_clips=keep)
    assert [e.steps for e in result.history] == [per_design * (k + 1) for k in range(5)]
    base = result.history[0]
    row = ev.evaluate([Design.default()], walk + keep)[0]
    target, kept = summarize_pairs(row[:1]), summarize_pairs(row[1:])
    assert base.keep_return == pytest.approx(kept["objective"]) and kept["return"] > 0
    assert kept["objective"] == kept["return"]             # the default objective is the return
    assert base.objective == pytest.approx(target["return"] + 0.5 * kept["return"])
    assert base.mpjpe == pytest.approx(target["mpjpe"]) and base.keep_success == kept["success_rate"]
    with pytest.raises(SearchStateError, match="keeps clips"):
        cma_search(walk, evaluator=ev, config=config, state_path=tmp_path / "s.pkl", resume=True,
                   keep_clips=walk)
    with pytest.raises(ValueError, match="go together"):
        search_clips(walk, keep, 0.0)
    with pytest.raises(ValueError, match="keep_weight must be"):
        CmaConfig(keep_weight=-1.0)


def test_keep_clips_are_the_shortest_of_each_training_category():
    from controller.motion.library import MotionLibrary, builtin_motion_files
    from evo_design.targets import keep_clips
    paths = [str(p) for p in builtin_motion_files()]
    lib, _ = MotionLibrary.load(paths)
    names = [n for n in lib.names() if not lib[n].mirrored]
    split = {n: ("test" if k % 5 == 4 else "train") for k, n in enumerate(sorted(names))}
    info = {"motions": paths, "split": split}
    train = [lib[n] for n in names if split[n] == "train" and n != "humanoid3d_walk"]
    cats = {c.category for c in train}
    k = min(3, len(cats))
    picked = keep_clips(info, keep_weight=1.0, count=k, targets=[lib["humanoid3d_walk"]])
    assert len(picked) == k and len({c.category for c in picked}) == k
    for c in picked:
        assert split[c.name] == "train" and not c.mirrored and c.name != "humanoid3d_walk"
        assert c.n_frames == min(t.n_frames for t in train if t.category == c.category)
    assert keep_clips(info, keep_weight=0.0, count=k) == []
    with pytest.raises(ValueError, match="--keep-clips must be >= 1"):
        keep_clips(info, keep_weight=1.0, count=0)


def test_scene_clips_leave_categories_and_splits_and_a_named_one_is_searched_with_a_warning(tmp_path):
    """A library folder with a walk and the same walk 0.5 m up (a scene clip, category walk):
    ``--category walk`` leaves the raised one out with a warning (``--include-scene`` keeps
    it); named, it is kept with a warning; a recorded test split loses it, and so do the
    keep clips."""
    from dataclasses import replace
    from controller.motion.importing import import_clip
    from controller.motion.library import builtin_motion_files
    from evo_design.targets import TargetError, keep_clips, target_clips, test_split
    walk = import_clip(next(p for p in builtin_motion_files() if p.stem == "humanoid3d_walk"))
    lib = tmp_path / "lib"
    lib.mkdir()
    walk.save(lib / "walk.npz")
    replace(walk, name="walk_on_a_box", root_pos=walk.root_pos + [0.0, 0.0, 0.5],
            meta={}).save(lib / "walk_on_a_box.npz")
    said = []
    pick = dict(specs=None, library_dir=str(lib), mirrored=False, warn=said.append)
    assert [c.name for c in target_clips({}, category="walk", **pick)] == ["humanoid3d_walk"]
    assert "left out scene clip(s) of 'walk': walk_on_a_box" in said[-1]
    assert sorted(c.name for c in target_clips({}, category="walk", include_scene=True, **pick)) \
        == ["humanoid3d_walk", "walk_on_a_box"]
    named = target_clips({}, specs=["walk_on_a_box"], category=None, library_dir=str(lib),
                         mirrored=False, warn=said.append)
    assert [c.name for c in named] == ["walk_on_a_box"]
    assert said[-1].startswith("walk_on_a_box is a scene clip") and "for 1.3 s" in said[-1]   # 38 frames
    (lib / "walk.npz").unlink()
    with pytest.raises(TargetError, match="only scene clips"):
        target_clips({}, category="walk", **pick)
    info = {"motions": [str(lib)], "split": {"walk_on_a_box": "test"}}
    assert test_split(info, None, warn=said.append) == []
    assert [c.name for c in test_split(info, None, include_scene=True, warn=said.append)] == \
        ["walk_on_a_box"]
    info["split"] = {"walk_on_a_box": "train"}
    with pytest.raises(ValueError, match="no training split"):
        keep_clips(info, keep_weight=1.0, count=1, warn=said.append)


def test_a_controller_trained_on_cleaned_references_is_searched_on_cleaned_ones():
    """Targets (by name, by file) and the test split are imported as the checkpoint's
    references were: cleaned when ``info["clean_contacts"]``, else as imported."""
    from controller.motion.library import builtin_motion_files
    from evo_design.targets import target_clips, test_split
    walk = next(p for p in builtin_motion_files() if p.stem == "humanoid3d_walk")
    for cleaned in (False, True):
        info = {"motions": [str(walk)], "split": {"humanoid3d_walk": "test"},
                "clean_contacts": cleaned}
        for specs in (["humanoid3d_walk"], [str(walk)]):
            (clip,) = target_clips(info, specs=specs, category=None, library_dir=None,
                                   mirrored=False)
            assert ("self_contact" in clip.meta) == cleaned, (specs, cleaned)
        (clip,) = test_split(info, None)
        assert ("self_contact" in clip.meta) == cleaned


def test_evaluate_on_a_dask_cluster_writes_the_loky_rows_and_resumes(tiny_controller, tmp_path):
    """``evaluate --backend dask``: the same rows as on loky workers; cut the output after its
    first pairs (as a kill leaves it, the last line half-written) and ``--resume`` on the
    cluster: every (row, clip) pair once, the same numbers."""
    from distributed import LocalCluster
    from bodies import write_designs_csv
    designs = tmp_path / "designs.csv"
    write_designs_csv(designs, [Design.default(), Design({"beta.muscle": 0.9, "gear.all": 2.0}),
                                Design({"weight": 1.2, "height": 1.1})])
    args = ["evaluate", str(designs), "--clips", "humanoid3d_walk", "humanoid3d_run",
            "--checkpoint", str(tiny_controller), "--no-progress"]
    run(*args, "--out", str(tmp_path / "loky.csv"), "--jobs", "2")
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        dask = ["--backend", "dask", "--scheduler", cluster.scheduler_address]
        run(*args, "--out", str(tmp_path / "dask.csv"), *dask)
        lines = (tmp_path / "dask.csv").read_text().splitlines(keepends=True)
        (tmp_path / "cut.csv").write_text("".join(lines[:3]) + lines[3][:20])   # header, 2 pairs, half a line
        run(*args, "--out", str(tmp_path / "cut.csv"), "--resume", *dask)
    finally:
        cluster.close()

    def rows(name):
        with open(tmp_path / name) as fh:
            return sorted((r["line"], r["clip"], tuple(r.values())) for r in csv.DictReader(fh))
    assert len(rows("loky.csv")) == 6
    assert rows("dask.csv") == rows("loky.csv") == rows("cut.csv")
