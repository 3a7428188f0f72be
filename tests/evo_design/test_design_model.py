"""The amortised design model: the clip encoding, the mixture, its training (against a known
objective, and with the tiny real controller: resume is exact), the model file."""
import json

import numpy as np
import pytest
import torch

from bodies import Design
from bodies.errors import InputError


@pytest.fixture(scope="module")
def builtin():
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    return lib


def test_the_encoding_pools_the_whole_clip_and_ignores_mirroring(builtin):
    from controller.motion.clip import mirror
    from evo_design.amortised.encoding import FEATURES, clip_features, clips_features
    walk, flip = builtin["humanoid3d_walk"], builtin["humanoid3d_backflip"]
    fw, ff = clip_features(walk), clip_features(flip)
    assert fw.shape == ff.shape == (len(FEATURES),) and np.isfinite(fw).all()
    np.testing.assert_allclose(clip_features(mirror(flip)), ff, atol=1e-12)
    named = dict(zip(FEATURES, ff))
    assert named["upright_min"] < -0.9 < 0.9 < dict(zip(FEATURES, fw))["upright_min"]  # upside down
    assert named["airborne_fraction"] > 0.2 and dict(zip(FEATURES, fw))["airborne_fraction"] < 0.2
    assert named["longest_flight_s"] >= 0.3
    # the whole clip: its second half changes the vector
    from dataclasses import replace
    half = replace(flip, root_pos=flip.root_pos[:25], rot=flip.rot[:25])
    assert not np.allclose(clip_features(half), ff)
    np.testing.assert_allclose(clips_features([walk, flip]), (fw + ff) / 2)
    with pytest.raises(ValueError, match="no clips"):
        clips_features([])


def _spec(**kw):
    from evo_design.amortised.model import ModelSpec
    base = dict(n_features=3, dimension=2, components=2, hidden=[16], sigma0=0.3,
                x0=[0.1, -0.2], feature_mean=[0.0] * 3, feature_std=[1.0] * 3)
    base.update(kw)
    return ModelSpec(**base)


def test_the_mixture_likelihood_is_the_mixture_of_its_gaussians():
    from evo_design.amortised.model import DesignModel
    m = DesignModel(_spec(components=3))
    f = torch.tensor([[0.5, -1.0, 2.0]])
    logw, mu, log_std = m(f)
    assert torch.allclose(torch.exp(logw), torch.full((1, 3), 1 / 3))   # uniform at the start
    assert torch.allclose(torch.exp(log_std), torch.full((1, 3, 2), 0.3))
    assert torch.allclose(mu.mean(1), torch.tensor([[0.1, -0.2]]), atol=0.1)  # near x0
    x = torch.tensor([[0.3, 0.0]])
    by_hand = torch.logsumexp(torch.stack([
        logw[0, k] + torch.distributions.Normal(mu[0, k], torch.exp(log_std[0, k])).log_prob(x[0]).sum()
        for k in range(3)]), 0)
    assert torch.allclose(m.log_prob(f, x)[0], by_hand, atol=1e-5)
    pts, comps = m.sample(f[0].numpy(), 5, seed=3, means_first=True)
    assert pts.shape == (5, 2) and set(comps[:3].tolist()) == {0, 1, 2}
    np.testing.assert_allclose(pts[:3], mu[0, comps[:3]].detach().numpy(), atol=1e-6)
    again, _ = m.sample(f[0].numpy(), 5, seed=3, means_first=True)
    np.testing.assert_array_equal(pts, again)                        # seeded


def test_the_model_file_round_trips_and_a_bad_one_names_itself(tmp_path):
    from evo_design.amortised.model import DesignModel, load_model
    m = DesignModel(_spec())
    m.save(tmp_path / "m.pt", info={"trained_on": ["a"]})
    back, info = load_model(tmp_path / "m.pt")
    assert info == {"trained_on": ["a"]}
    f = np.array([0.2, 0.1, -0.3])
    np.testing.assert_array_equal(back.sample(f, 4, seed=1)[0], m.sample(f, 4, seed=1)[0])
    with pytest.raises(InputError, match="no design model there"):
        load_model(tmp_path / "none.pt")
    (tmp_path / "junk.pt").write_text("not a model")
    with pytest.raises(InputError, match="junk.pt: not a design model"):
        load_model(tmp_path / "junk.pt")


class _KnownObjective:
    """An evaluator whose return is known: highest where the body's height scale is the
    clip's own target (walk 0.85, run 1.0), so the model must learn to tell the clips apart."""

    TARGET = {"humanoid3d_walk": 0.85, "humanoid3d_run": 1.0}

    def __init__(self):
        self.pairs = 0

    def evaluate(self, designs, clips, on_result=None):
        from evo_design.evaluator import PairResult, design_key
        out = []
        for d in designs:
            row = []
            for c in clips:
                self.pairs += 1
                ret = 10.0 * np.exp(-((d.height - self.TARGET[c.name]) / 0.05) ** 2)
                row.append(PairResult(design=design_key(d), clip=c.name, category=c.category,
                                      frames=c.n_frames, steps=c.n_frames - 1, success=ret > 5,
                                      mpjpe=1.0, mpjpe_g=1.0, accel=1.0, resets=0,
                                      first_failure=-1, ret=ret, episode_return=ret))
            out.append(row)
        return out


def test_training_learns_a_body_per_clip_against_a_known_objective(builtin, tmp_path):
    from bodies import FIELDS
    from evo_design.amortised.train import DesignModelConfig, ModelTrainer
    clips = [builtin["humanoid3d_walk"], builtin["humanoid3d_run"]]
    config = DesignModelConfig(updates=60, clips_per_update=2, designs_per_clip=8, epochs=10,
                               lr=3e-3, components=2, hidden=[32], sigma0=0.3, seed=0,
                               preset="free")          # no constraints: no body measured
    trainer = ModelTrainer(clips, evaluator=_KnownObjective(), config=config, out=tmp_path,
                           log=lambda s: None)
    trainer.run()
    space = config.space()
    heights = {}
    for i, c in enumerate(clips):
        w, mu, _ = trainer.model.mixture(trainer.features[i])
        heights[c.name] = space.design(mu[int(np.argmax(w))]).height
    assert abs(heights["humanoid3d_walk"] - 0.85) < 0.05, heights
    assert abs(heights["humanoid3d_run"] - 1.0) < 0.05, heights
    rows = [json.loads(l) for l in (tmp_path / "progress.jsonl").read_text().splitlines()]
    assert len(rows) == 60 and rows[-1]["success"] > rows[0]["success"]
    assert {f.key for f in FIELDS} >= set(Design.default().as_flat())


def test_training_with_the_controller_resumes_exactly(tiny_controller, builtin, tmp_path):
    """Three updates straight, against two, a stop, and one more after a resume: the same
    model; the resumed run simulates no pair twice (the evaluator's store)."""
    from evo_design.amortised.train import DesignModelConfig, ModelTrainer
    from evo_design.evaluator import Evaluator, EvaluatorConfig, ResultStore
    clips = [builtin["humanoid3d_walk"], builtin["humanoid3d_run"]]
    config = DesignModelConfig(updates=3, clips_per_update=2, designs_per_clip=3, epochs=3,
                               components=2, hidden=[16], seed=1)

    def trainer(out, resume=False):
        ev = Evaluator(EvaluatorConfig(checkpoint=str(tiny_controller), jobs=1),
                       store=ResultStore(out / "evaluations.jsonl"))
        return ModelTrainer(clips, evaluator=ev, config=config, out=out, resume=resume,
                            log=lambda s: None), ev

    straight, _ = trainer(tmp_path / "a")
    straight.run()
    part, _ = trainer(tmp_path / "b")
    part.run(max_updates=2)
    stored = len((tmp_path / "b" / "evaluations.jsonl").read_text().splitlines())
    assert stored == 2 + 2 * 2 * 3                       # the base body on both, two updates
    resumed, ev = trainer(tmp_path / "b", resume=True)
    assert resumed.update == 2 and ev.evaluations == 0   # the base body's pairs from the store
    resumed.run()
    assert resumed.update == 3 and ev.evaluations == 2 * 3
    for k, v in straight.model.state_dict().items():
        torch.testing.assert_close(resumed.model.state_dict()[k], v, rtol=0, atol=0)
    from evo_design.amortised.model import load_model
    model, info = load_model(tmp_path / "b" / "model.pt")
    assert info["updates"] == 3 and info["trained_on"] == ["humanoid3d_walk", "humanoid3d_run"]
    assert info["pairs"] == 3 * 2 * 3
    walk, run_ = (c.n_frames - 1 for c in clips)                      # every pair simulated once
    assert info["steps"] == (walk + run_) * (1 + 3 * 3)
    with pytest.raises(Exception, match="other settings"):
        ModelTrainer(clips, evaluator=ev, config=DesignModelConfig(updates=4, seed=1),
                     out=tmp_path / "b", resume=True, log=lambda s: None)


def test_design_for_scores_the_models_designs_and_writes_a_search_like_folder(tiny_controller, builtin, tmp_path):
    import csv
    from cli_runner import run
    from evo_design.amortised.train import DesignModelConfig, ModelTrainer
    from evo_design.evaluator import Evaluator, EvaluatorConfig
    clips = [builtin["humanoid3d_walk"], builtin["humanoid3d_run"]]
    with Evaluator(EvaluatorConfig(checkpoint=str(tiny_controller), jobs=1)) as ev:
        ModelTrainer(clips, evaluator=ev, config=DesignModelConfig(
            updates=1, clips_per_update=2, designs_per_clip=2, epochs=2, components=3,
            hidden=[16], sigma0=0.4), out=tmp_path / "model", log=lambda s: None).run()
    common = ["design-for", "--clip", "humanoid3d_walk", "--model", str(tmp_path / "model" / "model.pt"),
              "--checkpoint", str(tiny_controller), "--jobs", "1", "--test-clips", "0"]
    out = tmp_path / "walk"
    run(*common, "--samples", "5", "--out", str(out))
    with open(out / "designs.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5 and [r["component"] for r in rows[:3]] != ["", "", ""]
    assert len({r["component"] for r in rows[:3]}) == 3            # the three means first
    result = json.loads((out / "result.json").read_text())
    best = max(rows, key=lambda r: float(r["objective"]))
    assert result["design_for"]["samples"] == 5 and result["design_for"]["best_index"] == int(best["index"])
    found = Design.load(out / "best_design.json")
    for k, v in found.as_flat().items():
        assert float(best[k]) == pytest.approx(v, rel=1e-5, abs=1e-6)
    assert result["bodies"]["best"]["outside_preset"] == ""        # a human-preset body
    assert (out / "humanoid.xml").exists() and result["base"]["target"]["clips"] == 1
    assert result["design_for"]["targets_trained_on"] == ["humanoid3d_walk"]   # not zero-shot
    _check_zero_shot_reads(out, rows, result, tmp_path)
    # --fix and --constrain hold in every design
    run(*common, "--samples", "4", "--out", str(tmp_path / "fixed"), "--fix", "beta.gender=1",
        "--constrain", "height_m=1.65:1.7")
    with open(tmp_path / "fixed" / "designs.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert all(float(r["beta.gender"]) == 1.0 for r in rows)
    assert all(1.65 - 1e-4 <= float(r["height_m"]) <= 1.7 + 1e-4 for r in rows if not r["error"])
    bad = run(*common, "--model", str(tmp_path / "nothing.pt"), "--out", str(tmp_path / "x"),
              check=False)
    assert bad.returncode == 2 and "nothing.pt: no design model there" in bad.stderr


def _zero_shot_script():
    import importlib.util
    import sys
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "zero_shot", Path(__file__).resolve().parents[2] / "scripts" / "zero_shot.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _check_zero_shot_reads(out, rows, result, tmp_path):
    """scripts/zero_shot.py and the folder reader on a real design-for folder: the figures are
    the folder's own, a clip the model trained on is left out of the bars, and an unseen one
    (the same folder with the record edited) counts."""
    import shutil
    from evo_design.amortised.folders import design_cost, read_design_for
    a = read_design_for(out)
    cost = design_cost(out, "humanoid3d_walk")
    ran = [r for r in rows if not r["error"]]
    assert a.clip == "humanoid3d_walk" and a.samples == 5 and a.ran == len(ran) and a.seen is True
    assert a.steps == len(ran) * cost and cost > 0
    ok = [i for i, r in enumerate(ran) if float(r["success_rate"]) >= 1.0]
    assert a.succeeding == len(ok)
    assert a.first_success_steps == (None if not ok else (ok[0] + 1) * cost)
    assert a.success == result["best"]["target"]["success_rate"]
    assert a.base_mpjpe == pytest.approx(result["base"]["target"]["mpjpe"])
    zs = _zero_shot_script()
    assert zs.bars([a])["unseen"] == 0 and zs.bars([a])["turned_fraction"] is None
    unseen = tmp_path / "unseen"
    shutil.copytree(out, unseen)
    doc = json.loads((unseen / "result.json").read_text())
    doc["design_for"]["targets_trained_on"] = []
    doc["base"]["target"]["success_rate"] = 0.0              # as if the base body failed it
    (unseen / "result.json").write_text(json.dumps(doc))
    f = zs.bars([read_design_for(unseen)])
    assert f["unseen"] == 1 and f["base_failed"] == 1
    assert f["turned"] == int(a.success >= 1.0) and f["turned_fraction"] == float(a.success >= 1.0)
    assert zs.main([str(out), str(unseen)]) == 2             # one clip twice: refused
    assert zs.main([str(tmp_path / "nowhere")]) == 2


def test_the_shipped_design_model_is_for_the_shipped_controller(builtin):
    """data/design_model/model.pt: judged by the controller that ships (its SHA-256), on this
    code's clip features, in the human preset, trained on training-split clips only, and its
    answer depends on the clip (the most probable bodies of the built-in clips span more than
    10 cm of height)."""
    import torch
    from bodies.measures import measure
    from controller.checkpoint import SHIPPED
    from evo_design.amortised.encoding import FEATURES, clip_features
    from evo_design.amortised.model import load_model
    from evo_design.cli.design_for_cmd import DEFAULT_MODEL, model_space
    from evo_design.search.common import checkpoint_digest
    model, info = load_model(DEFAULT_MODEL)
    assert info["checkpoint_sha256"] == checkpoint_digest(SHIPPED), \
        "the controller changed: retrain the design model against it (scripts/train_design_model.py)"
    assert info["features"] == list(FEATURES) and model.spec.n_features == len(FEATURES)
    assert model.spec.space["preset"] == "human" and info["updates"] >= 100
    split = torch.load(SHIPPED, map_location="cpu", weights_only=True)["info"]["split"]
    assert len(info["trained_on"]) >= 200
    assert not [n for n in info["trained_on"] if split.get(n, "train") != "train"]
    _, space, index = model_space(model, fix=[], constrain=[])
    heights = []
    for name in builtin.names():
        if name.endswith("_mirror"):
            continue
        weights, means, _ = model.mixture(clip_features(builtin[name]))
        design, why = space.resolve(means[int(np.argmax(weights))][index])
        assert not why
        heights.append(measure(design).height_m)
    assert max(heights) - min(heights) > 0.10
