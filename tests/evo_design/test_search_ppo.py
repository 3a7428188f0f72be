"""The PPO design policy: the two-stage episode (r_0 = 0), the clipped update on a known
objective, a search with the tiny real controller (frozen, resumable), and the ``search
--method ppo`` and ``compare`` commands."""
import csv
import hashlib
import json

import numpy as np
import pytest
import torch

from bodies import Design
import fault_hooks
from cli_runner import run

WALK_STEPS = 37          # the built-in walk: 38 frames


@pytest.fixture(scope="module")
def walk():
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    return [lib["humanoid3d_walk"]]


def test_design_stage_earns_nothing_and_the_advantage_is_the_two_stage_gae():
    from evo_design.search.ppo import design_advantages, stage_rewards
    R = np.array([3.0, -1.0, 0.5])
    rewards = stage_rewards(R)
    assert rewards.shape == (3, 2)
    assert np.all(rewards[:, 0] == 0.0) and np.array_equal(rewards[:, 1], R)
    v0, v1 = np.array([1.0, 1.0, 1.0]), np.array([2.0, 0.0, 0.5])
    adv, t0, t1 = design_advantages(rewards, v0, v1, lam=1.0)
    assert np.allclose(adv, R - v0)                # lambda 1: the return minus the baseline
    assert np.allclose(t0, R) and np.allclose(t1, R)   # gamma 1: both stages' targets are R
    adv, t0, _ = design_advantages(rewards, v0, v1, lam=0.0)
    assert np.allclose(adv, v1 - v0)               # lambda 0: the control-stage value V(s_1, D)


def test_ppo_update_moves_the_mean_towards_higher_return():
    from evo_design.search.ppo import DesignAgent, PpoConfig, ppo_update, sample_designs
    rng = np.random.default_rng(0)
    dim, target = 6, np.array([0.6, -0.5, 0.4, 0.0, -0.3, 0.5])
    objective = lambda X: -((np.clip(X, -1, 1) - target) ** 2).sum(axis=1)   # known optimum
    features = rng.normal(size=(2, 5))                   # two "clips"
    config = PpoConfig(batch_size=16, sigma0=0.3, seed=1, symmetric=False, preset="free")
    agent = DesignAgent.create(5, np.zeros(dim), config)
    g = torch.Generator().manual_seed(1)
    f = torch.as_tensor(features)
    mean = lambda: agent.policy.mean(f).detach().numpy().copy()
    m0 = mean()
    assert np.array_equal(m0, np.zeros(dim))             # starts at x0 (the base design)
    batch = sample_designs(agent, features, 16, generator=g, log_std=np.log(0.3))
    stats = ppo_update(agent, features, batch, objective(batch.raw), cost=10, config=config,
                       generator=g)
    step = mean() - m0
    assert np.dot(step, target - m0) > 0.3 * np.linalg.norm(step) * np.linalg.norm(target)
    assert stats["epochs"] == config.update_epochs and stats["mean_shift"] > 0
    for _ in range(25):
        batch = sample_designs(agent, features, 16, generator=g, log_std=np.log(0.2))
        ppo_update(agent, features, batch, objective(batch.raw), cost=10, config=config,
                   generator=g)
    assert np.linalg.norm(mean() - target) < 0.35 * np.linalg.norm(m0 - target)
    assert objective(mean()[None])[0] > 0.5 * objective(m0[None])[0]     # a better return
    # the log-std schedule: sigma0 at the start, sigma_final when the budget is spent
    from evo_design.search.ppo import log_std_at
    assert np.exp(log_std_at(config, 0.0)) == pytest.approx(config.sigma0)
    assert np.exp(log_std_at(config, 1.0)) == pytest.approx(config.sigma_final)


def test_config_is_checked_early():
    from evo_design.errors import SettingError
    from evo_design.search.ppo import PpoConfig
    with pytest.raises(SettingError, match="objective"):   # an input error: the CLI's status 2
        PpoConfig(objective="steps")
    with pytest.raises(SettingError, match="batch_size"):
        PpoConfig(batch_size=1)
    with pytest.raises(SettingError, match="sigma0"):
        PpoConfig(sigma0=0.0)


def _search(ckpt, clips, out, *, budget, resume=False, kill_after=None):
    from evo_design.search.ppo import PpoConfig, ppo_search
    from evo_design.evaluator import Evaluator, EvaluatorConfig, ResultStore
    _seen, on_result = fault_hooks.kill_after(kill_after)
    ev = Evaluator(EvaluatorConfig(checkpoint=str(ckpt), jobs=1),
                   store=ResultStore(out / "pairs.jsonl"))
    result = ppo_search(clips, evaluator=ev, config=PpoConfig(budget=budget, batch_size=4, seed=5,
                                                              symmetric=True, preset="free"),
                        state_path=out / "state.pkl", resume=resume, on_result=on_result)
    return result, ev


def test_ppo_search_is_resumable_and_leaves_the_controller_frozen(tiny_controller, walk, tmp_path):
    from controller.checkpoint import Controller
    from evo_design.evaluator import _WORKER
    budget = WALK_STEPS * (1 + 2 * 5)          # the base design, two batches of 4 + their means
    digest = hashlib.sha256(tiny_controller.read_bytes()).hexdigest()
    whole, ev = _search(tiny_controller, walk, tmp_path / "whole", budget=budget)
    assert ev.evaluations == 11 and whole.steps == budget and whole.generations == 2
    assert [e.generation for e in whole.history] == [-1] + [0] * 5 + [1] * 5
    assert whole.history[0].x == pytest.approx(Design.default().normalized(symmetric=True))
    assert whole.best_objective >= whole.base_objective > 0 and len(whole.updates) == 2
    assert whole.mean_design is not None and whole.popsize == 5 and whole.dimension == 81
    xs = np.array([e.x for e in whole.history[1:5]])
    assert np.all(np.abs(xs) <= 1.0) and len({tuple(x) for x in xs}) == 4   # sampled, clamped

    # the controller is frozen: the worker's weights equal a fresh load of the file
    (used,) = [v for k, v in _WORKER.items() if k[0] == "controller"]
    fresh = Controller.load(tiny_controller).net.state_dict()
    actor = [k for k in fresh if not k.startswith("critic.")]
    assert actor and all(torch.equal(used.net.state_dict()[k], fresh[k]) for k in actor)
    assert not any(p.requires_grad for p in used.net.parameters())
    assert hashlib.sha256(tiny_controller.read_bytes()).hexdigest() == digest

    with pytest.raises(fault_hooks.Kill):                # killed in the second batch
        _search(tiny_controller, walk, tmp_path / "cut", budget=budget, kill_after=8)
    resumed, ev = _search(tiny_controller, walk, tmp_path / "cut", budget=budget, resume=True)
    assert ev.evaluations == 11 - 8           # nothing finished ran again
    assert [e.objective for e in resumed.history] == [e.objective for e in whole.history]
    assert [e.x for e in resumed.history] == [e.x for e in whole.history]
    assert resumed.best == whole.best and resumed.mean_design == whole.mean_design
    assert [u["mean_shift"] for u in resumed.updates] == [u["mean_shift"] for u in whole.updates]
    pairs = [json.loads(line) for line in (tmp_path / "cut" / "pairs.jsonl").read_text().splitlines()]
    assert len(pairs) == 11 == len({(p["design"], p["clip"]) for p in pairs})

    from evo_design.search.common import SearchStateError
    from evo_design.search.ppo import PpoConfig, ppo_search
    from evo_design.evaluator import Evaluator, EvaluatorConfig
    with pytest.raises(SearchStateError, match="batch_size"):
        ppo_search(walk, evaluator=Evaluator(EvaluatorConfig(checkpoint=str(tiny_controller),
                                                             jobs=1)),
                   config=PpoConfig(budget=budget, batch_size=3, seed=5, symmetric=True,
                                    preset="free"),
                   state_path=tmp_path / "cut" / "state.pkl", resume=True)


def _main(capsys, *args):
    """The command line in this process (for the quick paths: refusals, a finished resume)."""
    from evo_design.cli import main
    capsys.readouterr()
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_search_method_ppo_writes_the_search_outputs(tiny_controller, tmp_path, capsys):
    out = tmp_path / "ppo"
    args = ["search", "--clip", "humanoid3d_walk", "--method", "ppo", "--budget",
            str(WALK_STEPS * 9), "--popsize", "3", "--seed", "2", "--out", str(out),
            "--checkpoint", str(tiny_controller), "--jobs", "2", "--test-clips", "0"]
    proc = run(*args)
    last = json.loads(proc.stdout.strip().splitlines()[-1])
    assert last["method"] == "ppo" and last["steps"] == WALK_STEPS * 9 and last["evaluations"] == 9
    assert "target: base -> found" in proc.stdout and "ppo" in proc.stderr
    for name in ("best_design.json", "humanoid.xml", "history.csv", "result.json", "curve.png",
                 "bodies.png", "ppo_state.pkl", "ppo_updates.csv", "evaluations.jsonl"):
        assert (out / name).is_file(), name
    result = json.loads((out / "result.json").read_text())
    assert result["search"]["method"] == "ppo" and result["search"]["generations"] == 2
    # the default parsimony pass (at most half the search's 9 designs) gives the found body
    pars = result["parsimony"]
    assert pars["designs"] == 4 and 1 <= pars["evaluations"] <= 4
    assert pars["objective_before"] == pytest.approx(result["search"]["best_objective"])
    assert result["best"]["target"]["objective"] == pytest.approx(pars["objective_after"])
    assert set(result["policy_mean_design"]) == set(Design.default().as_flat())
    with open(out / "history.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 9
    # Table 1's row shows the policy's own final mean design beside the best sample: the last
    # evaluation of the budget, read back from the store
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "design_tables", Path(__file__).resolve().parents[2] / "scripts" / "design_tables.py")
    tables = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tables)
    row = tables.row(out)
    with open(out / "history.csv") as fh:
        last = list(csv.DictReader(fh))[-1]
    assert row["policy_mean"]["success_rate"] == float(last["success_rate"])
    assert row["policy_mean"]["mpjpe"] == pytest.approx(float(last["mpjpe"]), rel=1e-3)
    assert "PPO mean design" in tables.markdown([row])
    code, _, err = _main(capsys, *args)
    assert code == 2 and "--resume" in err
    code, _, err = _main(capsys, *[a if a != "ppo" else "cma" for a in args])
    assert code == 2 and "holds a ppo search" in err


def test_compare_runs_both_methods_on_every_seed(tiny_controller, tmp_path, capsys):
    import imageio.v3 as iio
    out = tmp_path / "cmp"
    args = ["compare", "--clip", "humanoid3d_walk", "--budget", str(WALK_STEPS * 7), "--seeds",
            "2", "--popsize", "3", "--out", str(out), "--checkpoint", str(tiny_controller),
            "--workers", "2", "--no-progress"]
    proc = run(*args)
    doc = json.loads((out / "compare.json").read_text())
    assert set(doc["summary"]) == {"ppo", "cma"}
    assert sorted((r["method"], r["seed"]) for r in doc["runs"]) == [
        ("cma", 0), ("cma", 1), ("ppo", 0), ("ppo", 1)]
    for method, s in doc["summary"].items():
        assert s["seeds"] == [0, 1] and s["best_return"]["mean"] >= doc["base_return"] > 0
        assert s["steps"] <= WALK_STEPS * 7
        assert {"best_return", "success_rate", "mpjpe", "seconds"} <= set(s)
    assert "best return" in proc.stdout and "±" in proc.stdout
    assert "| ppo |" in (out / "compare.md").read_text()
    assert iio.imread(out / "compare.png").std() > 5
    for method in ("ppo", "cma"):
        assert (out / f"{method}_seed1" / "best_design.json").is_file()
    # the compare folder's page: the tables and the plot, inlined
    code, stdout, _ = _main(capsys, "report", str(out))
    assert code == 0 and json.loads(stdout.strip().splitlines()[-1])["report"] == str(out / "report.html")
    page = (out / "report.html").read_text()
    assert "<td>ppo</td>" in page and "<td>cma</td>" in page and "<th>best return</th>" in page
    assert page.count("data:image/png;base64,") == 1
    # resumable: the finished runs are read back, nothing is evaluated again
    before = {p: p.read_text() for p in out.glob("*_seed*/evaluations.jsonl")}
    code, stdout, _ = _main(capsys, *args, "--resume")
    assert code == 0
    assert json.loads(stdout.strip().splitlines()[-1])["summary"]["ppo"]["best_return"] == \
        doc["summary"]["ppo"]["best_return"]
    assert {p: p.read_text() for p in out.glob("*_seed*/evaluations.jsonl")} == before
    code, _, err = _main(capsys, *args)
    assert code == 2 and "--resume" in err


def test_the_anneal_goes_on_from_where_it_was_under_a_new_budget():
    from evo_design.search.ppo import (PpoConfig, anneal_log_std, log_std_at, new_anneal,
                                       resumed_anneal)
    config = PpoConfig(budget=1000, sigma0=0.3, sigma_final=0.1)
    fresh = new_anneal(config)
    for spent in (0, 37, 500, 999, 1000, 1200):     # a new schedule is log_std_at's, bit for bit
        assert anneal_log_std(fresh, spent, sigma_final=0.1) == log_std_at(config, spent / 1000)
    # resumed at the same budget: the same schedule
    assert resumed_anneal(fresh, 400, budget=1000, sigma_final=0.1) is fresh
    # cut short at 400 steps (sigma 0.3^0.6 0.1^0.4) and resumed with 2000: from there to 0.1
    longer = resumed_anneal(fresh, 400, budget=2000, sigma_final=0.1)
    reached = 0.6 * np.log(0.3) + 0.4 * np.log(0.1)
    assert longer == {"from_steps": 400, "from_log_std": pytest.approx(reached, abs=1e-15),
                      "to_steps": 2000}
    assert anneal_log_std(longer, 400, sigma_final=0.1) == pytest.approx(reached, abs=1e-15)
    assert anneal_log_std(longer, 1200, sigma_final=0.1) == pytest.approx(
        0.5 * reached + 0.5 * np.log(0.1), abs=1e-15)
    assert anneal_log_std(longer, 2000, sigma_final=0.1) == pytest.approx(np.log(0.1), abs=1e-15)
    # a finished search given more steps explores at sigma_final, never at sigma0 again
    done = resumed_anneal(fresh, 1000, budget=3000, sigma_final=0.1)
    for spent in (1000, 1500, 3000):
        assert anneal_log_std(done, spent, sigma_final=0.1) == pytest.approx(np.log(0.1),
                                                                             abs=1e-15)
    # resumed with a smaller budget than it had reached: held at the log-std it had reached
    short = resumed_anneal(fresh, 400, budget=400, sigma_final=0.1)
    assert anneal_log_std(short, 400, sigma_final=0.1) == pytest.approx(np.log(0.1), abs=1e-15)


def test_ppo_search_resumed_with_a_larger_budget_continues_its_schedule(tiny_controller, walk,
                                                                        tmp_path):
    b1 = WALK_STEPS * (1 + 2 * 5)               # the base design and two updates of 4 + mean
    b2 = WALK_STEPS * (1 + 4 * 5)               # two more updates
    whole, _ = _search(tiny_controller, walk, tmp_path / "whole", budget=b1)
    with pytest.raises(fault_hooks.Kill):       # killed at the first update's mean
        _search(tiny_controller, walk, tmp_path / "cut", budget=b1, kill_after=6)
    longer, ev = _search(tiny_controller, walk, tmp_path / "cut", budget=b2, resume=True)
    assert longer.steps == b2 and len(longer.updates) == 4 and ev.evaluations == 21 - 6
    # up to the kill, the first run's schedule and designs, exactly
    assert longer.updates[0]["sigma"] == whole.updates[0]["sigma"]
    assert [e.x for e in longer.history[:6]] == [e.x for e in whole.history[:6]]
    # then from the log-std reached at the kill (the base and 4 designs in the history: the
    # mean's pair was stored, not yet counted) to sigma_final at b2
    lo, lf = np.log(0.3), np.log(0.1)                    # PpoConfig's sigma0, sigma_final
    cut = 5 * WALK_STEPS
    reached = lo + cut / b1 * (lf - lo)
    for update, spent in zip(longer.updates[1:], (6, 11, 16)):     # sampled at these designs
        expected = reached + (spent * WALK_STEPS - cut) / (b2 - cut) * (lf - reached)
        assert update["sigma"] == pytest.approx(np.exp(expected), rel=1e-12)
    # the uninterrupted run had annealed faster: the second update's std differs
    assert whole.updates[1]["sigma"] < longer.updates[1]["sigma"] * (1 - 1e-3)
    # a finished search given more steps goes on at sigma_final, not from sigma0 again
    more, _ = _search(tiny_controller, walk, tmp_path / "whole", budget=b2, resume=True)
    assert [u["sigma"] for u in more.updates[:2]] == [u["sigma"] for u in whole.updates]
    assert [u["sigma"] for u in more.updates[2:]] == pytest.approx([0.1, 0.1], rel=1e-12)
