"""Lockstep rollouts (``controller.rollouts.rollouts``: one policy call and one batched step
per frame for several clips) against the one-by-one reference, and a bad clip failing in
its place while the others play."""
from __future__ import annotations

import numpy as np
import pytest

from bodies import Design
from controller.checkpoint import Controller
from controller.motion.clip import Clip
from controller.rollouts import evaluate_clips, rollout_reference, rollouts, summarize
from controller.motion.library import MotionLibrary, builtin_motion_files

CLIPS = ("humanoid3d_walk", "humanoid3d_run", "humanoid3d_roll", "humanoid3d_jump")


@pytest.fixture(scope="module")
def clips():
    paths = [p for p in builtin_motion_files() if p.stem in CLIPS]
    lib, _ = MotionLibrary.load(paths, mirrored=False)
    return [lib[n] for n in CLIPS]


def test_lockstep_rollouts_equal_one_clip_at_a_time(clips):
    """The shipped controller on four clips of different lengths (the roll fails and is
    reset, the others run to their ends) and a taller body: the same joint paths, rewards and
    resets as playing each clip alone with ``env.step`` (to float32 rounding: a batched policy
    call is not bitwise a single one)."""
    ctrl = Controller.load()
    tall = Design.default().with_values({"height": 1.1})
    for design in (None, tall):
        got = rollouts(ctrl, clips, design=design)
        for clip, r in zip(clips, got):
            want = rollout_reference(ctrl, clip, design=design)
            assert r.pred.shape == (clip.n_frames, 24, 3) and r.resets == want.resets, clip.name
            np.testing.assert_allclose(r.pred, want.pred, atol=1e-4)
            np.testing.assert_allclose(r.rewards, want.rewards, atol=1e-4)
            np.testing.assert_allclose(r.residual, want.residual, atol=1e-4)
    assert any(r.resets for r in got) and not all(r.resets for r in got)
    assert len({c.n_frames for c in clips}) == len(clips)


def test_a_clip_that_cannot_play_fails_in_its_place(clips):
    ctrl = Controller.load()
    one_frame = Clip(name="pose", category="pose", fps=clips[0].fps, root_pos=clips[0].root_pos[:1],
                     rot=clips[0].rot[:1], source=clips[0].source)
    got = rollouts(ctrl, [clips[0], one_frame, clips[1]])
    assert isinstance(got[1], ValueError) and "2 frames" in str(got[1])
    assert got[0].pred.shape[0] == clips[0].n_frames and got[2].pred.shape[0] == clips[1].n_frames
    rows = evaluate_clips(ctrl, [clips[0], one_frame])
    assert rows[1].error and not rows[1].success and rows[0].error == "" and np.isfinite(rows[0].mpjpe)


def test_residual_figures_and_the_largest_distance_rule(clips):
    """The shipped controller (rfc relay) on the walk and the run: the residual force it puts
    on the body is at most the action's summed magnitudes (the force is 3 of the 6 numbers,
    and nothing while no foot touches), on a fraction of the steps; the largest-distance rule
    passes no clip the mean rule fails; the summary adds both and a row per category."""
    ctrl = Controller.load()
    rows = evaluate_clips(ctrl, clips[:2])
    for r in rows:
        assert 0.0 < r.residual_bw <= r.residual_action_bw and 0.0 < r.residual_steps <= 1.0
        assert r.success_max <= r.success
    played = rollouts(ctrl, clips[:1])[0]
    assert rows[0].residual_bw == pytest.approx(played.force.mean())
    assert rows[0].residual_steps == pytest.approx((played.force > 0).mean())
    s = summarize(rows)
    assert s["success_rate_max"] <= s["success_rate"]
    assert s["residual_bw"] == pytest.approx(np.mean([r.residual_bw for r in rows]))
    assert sorted(s["per_category"]) == ["run", "walk"]
    assert s["per_category"]["walk"]["residual_bw"] == pytest.approx(rows[0].residual_bw)


def test_any_controller_plays_without_residual_forces(clips):
    """``rfc="none"`` drops the shipped controller's six residual numbers: no force at all,
    the same start, another motion; a layout that does not fit (foot: 140 numbers) is refused."""
    ctrl = Controller.load()
    bare, helped = rollouts(ctrl, clips[:1], rfc="none")[0], rollouts(ctrl, clips[:1])[0]
    assert bare.force.max() == 0.0 and bare.residual.max() == 0.0 and helped.force.max() > 0.0
    np.testing.assert_array_equal(bare.pred[0], helped.pred[0])
    assert np.abs(bare.pred[1:] - helped.pred[1:]).max() > 1e-3
    row = evaluate_clips(ctrl, clips[:1], rfc="none")[0]
    assert row.error == "" and row.residual_bw == row.residual_action_bw == row.residual_steps == 0.0
    assert "needs 255" in str(rollouts(ctrl, clips[:1], rfc="foot")[0])


def test_a_pair_scores_the_same_alone_and_in_a_batch(clips):
    """``Controller.act`` and ``vec_env.step_all`` give each row what it gets alone, so a
    design-clip pair's result is bitwise the same whatever the evaluator batched it with
    (the number of workers and a resume change the batches, not the numbers)."""
    from controller.sim.features import OBS_DIM
    from evo_design.evaluator import evaluate_pairs
    ctrl = Controller.load()
    x = np.random.default_rng(0).normal(size=(20, OBS_DIM))
    alone = np.stack([ctrl.act(row) for row in x])
    for n in (1, 2, 7, 8, 9, 20):
        np.testing.assert_array_equal(ctrl.act(x[:n]), alone[:n])
    perm = np.random.default_rng(1).permutation(20)       # any place, any companions
    np.testing.assert_array_equal(ctrl.act(x[perm]), alone[perm])
    import torch
    with torch.no_grad():               # the block products are the network's function
        plain = ctrl.net.actor(torch.as_tensor(ctrl.norm.normalize(x), dtype=torch.float32))
    np.testing.assert_allclose(alone, plain.numpy(), rtol=0, atol=1e-5)
    designs = [Design.default().with_values({"height": h, "weight": w})
               for h, w in ((1.0, 1.0), (0.9, 1.2), (1.1, 0.8))]
    pairs = [(str(k), d, c) for k, d in enumerate(designs) for c in clips[:2]]
    together = evaluate_pairs(ctrl, pairs)
    for pair, got in zip(pairs, together):
        (want,) = evaluate_pairs(ctrl, [pair])
        g, w = got.row(), want.row()
        g.pop("seconds"), w.pop("seconds")
        assert g == w, pair[0]
    assert len({r.ret for r in together}) == len(together)


BEFORE_FAST_BUILD = {  # the tree at f1836ba: SciPy hulls as STL, two compiles, one-row products
    "humanoid3d_walk": {"ret": 31.535512408961708, "mpjpe": 20.492038038792487},
    "humanoid3d_run": {"ret": 8.858702520360872, "mpjpe": 45.6091227799621},
}


def test_the_base_body_scores_as_before_the_fast_build(clips):
    """The fast build (MuJoCo's hulls of the segments' points, one compile, excludes written
    into slots) and the 8-row policy products round differently from the code before them
    (masses and inertias to ~1e-16, actions to ~1e-7): the base body's scores on the walk
    and the run move by less than 1e-6 of their value (measured: 6e-9 and 7e-9 on the return)."""
    from evo_design.evaluator import evaluate_pair
    ctrl = Controller.load()
    for clip in clips[:2]:
        r = evaluate_pair(ctrl, Design.default(), clip)
        want = BEFORE_FAST_BUILD[clip.name]
        assert r.success
        assert r.ret == pytest.approx(want["ret"], rel=1e-6)
        assert r.mpjpe == pytest.approx(want["mpjpe"], rel=1e-6)
