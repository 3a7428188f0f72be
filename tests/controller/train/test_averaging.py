"""Checkpoint averaging: the normaliser refold is exact, the mean of equal actors is that
actor, the mean of two is the midpoint of their parameters, mismatched members are refused."""
import numpy as np
import pytest
import torch

from controller.train.averaging import average_controllers, refold_actor
from controller.checkpoint import Controller
from controller.sim.env import EnvConfig
from controller.policy import ActorCritic, NetConfig, ObsNormalizer

OBS, ACT = 12, 5


def _ctrl(seed: int, *, hidden=(16, 8), rfc="foot", samples=100) -> Controller:
    torch.manual_seed(seed)
    net = ActorCritic(OBS, ACT, NetConfig(hidden=list(hidden)))
    with torch.no_grad():                 # a trained-looking output layer, not the 0.01 init
        net.actor[-1].weight.normal_(0.0, 0.3)
    rng = np.random.default_rng(seed)
    norm = ObsNormalizer(OBS)
    norm.update(rng.normal(rng.normal(size=OBS), rng.uniform(0.5, 2.0, OBS), size=(500, OBS)))
    return Controller(net=net, norm=norm, env=EnvConfig(rfc=rfc),
                      info={"samples": samples, "samples_total": samples, "hours_total": samples / 1e3})


def _obs(*ctrls: Controller, n: int = 32) -> np.ndarray:
    """Observations inside the +-5 std clip of every given normaliser (where a refold is exact)."""
    rng = np.random.default_rng(7)
    c = ctrls[0]
    x = c.norm.mean + np.sqrt(c.norm.var) * rng.uniform(-1.5, 1.5, size=(50 * n, OBS))
    inside = np.all([np.abs((x - k.norm.mean) / np.sqrt(k.norm.var)).max(axis=1) < 4.5 for k in ctrls], axis=0)
    assert inside.sum() >= n
    return x[inside][:n]


def test_refold_gives_the_same_actions_under_other_statistics():
    a, b = _ctrl(0), _ctrl(1)
    sd = refold_actor(a, b.norm)
    net = ActorCritic(OBS, ACT, a.net.config)
    net.actor.load_state_dict({k: v.float() for k, v in sd.items()})
    moved = Controller(net=net, norm=b.norm, env=a.env, info={})
    x = _obs(a, b)
    np.testing.assert_allclose(moved.act(x), a.act(x), atol=1e-5)
    assert np.abs(b.act(x) - a.act(x)).max() > 1e-2     # the two members do differ


def test_mean_of_one_actor_twice_is_that_actor():
    a = _ctrl(0)
    avg = average_controllers([a, a], sources=["a", "a"])
    x = _obs(a)
    np.testing.assert_allclose(avg.act(x), a.act(x), atol=1e-6)
    assert avg.info["averaged_from"][0]["source"] == "a"


def test_mean_of_two_is_the_midpoint_in_the_last_members_statistics():
    a, b = _ctrl(0, samples=100), _ctrl(1, samples=300)
    avg = average_controllers([a, b], sources=["a", "b"])
    fa, fb = refold_actor(a, b.norm), refold_actor(b, b.norm)
    for k, v in avg.net.actor.state_dict().items():
        torch.testing.assert_close(v, ((fa[k] + fb[k]) / 2).float())
    np.testing.assert_array_equal(avg.norm.mean, b.norm.mean)
    assert avg.info["samples_total"] == 300                        # the largest member's record
    given = average_controllers([a, b], sources=["a", "b"], samples_total=350, hours_total=0.4)
    assert given.info["samples_total"] == 350 and given.info["hours_total"] == 0.4


def test_a_run_started_from_an_average_carries_its_whole_cost():
    """A warm start from a mean records the members' cost together (350), not the last
    member's own lineage; totals over the new run then add its samples."""
    from controller.checkpoint import lineage_info, lineage_of
    a, b = _ctrl(0, samples=100), _ctrl(1, samples=300)
    b.info["lineage"] = [{"source": "b's start", "samples": 50, "hours": 0.05}]
    avg = average_controllers([a, b], sources=["a", "b"], samples_total=350, hours_total=0.4)
    lineage = lineage_of(avg, "avg.pt")
    assert lineage == [{"source": "avg.pt (mean of 2 checkpoints)", "samples": 350, "hours": 0.4}]
    assert lineage_info(lineage, 20, 0.01)["samples_total"] == 370
    assert [r["samples"] for r in lineage_of(b, "b.pt")] == [50, 300]   # one checkpoint: as before


def test_members_of_other_networks_or_modes_are_refused():
    with pytest.raises(ValueError, match="a: network"):
        average_controllers([_ctrl(0), _ctrl(1, hidden=(16, 16))], sources=["a", "b"])
    with pytest.raises(ValueError, match="a: environment config"):
        average_controllers([_ctrl(0), _ctrl(1, rfc="all")], sources=["a", "b"])
    with pytest.raises(ValueError, match="one source name per controller"):
        average_controllers([_ctrl(0)], sources=[])


def test_script_writes_a_loadable_average(tmp_path):
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "average_controllers", Path(__file__).resolve().parents[3] / "scripts" / "average_controllers.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    a, b = _ctrl(0), _ctrl(1, samples=300)
    a.save(tmp_path / "a.pt")
    b.save(tmp_path / "b.pt")
    out = tmp_path / "avg.pt"
    assert script.main([str(out), str(tmp_path / "a.pt"), str(tmp_path / "b.pt"), "--samples-total", "400"]) == 0
    got = Controller.load(out)
    want = average_controllers([a, b], sources=["a", "b"])
    x = _obs(a, b)
    np.testing.assert_allclose(got.act(x), want.act(x), atol=1e-6)
    assert got.info["samples_total"] == 400 and len(got.info["averaged_from"]) == 2
    (tmp_path / "bad.pt").write_text("not a checkpoint")
    assert script.main([str(tmp_path / "x.pt"), str(tmp_path / "a.pt"), str(tmp_path / "bad.pt")]) == 2
