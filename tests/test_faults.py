"""Faults and bad input across the pipeline, with the tiny real controller.

* edge cases: designs past their bounds and NaN through the CSV and ``--set``, empty files,
  a one-frame clip, a clip longer than the environment's window, a category with no clips;
* ``evo-design search`` and controller training killed with SIGKILL at random (seeded)
  moments and resumed: no finished evaluation (or iteration) lost or repeated, and the result
  equals an uninterrupted run's;
* worker processes that die mid-evaluation: retried, or scored as failed, and the search ends;
* the same seed on the same machine gives the same search.
"""
from __future__ import annotations

import contextlib
import io
import json
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bodies import FIELDS, Design, build_humanoid, read_designs_csv
from controller.motion.source import MotionFormatError, NotMotionFile
from fault_hooks import ExitInWorker, loky_workers

ROOT = Path(__file__).resolve().parents[1]
WALK_STEPS = 37                       # the built-in walk: 38 frames
POPSIZE, GENERATIONS, SEED = 4, 3, 5
BUDGET = WALK_STEPS * (1 + POPSIZE * GENERATIONS)    # the base design and three generations
EVALUATIONS = 1 + POPSIZE * GENERATIONS


@pytest.fixture(scope="module")
def walk():
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    return lib["humanoid3d_walk"]


def _evaluator(ckpt, *, jobs=1, store=None, **options):
    from evo_design.evaluator import Evaluator, EvaluatorConfig
    return Evaluator(EvaluatorConfig(checkpoint=str(ckpt), jobs=jobs, **options), store=store)


def _pairs(path: Path) -> list[dict]:
    """The finished pairs of a result store (a last line cut short by a kill left out), each
    without its wall-clock."""
    rows = []
    for line in path.read_bytes().splitlines(keepends=True):
        if line.endswith(b"\n"):
            row = json.loads(line)
            row.pop("seconds")
            rows.append(row)
    return rows


def _cli(*args: str) -> tuple[int, str]:
    """``evo-design ARGS`` in this process: (exit status, stderr)."""
    from evo_design.cli import main
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(list(args))
    return code, err.getvalue()


# ---- bad input --------------------------------------------------------------------------------
def test_csv_designs_at_past_and_off_their_bounds(tmp_path):
    """One row per field at its low and high bound (correct designs), then just past each
    bound, NaN and infinities (clear errors naming file, line and field)."""
    path = tmp_path / "bounds.csv"
    header = ",".join(f.key for f in FIELDS)
    rows, expect = [], []
    for f in FIELDS[::7]:                      # every group, a few fields each
        step = 1e-9 * (f.high - f.low)
        for value, ok in ((f.low, True), (f.high, True), (f.low - step, False),
                          (f.high + step, False), (float("nan"), False), (float("inf"), False),
                          (float("-inf"), False)):
            rows.append(",".join(repr(value) if g.key == f.key else "" for g in FIELDS))
            expect.append((f.key, value, ok))
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    got = list(read_designs_csv(path))
    assert len(got) == len(expect)
    for row, (key, value, ok) in zip(got, expect):
        if ok:
            assert row.error is None and row.design[key] == value
        else:
            assert row.design is None
            assert row.error.startswith(f"{path}, line {row.line}: design field {key!r}")
            assert "outside its bounds" in row.error


@pytest.mark.parametrize("setting", ["height=nan", "weight=inf", "gear.all=-inf",
                                     "friction.L_Knee=-1e-12", "size.all=2.0000001"])
def test_body_set_rejects_nan_infinite_and_just_past(tmp_path, setting):
    code, err = _cli("body", "--out", str(tmp_path / "x"), "--set", setting)
    assert code == 2 and "outside its bounds" in err and setting.split("=")[0].split(".")[0] in err
    assert not (tmp_path / "x" / "humanoid.xml").exists()


def test_empty_files_give_clear_errors(tmp_path, tiny_controller):
    from controller.checkpoint import Controller, CheckpointError
    from controller.motion.importing import import_clip
    from evo_design.search.cma import CmaConfig, _load
    from evo_design.search.common import SearchStateError
    from evo_design.evaluator import ResultStore
    for name in ("humanoid3d_walk.txt", "walk.json", "walk.bvh", "walk.amc", "walk.npz"):
        path = tmp_path / name
        path.write_bytes(b"")
        with pytest.raises((MotionFormatError, NotMotionFile), match=str(path)):
            import_clip(path)
    (tmp_path / "ctrl.pt").write_bytes(b"")
    with pytest.raises(CheckpointError, match="ctrl.pt: not a readable checkpoint"):
        Controller.load(tmp_path / "ctrl.pt")
    (tmp_path / "state.pkl").write_bytes(b"")
    with pytest.raises(SearchStateError, match="state.pkl: not a readable search state"):
        _load(tmp_path / "state.pkl", config=CmaConfig(), clips=[], checkpoint="x")
    (tmp_path / "pairs.jsonl").write_bytes(b"")
    assert len(ResultStore(tmp_path / "pairs.jsonl")) == 0
    (tmp_path / "pairs.jsonl").write_text('[1, 2]\n{"design": "x"}\n')   # whole lines, not pairs
    with pytest.raises(ValueError, match="pairs.jsonl, line 1: not a pair result"):
        ResultStore(tmp_path / "pairs.jsonl")
    code, err = _cli("search", "--clips", str(tmp_path / "walk.bvh"), "--out", str(tmp_path / "s"),
                     "--checkpoint", str(tiny_controller), "--no-progress", "--test-clips", "0")
    assert code == 2 and "walk.bvh" in err


def test_evaluate_command_with_broken_csv_files(tiny_controller, tmp_path):
    """``evo-design evaluate``: a header that names no field is exit 2 naming the file; a row
    past csv's field limit is that row's error and the command goes on."""
    path = tmp_path / "designs.csv"
    args = ["evaluate", str(path), "--clips", "humanoid3d_walk", "--checkpoint", str(tiny_controller)]
    path.write_bytes(b"weight,hei\x00ght\n1,1\n")
    code, err = _cli(*args)
    assert code == 2 and f"{path}: unknown design column(s)" in err
    path.write_bytes(b"weight,height\n1," + b"9" * 200_000 + b"\n")
    code, err = _cli(*args)
    assert code == 0 and f"{path}, line 2: not a readable CSV row (field larger than" in err


def test_one_frame_clip_scores_as_failed_and_cannot_be_searched(tiny_controller, walk, tmp_path):
    from dataclasses import replace
    from evo_design.search.cma import cma_search
    pose = replace(walk, name="pose", root_pos=walk.root_pos[:1], rot=walk.rot[:1])
    with _evaluator(tiny_controller) as ev:
        (row,) = ev.evaluate([Design.default()], [pose])
        (r,) = row
        assert not r.success and r.steps == 0 and r.objective() == 0.0
        assert "clips need >= 2 frames" in r.error and "pose" in r.error
        with pytest.raises(ValueError, match=r"need >= 2 frames.*'pose'"):
            cma_search([walk, pose], evaluator=ev, state_path=tmp_path / "s.pkl")
        with pytest.raises(ValueError, match="at least one target clip"):
            cma_search([], evaluator=ev, state_path=tmp_path / "s.pkl")


def test_clip_longer_than_the_window_and_designs_at_the_corners(tiny_controller, walk):
    """A rollout plays the whole clip whatever the window the controller trained with; the
    all-low and all-high designs are scored (or failed with a reason), never raise."""
    from dataclasses import replace
    from controller.checkpoint import Controller
    from controller.rollouts import rollout
    from evo_design.evaluator import evaluate_pair
    controller = Controller.load(tiny_controller)
    short = replace(controller, env=replace(controller.env, window=10))
    assert walk.n_frames > short.env.window
    r = rollout(short, walk)
    assert r.pred.shape[0] == walk.n_frames and r.rewards.shape == (walk.n_frames - 1,)
    np.testing.assert_array_equal(r.rewards, rollout(controller, walk).rewards)
    from controller.sim.env import base_height
    small = Design.default().with_values({"height": 0.8})
    rel = rollout(controller, walk, design=small, relative_positions=True)
    k = base_height() / build_humanoid(small).height_m
    assert r.threshold_m == 0.5 and rel.threshold_m == pytest.approx(0.5 / k, rel=1e-12)
    n = len(FIELDS)
    for x in (-np.ones(n), np.ones(n)):
        result = evaluate_pair(controller, Design.from_normalized(x), walk)
        assert result.steps == WALK_STEPS
        assert np.isfinite(result.mpjpe) or result.error
        assert np.isfinite(result.objective())


def test_category_with_no_clips_is_a_clear_error(tiny_controller, tmp_path):
    base = ["search", "--out", str(tmp_path / "s"), "--checkpoint", str(tiny_controller),
            "--no-progress", "--test-clips", "0"]
    code, err = _cli(*base, "--category", "ballet")
    assert code == 2 and "no clips in category 'ballet'" in err and "walk" in err
    from controller.motion.clip import mirror
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    mirrored_only = tmp_path / "mirrored"              # the category exists, but ...
    mirrored_only.mkdir()
    mirror(lib["humanoid3d_walk"]).save(mirrored_only / "humanoid3d_walk_mirror.npz")
    code, err = _cli(*base, "--category", "walk", "--library", str(mirrored_only))
    assert code == 2 and "no target clips" in err                 # ... has no unmirrored clip


# ---- the reference search -------------------------------------------------------------------
def _config():
    """The command line's settings: the symmetric half and the human preset (its defaults)."""
    from evo_design.search.cma import CmaConfig
    return CmaConfig(budget=BUDGET, popsize=POPSIZE, seed=SEED, symmetric=True, preset="human")


@pytest.fixture(scope="module")
def reference(tiny_controller, walk, tmp_path_factory):
    """An uninterrupted search in this process, one worker: (result, its stored pairs)."""
    from evo_design.search.cma import cma_search
    from evo_design.evaluator import ResultStore
    out = tmp_path_factory.mktemp("reference")
    with _evaluator(tiny_controller, store=ResultStore(out / "pairs.jsonl")) as ev:
        result = cma_search([walk], evaluator=ev, config=_config(), state_path=out / "state.pkl")
    assert len(result.history) == EVALUATIONS and result.steps == BUDGET
    return result, _pairs(out / "pairs.jsonl")


def test_same_seed_same_machine_same_search(tiny_controller, walk, reference, tmp_path):
    """Run again: the same search, pair for pair; another seed searches elsewhere. (With two
    loky workers, whose results arrive in any order, the search is the same too: see the
    worker-kill test below.)"""
    from evo_design.search.cma import CmaConfig, cma_search
    from evo_design.evaluator import ResultStore
    whole, pairs = reference
    with _evaluator(tiny_controller, store=ResultStore(tmp_path / "pairs.jsonl")) as ev:
        again = cma_search([walk], evaluator=ev, config=_config(), state_path=tmp_path / "s.pkl")
    assert [e.x for e in again.history] == [e.x for e in whole.history]
    assert [e.objective for e in again.history] == [e.objective for e in whole.history]
    assert again.best == whole.best and again.best_objective == whole.best_objective
    assert _pairs(tmp_path / "pairs.jsonl") == pairs
    with _evaluator(tiny_controller) as ev:
        other = cma_search([walk], evaluator=ev, state_path=tmp_path / "o.pkl",
                           config=CmaConfig(budget=WALK_STEPS * (1 + POPSIZE), popsize=POPSIZE,
                                            seed=SEED + 1, symmetric=True, preset="human"))
    assert other.history[1].x != whole.history[1].x


class _Stop(Exception):
    pass


def test_resume_after_a_generation_proposes_what_an_uninterrupted_search_does(
        tiny_controller, walk, reference, tmp_path):
    """A search stopped right after a generation's save, while numpy's global generator moved
    on (anything in the process drawing from it: here the callback), resumes to the same
    designs. (Once it did not: the pickled strategy sampled from its own copy of the
    generator, ignoring the saved random state.)"""
    from evo_design.search.cma import cma_search
    from evo_design.evaluator import ResultStore
    whole, _ = reference

    def draw(_result):
        np.random.standard_normal(7)

    def stop(history):
        if history[-1].generation == 0:
            raise _Stop()

    store = ResultStore(tmp_path / "pairs.jsonl")
    with _evaluator(tiny_controller, store=store) as ev, pytest.raises(_Stop):
        cma_search([walk], evaluator=ev, config=_config(), state_path=tmp_path / "s.pkl",
                   on_result=draw, on_generation=stop)
    with _evaluator(tiny_controller, store=ResultStore(tmp_path / "pairs.jsonl")) as ev:
        resumed = cma_search([walk], evaluator=ev, config=_config(), state_path=tmp_path / "s.pkl",
                             resume=True, on_result=draw)
    assert ev.evaluations == EVALUATIONS - 1 - POPSIZE
    assert [e.x for e in resumed.history] == [e.x for e in whole.history]
    assert resumed.best == whole.best


# ---- SIGKILL and resume -------------------------------------------------------------------------
def _wait_for(predicate, proc: subprocess.Popen, timeout: float = 180.0) -> bool:
    """Poll until ``predicate()`` (True) or the process ends (False)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.02)
    raise AssertionError(f"nothing happened in {timeout} s")


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _kill(proc: subprocess.Popen) -> bool:
    """SIGKILL the child (by its own pid); False if it had already finished."""
    if proc.poll() is not None:
        return False
    proc.kill()
    proc.wait(timeout=60)
    return True


def test_search_killed_at_random_moments_resumes_to_the_uninterrupted_result(
        tiny_controller, reference, tmp_path):
    whole, pairs = reference
    out = tmp_path / "search"
    store = out / "evaluations.jsonl"
    args = [sys.executable, "-m", "evo_design.cli", "search", "--clip", "humanoid3d_walk",
            "--budget", str(BUDGET), "--popsize", str(POPSIZE), "--seed", str(SEED),
            "--out", str(out), "--checkpoint", str(tiny_controller), "--jobs", "1",
            "--test-clips", "0", "--no-progress", "--parsimony-steps", "0"]
    rng = random.Random(20240607)
    # kill once the store holds n finished pairs, plus a random delay: mid-evaluation, between
    # generations, while the state is saved, and (the last) while the results are written
    triggers = sorted(rng.sample(range(1, EVALUATIONS), 2)) + [EVALUATIONS]
    kills = 0
    for k, n in enumerate(triggers):
        proc = subprocess.Popen(args + (["--resume"] if k else []), stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, cwd=ROOT)
        try:
            if _wait_for(lambda: _lines(store) >= n, proc):
                time.sleep(rng.uniform(0.0, 0.6))
            kills += _kill(proc)
        finally:
            _kill(proc)
        done = _pairs(store)
        assert len({(p["design"], p["clip"]) for p in done}) == len(done)   # none repeated
        for i, (got, want) in enumerate(zip(done, pairs)):                 # none lost or changed
            diff = {k: (got[k], want[k]) for k in want if got[k] != want[k] and k != "design"}
            assert got == want, (f"kill {k}, pair {i}: " + ("another design; " if got["design"] != want["design"] else "") + str(diff))
        assert len(done) <= len(pairs)
    assert kills >= 2
    final = subprocess.run(args + ["--resume"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert final.returncode == 0, final.stderr
    assert _pairs(store) == pairs                       # every evaluation exactly once
    summary = json.loads(final.stdout.strip().splitlines()[-1])
    assert summary["evaluations"] == EVALUATIONS and summary["steps"] == BUDGET
    result = json.loads((out / "result.json").read_text())
    assert result["search"]["best_objective"] == whole.best_objective
    assert Design.load(out / "best_design.json") == whole.best
    import csv
    with open(out / "history.csv") as fh:
        history = list(csv.DictReader(fh))
    assert [float(h["objective"]) for h in history] == pytest.approx(
        [e.objective for e in whole.history], rel=1e-5)


def _train_args(out: Path, motions: list[str]) -> list[str]:
    return [sys.executable, str(ROOT / "scripts" / "train_controller.py"), "--out", str(out),
            "--motions", *motions, "--mirrored", "false", "--n-workers", "1",
            "--envs-per-worker", "4", "--steps-per-env", "32", "--stages", "foot:640",
            "--hidden", "32", "32", "--torch-threads", "1", "--checkpoint-minutes", "0"]


def _progress(out: Path) -> list[dict]:
    """progress.jsonl without its timings (the numbers a resumed run must reproduce)."""
    rows = []
    for line in (out / "progress.jsonl").read_text().splitlines():
        row = json.loads(line)
        for k in ("sps", "collect_s", "update_s", "hours"):
            row.pop(k)
        rows.append(row)
    return rows


def test_training_killed_at_random_moments_resumes_exactly(tmp_path):
    """Five iterations of 128 samples (the stage's budget ends the run, however many
    sessions it takes), a checkpoint after each; killed at a random moment, then resumed to
    the end."""
    import torch
    from controller.motion.library import builtin_motion_files
    motions = [str(p) for p in builtin_motion_files()
               if p.name in ("humanoid3d_walk.txt", "humanoid3d_run.txt")]
    whole = tmp_path / "whole"
    subprocess.run(_train_args(whole, motions), check=True, capture_output=True, cwd=ROOT,
                   timeout=300)
    cut = tmp_path / "cut"
    rng = random.Random(7)
    n = rng.randint(1, 3)                       # once iteration n is logged, plus a delay
    proc = subprocess.Popen(_train_args(cut, motions), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, cwd=ROOT)
    try:
        if _wait_for(lambda: _lines(cut / "progress.jsonl") >= n, proc):
            time.sleep(rng.uniform(0.0, 0.3))
        assert _kill(proc), "the run ended before the kill"
    finally:
        _kill(proc)
    assert _lines(cut / "progress.jsonl") < 5
    subprocess.run(_train_args(cut, motions) + ["--resume"], check=True, capture_output=True,
                   cwd=ROOT, timeout=300)
    a = torch.load(whole / "checkpoint.pt", weights_only=True)
    b = torch.load(cut / "checkpoint.pt", weights_only=True)
    assert a["iteration"] == b["iteration"] == 5 and a["samples"] == b["samples"] == 640
    for k, v in a["net"].items():
        assert torch.equal(v, b["net"][k]), k
    for k, v in a["obs_norm"].items():
        assert np.array_equal(np.asarray(v), np.asarray(b["obs_norm"][k])), k
    assert json.dumps(a["hard"], default=str) == json.dumps(b["hard"], default=str)
    assert [r["iter"] for r in _progress(cut)] == [1, 2, 3, 4, 5]   # none lost or repeated
    assert _progress(cut) == _progress(whole)


def test_progress_line_cut_short_by_a_kill_does_not_stop_a_resume(tmp_path):
    from controller.motion.library import builtin_motion_files
    from controller.train.config import TrainConfig
    from controller.train.ppo import Trainer
    walk = [str(p) for p in builtin_motion_files() if p.name == "humanoid3d_walk.txt"]
    config = TrainConfig(out=str(tmp_path), motions=walk, mirrored=False, n_workers=1,
                         envs_per_worker=2, steps_per_env=16, stages="foot:1e6", hidden=[16],
                         torch_threads=1)
    Trainer(config).run(max_iterations=1)
    with open(tmp_path / "progress.jsonl", "a") as fh:
        fh.write('{"iter": 2, "samp')                   # killed while logging iteration 2
    resumed = Trainer(config, resume=True)
    assert resumed.iteration == 1
    assert [json.loads(line)["iter"] for line in
            (tmp_path / "progress.jsonl").read_text().splitlines()] == [1]


# ---- worker processes that die --------------------------------------------------------------
def test_worker_killed_mid_search_is_retried_and_the_search_ends_as_usual(
        tiny_controller, walk, reference, tmp_path):
    import os
    import signal
    from evo_design.search.cma import cma_search
    from evo_design.evaluator import ResultStore
    whole, pairs = reference
    killed, seen = [], []

    def on_result(r):
        # At the first result of a generation, while none has been seen to die: one design per
        # task (task_steps below), so the generation's last two tasks are still running or
        # queued, and the kill breaks the pool under them. (A worker killed with nothing left
        # to do dies unseen: the next generation's pool is a new one.)
        seen.append(r)
        if len(seen) % POPSIZE == 2 and ev.worker_deaths == 0:
            workers = loky_workers()
            assert workers
            os.kill(workers[0], signal.SIGKILL)
            killed.append(workers[0])

    with _evaluator(tiny_controller, jobs=2, store=ResultStore(tmp_path / "pairs.jsonl"),
                    task_steps=WALK_STEPS) as ev:
        with pytest.warns(RuntimeWarning, match="a worker process died"):
            result = cma_search([walk], evaluator=ev, config=_config(),
                                state_path=tmp_path / "s.pkl", on_result=on_result)
    assert killed and ev.worker_deaths >= 1
    assert [e.x for e in result.history] == [e.x for e in whole.history]
    assert [e.objective for e in result.history] == [e.objective for e in whole.history]
    assert result.best == whole.best
    stored = _pairs(tmp_path / "pairs.jsonl")       # every pair once, each as the reference's
    key = lambda p: (p["design"], p["clip"])
    assert sorted(stored, key=key) == sorted(pairs, key=key)


def test_a_task_that_kills_its_worker_every_time_is_scored_as_failed(tiny_controller, walk):
    from evo_design.evaluator import WORKER_DIED, design_key
    designs = [Design({"height": h}) for h in (0.9, 1.0, 1.1)]
    poison = ExitInWorker({"height": 1.2, "gear.all": 1.5})
    with _evaluator(tiny_controller) as ev:
        alone = [row[0] for row in ev.evaluate(designs, [walk])]
    with _evaluator(tiny_controller, jobs=2) as ev:
        with pytest.warns(RuntimeWarning, match="a worker process died"):
            grid = ev.evaluate(designs[:2] + [poison] + designs[2:], [walk])
    rows = [row[0] for row in grid]
    bad = rows[2]
    assert not bad.success and bad.objective() == 0.0 and bad.steps == WALK_STEPS
    assert bad.error.startswith(WORKER_DIED) and "TerminatedWorkerError" in bad.error
    assert bad.design == design_key(Design({"height": 1.2, "gear.all": 1.5}))
    for got, want in zip(rows[:2] + rows[3:], alone):
        g, w = got.row(), want.row()
        g.pop("seconds"), w.pop("seconds")
        assert g == w
    assert ev.worker_deaths == 3        # all together, the retry, then the poison alone


def test_evaluate_killed_half_way_resumes_with_every_row_once(tiny_controller, tmp_path):
    """``evo-design evaluate`` appends each pair as it finishes: SIGKILL once the first
    lockstep task's pairs are out (of three), then ``--resume``: every (row, clip) pair is in the output exactly once, a
    bad row's error once, and the numbers are those of an uninterrupted run."""
    import csv
    rng = np.random.default_rng(7)
    x0 = Design.default().normalized()
    designs = [Design.from_normalized(x0 + rng.normal(0.0, 0.2, x0.size), clip=True)
               for _ in range(24)]
    path = tmp_path / "designs.csv"
    from bodies import write_designs_csv
    write_designs_csv(path, designs)
    with open(path, "a") as fh:                                   # one bad row at the end
        fh.write(",".join(["9"] * len(path.read_text().splitlines()[0].split(","))) + "\n")
    clips = ["humanoid3d_walk", "humanoid3d_run"]
    base = [sys.executable, "-m", "evo_design.cli", "evaluate", str(path), "--clips", *clips,
            "--checkpoint", str(tiny_controller), "--jobs", "1", "--no-progress"]
    whole = tmp_path / "whole.csv"
    uninterrupted = subprocess.run(base + ["--out", str(whole)], check=True, capture_output=True,
                                   text=True, cwd=ROOT, timeout=600)
    out = tmp_path / "out.csv"
    proc = subprocess.Popen(base + ["--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, cwd=ROOT)
    try:
        _wait_for(lambda: _lines(out) >= 2, proc)                # the header and a task's pairs
        killed = _kill(proc)
    finally:
        _kill(proc)
    assert killed, "the run ended before the kill"
    before = _lines(out)
    assert 2 <= before < 1 + 24 * 2 + 1
    final = subprocess.run(base + ["--out", str(out), "--resume"], capture_output=True,
                           text=True, cwd=ROOT, timeout=600)
    assert final.returncode == 0, final.stderr

    def rows(p):
        with open(p) as fh:
            return list(csv.DictReader(fh))
    got, want = rows(out), rows(whole)
    keys = [(r["line"], r["clip"]) for r in got]
    assert len(keys) == len(set(keys)) == 24 * 2 + 1                 # every pair once, no repeat
    by_key = {(r["line"], r["clip"]): r for r in want}
    assert {k: r for k, r in zip(keys, got)} == by_key              # the uninterrupted numbers
    summary = json.loads(final.stdout.strip().splitlines()[-1])
    assert (summary["designs"], summary["bad_rows"], summary["pairs"]) == (25, 1, 48)
    assert summary["rows"] == json.loads(uninterrupted.stdout.strip().splitlines()[-1])["rows"]
