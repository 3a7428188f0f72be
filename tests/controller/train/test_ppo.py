"""PPO, its sampler and checkpoints: GAE on hand-computed numbers, hard-negative mining, the
same batch from in-process, loky and Dask workers, a short run that improves the return,
exact resume, and the shipped-checkpoint round trip."""
from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest
import torch

from controller.checkpoint import SHIPPED, CheckpointError, Controller
from controller.train.export import export_controller
from controller.train.design_distribution import DesignDistribution
from controller.sim.env import BASE_ACTION_DIM, EnvConfig, action_dim
from controller.rollouts import evaluate_clip, summarize
from controller.sim.features import OBS_DIM
from controller.motion.library import MotionLibrary, builtin_motion_files
from controller.policy import ActorCritic, NetConfig, ObsNormalizer, swap_rfc_head
from controller.train.config import TrainConfig, parse_stages
from controller.train.ppo import HardNegatives, Trainer
from controller.train.experience import (CollectTask, LibrarySpec, close_clients, collect,
                                collect_parallel, gae)

WALK = [str(p) for p in builtin_motion_files() if p.name == "humanoid3d_walk.txt"]


def test_gae_on_hand_computed_numbers():
    r = np.array([1.0, 1.0, 1.0])
    v = np.array([0.5, 0.4, 0.3])
    nv = np.array([0.4, 0.3, 0.2])
    ends = np.array([False, True, False])
    term = np.array([False, False, False])
    g, lam = 0.9, 0.8
    adv = gae(r, v, nv, ends, term, gamma=g, lam=lam)
    d2 = 1.0 + g * 0.2 - 0.3
    d1 = 1.0 + g * 0.3 - 0.4            # episode ends at t=1 (truncated: bootstrapped)
    d0 = 1.0 + g * 0.4 - 0.5
    np.testing.assert_allclose(adv, [d0 + g * lam * d1, d1, d2])
    adv_t = gae(r, v, nv, ends, np.array([False, True, False]), gamma=g, lam=lam)
    assert adv_t[1] == pytest.approx(1.0 - 0.4)          # a failure has no future value


def test_hard_negatives_prefer_failing_clips():
    h = HardNegatives(3, tau=0.1, alpha=0.05, history=50, p_hard=0.5)
    for _ in range(40):
        h.record(0, False)
        h.record(1, True)
        h.record(2, True)
    p = h.probs()
    assert p.sum() == pytest.approx(1.0)
    assert p[0] > 0.5 and p[1] == pytest.approx(p[2]) and p[1] >= 0.5 / 3
    h2 = HardNegatives(3, tau=0.1, alpha=0.05, history=50, p_hard=0.5)
    h2.load_state_dict(h.state_dict())
    np.testing.assert_allclose(h2.probs(), p)
    assert list(h2.hist[0]) == [False] * 40


def test_boosted_categories_share_the_base_draw():
    h = HardNegatives(4, tau=0.1, alpha=0.05, history=50, p_hard=0.5,
                      base_weights=np.array([4.0, 1.0, 1.0, 1.0]))
    for c in range(4):                        # all equally good: the hard half is uniform
        h.record(c, True)
    p = h.probs()
    assert p.sum() == pytest.approx(1.0)
    assert p[0] == pytest.approx(0.5 / 4 + 0.5 * 4 / 7)
    assert p[1] == pytest.approx(0.5 / 4 + 0.5 / 7)
    with pytest.raises(ValueError, match="base_weights"):
        HardNegatives(3, tau=0.1, alpha=0.05, history=50, p_hard=0.5, base_weights=np.zeros(3))


def test_stages_and_head_swap():
    assert [(s.rfc, s.samples) for s in parse_stages("all:1e6, foot:2.5e6")] == \
        [("all", 1_000_000), ("foot", 2_500_000)]
    with pytest.raises(ValueError):
        parse_stages("all")
    st = parse_stages("foot:100:1>0,foot:50:0.25")
    assert (st[0].assist(0), st[0].assist(50), st[0].assist(100)) == (1.0, 0.5, 0.0)
    assert st[1].assist(10) == 0.25
    with pytest.raises(ValueError, match="assist strengths"):
        parse_stages("foot:100:2")
    net = ActorCritic(OBS_DIM, action_dim("all"), NetConfig(hidden=[32, 16]))
    new = swap_rfc_head(net, "foot", old_rfc="all")
    x = torch.randn(4, OBS_DIM)
    torch.testing.assert_close(new.actor(x)[:, :BASE_ACTION_DIM], net.actor(x)[:, :BASE_ACTION_DIM])
    torch.testing.assert_close(new.value(x), net.value(x))
    assert new.act_dim == 255
    with pytest.raises(ValueError, match="acts with"):
        swap_rfc_head(net, "foot", old_rfc="root")


def test_unknown_stage_fields_and_removed_modes_are_errors():
    with pytest.raises(ValueError, match="unknown stage field"):
        parse_stages("foot:100:cop=1")
    with pytest.raises(ValueError, match="unknown stage field 'cap'"):
        parse_stages("foot:100:cap=1>0")
    with pytest.raises(ValueError, match="rfc mode must be one of"):
        parse_stages("footroot:100")


def test_head_swap_carries_the_blocks_two_modes_share():
    """RFC-Root -> relay keeps the root wrench's rows (the modes share that block); without
    the old mode no block is shared."""
    torch.manual_seed(0)
    root = ActorCritic(OBS_DIM, action_dim("root"), NetConfig(hidden=[32, 16]))
    x = torch.randn(4, OBS_DIM)
    relay = swap_rfc_head(root, "relay", old_rfc="root")
    torch.testing.assert_close(relay.actor(x), root.actor(x))
    fresh = swap_rfc_head(root, "relay")
    torch.testing.assert_close(fresh.actor(x)[:, :BASE_ACTION_DIM], root.actor(x)[:, :BASE_ACTION_DIM])
    assert not torch.allclose(fresh.actor(x)[:, -6:], root.actor(x)[:, -6:])


def test_training_configs_with_removed_settings():
    """A training state's config that records the removed settings at their old defaults
    loads as today's; one that asks for a removed value is a CheckpointError naming the
    field and value."""
    old = {**asdict(TrainConfig()), "foot_gate": "contact", "fail_on": "mean"}
    del old["velocity_feedforward"]                   # runs from before it trained without it
    assert TrainConfig.from_dict(old, source="run.pt") == TrainConfig(velocity_feedforward=False)
    for field, value in (("foot_gate", "near"), ("fail_on", "max")):
        with pytest.raises(CheckpointError, match=f"run.pt: config.{field} = '{value}'"):
            TrainConfig.from_dict({**old, field: value}, source="run.pt")
    with pytest.raises(CheckpointError, match="run.pt: config.stages = 'footroot:1e6:cap=0.2>0'"):
        TrainConfig.from_dict({**old, "stages": "footroot:1e6:cap=0.2>0"}, source="run.pt")


def test_old_shipped_checkpoints_load_and_removed_values_are_named(tmp_path):
    """The shipped checkpoint records ``foot_gate`` and ``fail_on`` at their defaults: it
    loads; the same file asking for a removed mode, gate or failure rule does not."""
    st = torch.load(SHIPPED, weights_only=True)
    assert st["env"]["foot_gate"] == "contact" and st["env"]["fail_on"] == "mean"
    ctrl = Controller.load(SHIPPED)
    assert "foot_gate" not in asdict(ctrl.env) and ctrl.rfc == st["env"]["rfc"]
    for field, value in (("rfc", "contact"), ("rfc", "footroot"), ("foot_gate", "near"),
                         ("fail_on", "max"), ("reward", "imitation_no_rfc")):
        path = tmp_path / f"{field}_{value}.pt"
        torch.save({**st, "env": {**st["env"], field: value}}, path)
        with pytest.raises(CheckpointError, match=f"{path.name}: env.{field} = '{value}'"):
            Controller.load(path)


def test_trainer_closes_its_dask_client(tmp_path, monkeypatch):
    """``with Trainer(...)`` closes the client of its scheduler on leaving (and only that
    one); closing again is harmless."""
    from controller.train import experience

    class FakeClient:
        closed = 0

        def close(self):
            self.closed += 1

    mine, other = FakeClient(), FakeClient()
    monkeypatch.setattr(experience, "_CLIENTS", {("client", "tcp://a:1"): mine,
                                                 ("client", "tcp://b:2"): other})
    with Trainer(_short_config(tmp_path, scheduler="tcp://a:1", hidden=[32, 32])) as trainer:
        assert mine.closed == 0
    assert mine.closed == 1 and other.closed == 0
    assert list(experience._CLIENTS) == [("client", "tcp://b:2")]
    trainer.close()
    assert mine.closed == 1
    close_clients()
    assert other.closed == 1 and not experience._CLIENTS


def test_obs_normalizer_matches_numpy():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, (1000, 5))
    n = ObsNormalizer(5)
    for part in np.array_split(x, 7):
        n.update(part)
    np.testing.assert_allclose(n.mean, x.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(n.var, x.var(axis=0), rtol=1e-5)


def _tiny_task(seed: int = 0) -> CollectTask:
    torch.manual_seed(0)
    net = ActorCritic(OBS_DIM, action_dim("root"), NetConfig(hidden=[32, 32]))
    return CollectTask(library=LibrarySpec(paths=tuple(WALK), mirrored=False),
                       env=EnvConfig(rfc="root"), policy=net.describe(),
                       weights={k: v.numpy() for k, v in net.state_dict().items()},
                       obs_norm=ObsNormalizer(OBS_DIM).state_dict(), clip_probs=np.ones(1),
                       designs=DesignDistribution(1.0, 0.0, 0.0, 0.0), n_envs=2, n_steps=12,
                       seed=seed)


def _same_batches(a, b) -> None:
    for k in ("obs", "actions", "logp", "values", "advantages", "returns", "rewards"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert [e["length"] for e in a.episodes] == [e["length"] for e in b.episodes]


def test_collect_is_seeded_and_shaped():
    a, b = collect(_tiny_task()), collect(_tiny_task())
    _same_batches(a, b)
    assert a.obs.shape == (24, OBS_DIM) and a.actions.shape == (24, action_dim("root"))
    assert np.all(np.isfinite(a.advantages)) and set(a.terms) == {"pose", "vel", "pos", "rfc"}
    assert not np.array_equal(collect(_tiny_task(seed=1)).actions, a.actions)


def test_loky_and_dask_workers_give_the_in_process_batch():
    from distributed import LocalCluster
    want = [collect(_tiny_task(s)) for s in (0, 1)]
    loky = collect_parallel([_tiny_task(0), _tiny_task(1)], n_jobs=2)
    for w, g in zip(want, loky):
        _same_batches(w, g)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = collect_parallel([_tiny_task(0), _tiny_task(1)], scheduler=cluster.scheduler_address)
        close_clients(cluster.scheduler_address)
    for w, g in zip(want, dask):
        _same_batches(w, g)


def _short_config(out, **kw) -> TrainConfig:
    base = dict(out=str(out), motions=WALK, mirrored=False, n_workers=1, envs_per_worker=8,
                steps_per_env=64, stages="root:1e6", hidden=[256, 256], policy_lr=2e-4,
                value_lr=1e-3, design_mix=[1.0, 0.0, 0.0, 0.0], minibatch=256,
                checkpoint_minutes=1e9, torch_threads=1, target_kl=1.0)
    base.update(kw)
    return TrainConfig(**base)


def test_short_training_improves_the_return_on_one_clip(tmp_path):
    trainer = Trainer(_short_config(tmp_path))
    trainer.run(max_iterations=40)
    rows = [json.loads(line) for line in open(tmp_path / "progress.jsonl")]
    first = np.mean([r["reward"] for r in rows[:5]])
    last = np.mean([r["reward"] for r in rows[-5:]])
    assert len(rows) == 40 and last > first + 0.02, (first, last)


def test_resume_continues_exactly(tmp_path):
    straight = Trainer(_short_config(tmp_path / "a", stages="all:1024,root:1e6"))
    straight.run(max_iterations=3)
    part = Trainer(_short_config(tmp_path / "b", stages="all:1024,root:1e6"))
    part.run(max_iterations=1)
    resumed = Trainer(_short_config(tmp_path / "b", stages="all:1024,root:1e6"), resume=True)
    assert resumed.samples == 512
    resumed.run(max_iterations=2)
    assert resumed.samples == straight.samples == 1536
    assert resumed.net.act_dim == action_dim("root")        # the curriculum switched the head
    for k, v in straight.net.state_dict().items():
        torch.testing.assert_close(resumed.net.state_dict()[k], v, rtol=0, atol=0)
    np.testing.assert_array_equal(resumed.norm.mean, straight.norm.mean)


def test_resume_may_add_a_stage_after_the_finished_ones(tmp_path):
    done = Trainer(_short_config(tmp_path, stages="root:512"))
    done.run()
    assert done.samples == 512 and done.stage == 1
    more = Trainer(_short_config(tmp_path, stages="root:512,relay:512"), resume=True)
    assert more.samples_per_stage == [512, 0]
    more.run()
    assert more.samples == 1024 and more.samples_per_stage == [512, 512]
    assert more.net.act_dim == action_dim("relay")       # same 6-number head: carried on


def test_a_stage_may_lower_the_action_log_std(tmp_path):
    """``logstd=A>B`` ramps the fixed exploration noise over a stage; without the field a stage
    keeps the net's; the workers sample with the new one (its spread shows in the actions)."""
    st = parse_stages("relay:100:logstd=-2.3>-2.9, relay:50")
    assert [round(st[0].log_std(k), 6) for k in (0, 50, 100)] == [-2.3, -2.6, -2.9]
    assert st[1].log_std(10) is None
    with pytest.raises(ValueError, match="log-stds"):
        parse_stages("relay:100:logstd=3")
    done = Trainer(_short_config(tmp_path, stages="root:512"))
    done.run()
    more = Trainer(_short_config(tmp_path, stages="root:512,root:512:logstd=-3.5"), resume=True)
    more.run()
    assert more.samples_per_stage == [512, 512]
    torch.testing.assert_close(more.net.log_std, torch.full((action_dim("root"),), -3.5))
    rows = [json.loads(line) for line in open(tmp_path / "progress.jsonl")]
    assert [r["log_std"] for r in rows] == [-2.3, -3.5]
    batch = collect(more._tasks("root")[0])
    with torch.no_grad():
        mu = more.net.actor(torch.as_tensor(more.norm.normalize(batch.obs), dtype=torch.float32))
    spread = float(np.std(batch.actions - mu.numpy()))
    assert abs(spread / np.exp(-3.5) - 1.0) < 0.1, spread


def test_a_stage_may_lower_the_policy_learning_rate(tmp_path):
    """``lr=A>B`` ramps the policy's Adam step over a stage; a stage without it (and a resumed
    run, whose loaded optimiser state carries the old step) uses the run's ``policy_lr``."""
    st = parse_stages("relay:100:lr=1e-4>2e-5:logstd=-2.3>-2.9, relay:50")
    assert [st[0].policy_lr(k, 3e-4) for k in (0, 50, 100)] == pytest.approx([1e-4, 6e-5, 2e-5])
    assert st[0].log_std(50) == pytest.approx(-2.6)
    assert st[1].policy_lr(10, 3e-4) == 3e-4 and st[1].log_std(10) is None
    with pytest.raises(ValueError, match="learning rates"):
        parse_stages("relay:100:lr=-1e-5")
    done = Trainer(_short_config(tmp_path, stages="root:512"))
    done.run()
    assert done.opt_pi.param_groups[0]["lr"] == 2e-4
    more = Trainer(_short_config(tmp_path, stages="root:512,root:1024:lr=5e-5>1e-5"), resume=True)
    more.run()
    later = Trainer(_short_config(tmp_path, stages="root:512,root:1024:lr=5e-5>1e-5,root:512",
                                  policy_lr=7e-5), resume=True)
    later.run()
    rows = [json.loads(line) for line in open(tmp_path / "progress.jsonl")]
    assert [r["policy_lr"] for r in rows] == pytest.approx([2e-4, 5e-5, 3e-5, 7e-5])
    assert later.opt_pi.param_groups[0]["lr"] == 7e-5


def test_a_stage_may_sharpen_the_residual_penalty(tmp_path):
    """``rfck=A>B`` ramps k_rfc of the reward's residual term exp(-k_rfc ||e||^2) over a stage:
    the workers' rewards charge the same residual forces more (the term falls, the other terms
    stay); the exported controller is judged by the paper's reward and records what it trained
    under."""
    from controller.sim.rewards import RewardWeights
    from controller.train.export import controller_record
    st = parse_stages("relay:100:rfck=1>9, relay:50")
    assert [st[0].k_rfc(k, 1.0) for k in (0, 50, 100)] == pytest.approx([1.0, 5.0, 9.0])
    assert st[1].k_rfc(10, 2.5) == 2.5
    with pytest.raises(ValueError, match="residual sharpness"):
        parse_stages("relay:100:rfck=-1>2")
    with pytest.raises(ValueError, match="rfck="):
        parse_stages("relay:100:rfk=1")
    trainer = Trainer(_short_config(tmp_path, stages="relay:512,relay:1024:rfck=4>12",
                                    w_rfc=0.2))
    trainer.run()
    rows = [json.loads(line) for line in open(tmp_path / "progress.jsonl")]
    assert [r["k_rfc"] for r in rows] == pytest.approx([1.0, 4.0, 8.0])
    assert all(0.0 < r["r_rfc"] <= 1.0 for r in rows)
    task = trainer._tasks("relay", 0.0, 8.0)[0]
    assert task.env.weights == RewardWeights(w_rfc=0.2, k_rfc=8.0)
    loose, sharp = collect(trainer._tasks("relay", 0.0, 1.0)[0]), collect(task)
    np.testing.assert_array_equal(loose.actions, sharp.actions)      # the same rollout ...
    assert sharp.terms["rfc"].mean() < loose.terms["rfc"].mean()     # ... charged more
    np.testing.assert_array_equal(sharp.terms["pos"], loose.terms["pos"])
    record = controller_record(trainer.state_dict())
    assert record["env"]["weights"] == asdict(RewardWeights())
    assert record["info"]["train_reward"] == {"w_rfc": 0.2, "k_rfc": 12.0}


def test_a_stage_with_no_policy_step_trains_the_value_function_alone(tmp_path):
    """``lr=0`` (a warm-up after ``--init``): the actor's weights stay bit-identical while the
    value function's move and its loss falls."""
    trainer = Trainer(_short_config(tmp_path, stages="root:2048:lr=0"))
    actor = {k: v.clone() for k, v in trainer.net.actor.state_dict().items()}
    critic = {k: v.clone() for k, v in trainer.net.critic.state_dict().items()}
    trainer.run()
    assert trainer.samples == 2048
    for k, v in trainer.net.actor.state_dict().items():
        torch.testing.assert_close(v, actor[k], rtol=0, atol=0)
    assert any(not torch.equal(v, critic[k]) for k, v in trainer.net.critic.state_dict().items())
    rows = [json.loads(line) for line in open(tmp_path / "progress.jsonl")]
    assert [r["policy_lr"] for r in rows] == [0.0] * 4
    assert rows[-1]["v_loss"] < rows[0]["v_loss"], [r["v_loss"] for r in rows]


def test_shipped_checkpoint_round_trip_and_evaluation(tmp_path):
    trainer = Trainer(_short_config(tmp_path, stages="foot:1e6", hidden=[32, 32]))
    trainer.run(max_iterations=1)
    out = export_controller(trainer.ckpt_path, tmp_path / "controller.pt")
    ctrl = Controller.load(out)
    assert ctrl.rfc == "foot" and ctrl.net.act_dim == 255
    assert ctrl.info["samples"] == 512 and ctrl.info["split"]
    x = np.random.default_rng(0).normal(size=(3, OBS_DIM))
    np.testing.assert_allclose(ctrl.act(x), Controller.load(trainer.ckpt_path).act(x), rtol=1e-6)
    lib, _ = MotionLibrary.load(WALK)
    result = evaluate_clip(ctrl, lib["humanoid3d_walk"])
    assert result.frames == 38 and np.isfinite(result.mpjpe) and result.mpjpe > 0
    assert result.success == (result.resets == 0)
    s = summarize([result])
    assert s["clips"] == 1 and s["mpjpe"] == pytest.approx(result.mpjpe)
    warm = Trainer(_short_config(tmp_path / "warm", stages="foot:1e6", hidden=[32, 32]), init=out)
    torch.testing.assert_close(warm.net.actor(torch.ones(2, OBS_DIM)), ctrl.net.actor(torch.ones(2, OBS_DIM)))
    np.testing.assert_array_equal(warm.norm.mean, ctrl.norm.mean)
    assert ctrl.info["lineage"] == [] and ctrl.info["samples_total"] == 512
    warm.run(max_iterations=1)                # the warm run's export counts both runs' samples
    second = Controller.load(export_controller(warm.ckpt_path, tmp_path / "second.pt"))
    assert [r["samples"] for r in second.info["lineage"]] == [512]
    assert second.info["lineage"][0]["source"] == str(out)
    assert second.info["samples_total"] == 1024
    assert second.info["hours_total"] == pytest.approx(ctrl.info["hours"] + second.info["hours"])
    given = [{"source": "older run", "samples": 100, "hours": 0.5}]
    third = Controller.load(export_controller(warm.ckpt_path, tmp_path / "third.pt", lineage=given))
    assert third.info["lineage"] == given and third.info["samples_total"] == 612
    bad = tmp_path / "bad.pt"
    bad.write_text("not a checkpoint")
    with pytest.raises(CheckpointError, match="bad.pt"):
        Controller.load(bad)


def test_training_on_cleaned_references_records_it_and_its_workers_use_them(tmp_path):
    from controller.train.experience import _library_clips
    trainer = Trainer(_short_config(tmp_path, stages="foot:1e6", hidden=[32, 32], clean_contacts=True))
    assert trainer.spec.clean_contacts
    clips = _library_clips(trainer.spec)       # what a sampling worker trains on
    assert all("self_contact" in c.meta and "hinge_speed" in c.meta for c in clips)
    trainer.run(max_iterations=1)
    ctrl = Controller.load(export_controller(trainer.ckpt_path, tmp_path / "controller.pt"))
    assert ctrl.info["clean_contacts"] is True
    # a state from before the option trained on the references as imported
    old = {k: v for k, v in asdict(TrainConfig()).items() if k != "clean_contacts"}
    assert TrainConfig.from_dict(old, source="run.pt").clean_contacts is False
