"""Score designs on clips with the frozen controller: (designs x clips) -> per-pair metrics and
the imitation return.

Every (design, clip) pair is one rollout of the whole clip with the controller's mean action
(``controller.rollouts.rollout``: where the body strays past the termination distance it is
put back on the reference and the clip counts as failed). Pairs run in parallel through joblib:
loky processes on this machine (``jobs``), or the workers of a Dask cluster through joblib's
dask backend (``scheduler``), the same code either way. A worker loads the checkpoint once (a
Dask cluster gets the file's bytes, so its machines need not share this one's files) and keeps
it, and the humanoids it built, for every later task; a design's clips go to one task so its
humanoid is built once.

A design that is invalid (``DesignError``) or does not compile (``BodyBuildError``) scores as
a failure with zero return and its reason in ``error``; one whose simulation diverges too
(``diverged``); the batch goes on. With a ``ResultStore`` every result is appended to a JSONL
file as it comes, keyed by the design's JSON and the clip's name, so a killed run resumes
without redoing a finished pair; every line records the judge that scored it
(``evo_design.judge``), and a store holding another judge's pairs (or pairs that record none)
is refused when an evaluator opens it.

A worker process that dies under a task (a crash in the simulator, the out-of-memory killer,
a kill) breaks joblib's pool: the unfinished tasks run again, and a task that takes its worker
down a second time, alone, scores as failed with the reason (``WORKER_DIED``); the batch goes on.

Budget: a pair costs the clip's ``frames - 1`` simulated control steps.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from bodies import BodyBuildError, Design, DesignError
from bodies.errors import InputError
from controller.checkpoint import SHIPPED, Controller, reference_options
from controller.motion.clip import Clip
from controller.sim.metrics import imitation_metrics, success_rate
from evo_design.errors import SettingError
from evo_design.judge import Judge, JudgeError, judge_mismatch, unjudged
from evo_design.objectives import OBJECTIVES, check_objective

DesignSpec = Design | Mapping[str, float]
"""A design, or a flat ``{key: value}`` mapping (``--set`` keys) checked when it is scored."""


@dataclass
class EvaluatorConfig:
    checkpoint: str = str(SHIPPED)   # controller checkpoint (frozen; each worker reads it once)
    rfc: str | None = None           # residual-force mode (default: the checkpoint's)
    jobs: int = 2                    # loky worker processes; 1 runs in this process
    scheduler: str | None = None     # Dask scheduler address: run on that cluster instead
    task_steps: int = 600            # about this many control steps per task (its pairs play in lockstep)
    relative_positions: bool = True  # errors in base-body heights: no bias towards small bodies
    references: str | None = None    # the clips "imported" or "cleaned" (default: as the controller
                                     # trained on them); recorded in the judge, and the clips the
                                     # callers import through ``controller_info`` are prepared so


@dataclass
class PairResult:
    design: str            # the design's key: compact JSON of every field (``design_key``)
    clip: str
    category: str
    frames: int
    steps: int             # control steps charged to the budget: frames - 1
    success: bool
    mpjpe: float           # mm, root-relative (NaN when the pair could not run)
    mpjpe_g: float         # mm, global
    accel: float           # mm/frame^2
    resets: int            # times the body was put back on the reference
    first_failure: int     # frame of the first failure, -1 if none
    ret: float             # imitation return over the whole clip, resets included
    episode_return: float  # imitation return until the first failure (0 when it could not run)
    diverged: bool = False  # the simulation blew up (MuJoCo's bad qpos/qvel/qacc) at least once
    error: str = ""        # why the pair failed to run or diverged ("" when it ran cleanly)
    seconds: float = 0.0   # wall-clock of the rollout in its worker
    mpjpe_judged: float = math.nan  # mm, MPJPE as the search judges it: in base-body heights
                                    # with relative positions (mpjpe x length scale), else mpjpe
    success_max: bool = False       # UHC's largest-joint-distance rule (``succeeded_max``)
    residual_bw: float = math.nan   # mean residual external force per control step, body
                                    # weights (``controller.rollouts.residual_figures``)

    def objective(self, kind: str = "episode") -> float:
        """The pair's score as a search sees it (``OBJECTIVES[kind]``); non-finite -> 0."""
        check_objective(kind)
        value = OBJECTIVES[kind](self)
        return value if math.isfinite(value) else 0.0

    def row(self) -> dict:
        return asdict(self)

    @classmethod
    def from_row(cls, row: Mapping) -> "PairResult":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in row.items() if k in names})


def design_key(design: Design) -> str:
    """Compact JSON of every field's value (exact: floats in ``repr``), sorted by key."""
    return json.dumps(design.as_flat(), sort_keys=True, separators=(",", ":"))


def spec_key(spec: DesignSpec) -> str:
    """The key of a design or a mapping: the design's JSON when the mapping is a valid design,
    else the mapping's own JSON (so an invalid one is still keyed and skipped on resume)."""
    if isinstance(spec, Design):
        return design_key(spec)
    try:
        return design_key(Design(dict(spec)))
    except DesignError:
        return json.dumps({str(k): v for k, v in spec.items()}, sort_keys=True,
                          separators=(",", ":"), default=str)


WORKER_DIED = "the worker process evaluating it died twice"
"""The reason a pair is scored as failed when its task took down the worker it ran on, alone,
after one retry (a crash in the simulator, the out-of-memory killer)."""


def worker_death_errors() -> tuple[type[BaseException], ...]:
    """What joblib raises when a worker process dies under a task: loky's
    ``TerminatedWorkerError`` (a ``BrokenProcessPool``), or Dask's ``KilledWorker`` once the
    scheduler gave up on the task."""
    from concurrent.futures.process import BrokenProcessPool
    errors: list[type[BaseException]] = [BrokenProcessPool]
    try:
        from distributed.scheduler import KilledWorker
        errors.append(KilledWorker)
    except ImportError:
        pass
    return tuple(errors)


def failed_result(key: str, clip: Clip, error: str) -> PairResult:
    """A pair that could not run: failed, zero return, the reason in ``error``."""
    nan = float("nan")
    return PairResult(design=key, clip=clip.name, category=clip.category, frames=clip.n_frames,
                      steps=clip.n_frames - 1, success=False, mpjpe=nan, mpjpe_g=nan, accel=nan,
                      resets=0, first_failure=0, ret=0.0, episode_return=0.0, error=error)


# ---- the worker side ------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CheckpointBlob:
    """A checkpoint's bytes, sent once to the workers of a Dask cluster (which need not see
    this machine's files)."""

    name: str      # the file it was read from
    digest: str    # sha256 of ``data``
    data: bytes

    @classmethod
    def read(cls, path: str | Path) -> "CheckpointBlob":
        data = Path(path).read_bytes()
        return cls(str(path), hashlib.sha256(data).hexdigest(), data)


_WORKER: dict = {}
"""This process's controller, by checkpoint (path, size and modification time, or the digest
of a blob): loky and Dask keep their worker processes, so a worker loads it once."""


def worker_controller(source: str | CheckpointBlob) -> Controller:
    """The process's frozen controller for a checkpoint path or blob (loaded once; gradients
    off)."""
    import torch
    if isinstance(source, CheckpointBlob):
        key = ("controller", "sha256", source.digest)
    else:
        st = os.stat(source)
        key = ("controller", str(Path(source).resolve()), st.st_size, st.st_mtime_ns)
    if key not in _WORKER:
        torch.set_num_threads(1)
        for k in [k for k in _WORKER if k[0] == "controller"]:
            del _WORKER[k]
        if isinstance(source, CheckpointBlob):
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "controller.pt"
                path.write_bytes(source.data)
                controller = Controller.load(path)
        else:
            controller = Controller.load(source)
        controller.net.eval()
        controller.net.requires_grad_(False)
        _WORKER[key] = controller
    return _WORKER[key]


def evaluate_pair(controller: Controller, design: Design, clip: Clip, *, key: str | None = None,
                  rfc: str | None = None, relative_positions: bool = True) -> PairResult:
    """Roll ``clip`` on ``design``; failures to build or to simulate become failed results.
    ``relative_positions``: see ``EnvConfig.relative_positions`` (the search default)."""
    return evaluate_pairs(controller, [(key or design_key(design), design, clip)], rfc=rfc,
                          relative_positions=relative_positions)[0]


def evaluate_pairs(controller: Controller, pairs: Sequence[tuple[str, Design, Clip]], *,
                   rfc: str | None = None, relative_positions: bool = True) -> list[PairResult]:
    """``evaluate_pair`` for (key, design, clip) pairs, played in lockstep
    (``controller.rollouts.rollouts``: one policy call per frame for all of them, which costs
    about as much as one pair's physics); each pair's ``seconds`` is its share of the batch's
    wall-clock, by steps."""
    from controller.rollouts import rollouts

    if not pairs:
        return []
    clips = [clip for _, _, clip in pairs]
    t0 = time.perf_counter()
    played = rollouts(controller, clips, design=[d for _, d, _ in pairs], rfc=rfc,
                      relative_positions=relative_positions)
    seconds = time.perf_counter() - t0
    steps = sum(max(c.n_frames - 1, 1) for c in clips)
    return [_pair_result(key, clip, r, seconds * max(clip.n_frames - 1, 1) / steps)
            for (key, _, clip), r in zip(pairs, played)]


def _pair_result(key: str, clip: Clip, r, seconds: float) -> PairResult:
    if isinstance(r, BodyBuildError):
        return failed_result(key, clip, f"design does not compile: {r}")
    if isinstance(r, Exception):
        return failed_result(key, clip, f"rollout failed: {r}")
    # A diverged step is a reset whose reward is exactly 0 (``ImitationEnv.diverged_result``;
    # every other step's reward is a sum of exponentials, > 0); non-finite numbers count too.
    bad = ~np.isfinite(r.rewards) | ~np.isfinite(r.pred[1:]).all(axis=(1, 2))
    diverged = sorted({int(t) for t in r.resets if r.rewards[t - 1] == 0.0}
                      | {int(t) + 1 for t in np.flatnonzero(bad)})
    rewards = np.where(np.isfinite(r.rewards), r.rewards, 0.0)
    pred = np.where(np.isfinite(r.pred), r.pred, r.ref)
    m = imitation_metrics(pred, r.ref, fell=bool(r.resets) or bool(diverged), threshold_m=r.threshold_m)
    first = min(r.resets + diverged) if (r.resets or diverged) else -1
    error = ""
    if diverged:
        error = (f"simulation diverged at frame {diverged[0]}"
                 + (f" (and {len(diverged) - 1} more)" if len(diverged) > 1 else ""))
    return PairResult(design=key, clip=clip.name, category=clip.category, frames=clip.n_frames,
                      steps=clip.n_frames - 1, success=bool(m["success"]), mpjpe=m["mpjpe"],
                      mpjpe_g=m["mpjpe_g"], accel=m["accel"], resets=len(r.resets),
                      first_failure=first, ret=float(rewards.sum()),
                      episode_return=float(rewards[:first].sum() if first > 0 else rewards.sum()),
                      diverged=bool(diverged), error=error, seconds=seconds,
                      mpjpe_judged=m["mpjpe"] * r.length_scale, success_max=bool(m["success_max"]),
                      residual_bw=float(np.nan_to_num(r.force).mean()) if r.force.size else 0.0)


Task = list[tuple[str, DesignSpec, list[Clip]]]
"""One worker call: (design key, design, its clips) items, all played in lockstep."""


def run_task(checkpoint: str | CheckpointBlob, rfc: str | None, task: Task,
             relative_positions: bool = True) -> list[PairResult]:
    """One task in a worker: some designs, each on some clips, played together."""
    out, pairs = [], []
    for key, spec, clips in task:
        try:
            design = spec if isinstance(spec, Design) else Design(dict(spec))
        except DesignError as err:
            out.extend(failed_result(key, c, f"invalid design: {err}") for c in clips)
            continue
        pairs.extend((key, design, c) for c in clips)
    if pairs:
        out.extend(evaluate_pairs(worker_controller(checkpoint), pairs, rfc=rfc,
                                  relative_positions=relative_positions))
    return out


# ---- the store ------------------------------------------------------------------------------
class ResultStoreError(InputError):
    """A result store file (``evaluations.jsonl``) with a line that is not a pair result, or
    pairs another judge scored; the message names the file and line, or what differs."""


class ResultStore:
    """Pair results in a JSONL file, one line each, appended (and flushed) as they come, each
    with the judge that scored it (``judge``: ``Judge.record()``). Opening an existing file
    reads its finished pairs; a line cut short by a kill is dropped. ``bind`` (the evaluator
    does it) checks that every stored pair was scored by the evaluator's judge."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.results: dict[tuple[str, str], PairResult] = {}
        self.judge: Judge | None = None
        self._judges: dict[Judge, int] = {}      # each stored judge -> the first line with it
        self._unjudged = 0                       # the first line that records none (0: none)
        if self.path.exists():
            self._read()
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def _read(self) -> None:
        raw = self.path.read_bytes()
        good_until = 0
        for number, line in enumerate(raw.splitlines(keepends=True), start=1):
            if not line.endswith(b"\n"):
                break                       # the last line, cut short: drop it
            try:
                row = json.loads(line)
                r = PairResult.from_row(row)
                judge = row.get("judge")
                if judge is not None:
                    judge = Judge.from_record(judge, source=f"{self.path}, line {number}")
            except (json.JSONDecodeError, TypeError, AttributeError, UnicodeDecodeError,
                    JudgeError) as err:
                raise ResultStoreError(f"{self.path}, line {number}: not a pair result ({err})") from None
            if judge is None:
                self._unjudged = self._unjudged or number
            else:
                self._judges.setdefault(judge, number)
            self.results[(r.design, r.clip)] = r
            good_until += len(line)
        if good_until < len(raw):
            with open(self.path, "r+b") as fh:
                fh.truncate(good_until)

    def bind(self, judge: Judge) -> None:
        """Score with ``judge`` from now on: ``ResultStoreError`` naming the line and each
        field that differs when a stored pair was scored by another judge, or the first line
        when a pair records none (a store written before pairs recorded it)."""
        if self._unjudged:
            raise ResultStoreError(unjudged(f"{self.path}, line {self._unjudged}"))
        for stored, number in sorted(self._judges.items(), key=lambda kv: kv[1]):
            message = judge_mismatch(f"{self.path}, line {number}", stored, judge)
            if message:
                raise ResultStoreError(message)
        if self.judge is not None and self.judge != judge:
            raise ResultStoreError(judge_mismatch(f"{self.path} (open)", self.judge, judge))
        self.judge = judge

    def __contains__(self, pair: tuple[str, str]) -> bool:
        return pair in self.results

    def __len__(self) -> int:
        return len(self.results)

    def get(self, key: str, clip: str) -> PairResult | None:
        return self.results.get((key, clip))

    def add(self, result: PairResult) -> None:
        if self.judge is None:
            raise RuntimeError(f"{self.path}: bind the store to its judge before adding pairs")
        self.results[(result.design, result.clip)] = result
        with open(self.path, "a") as fh:
            fh.write(json.dumps({**result.row(), "judge": self.judge.record()}, allow_nan=True)
                     + "\n")


# ---- the evaluator --------------------------------------------------------------------------
class Evaluator:
    """(designs x clips) -> ``PairResult`` grid, in parallel; reuse one for a whole search (its
    workers, and their loaded controller, persist between calls). ``close`` (or ``with``) ends
    the connection to a Dask cluster."""

    def __init__(self, config: EvaluatorConfig | None = None, *,
                 store: ResultStore | None = None) -> None:
        self.config = config or EvaluatorConfig()
        self.store = store
        self.evaluations = 0      # pairs run by this evaluator (not those found in the store)
        self.steps = 0            # their control steps
        self.worker_deaths = 0    # times a worker process died under a task (see ``_run``)
        self._client = None
        self._check_checkpoint()
        if store is not None:
            store.bind(self.judge)

    def _check_checkpoint(self) -> None:
        from controller.rollouts import fits_controller
        controller = Controller.load(self.config.checkpoint)  # CheckpointError names the file
        rfc = self.config.rfc or controller.rfc
        if not fits_controller(controller.net.act_dim, rfc):
            raise SettingError(f"{self.config.checkpoint}: the controller acts for rfc "
                             f"{controller.rfc!r}; rfc {rfc!r} needs another action size")
        self.rfc = rfc
        if self.config.references not in (None, "imported", "cleaned"):
            raise SettingError(f"references must be 'imported' or 'cleaned', got "
                               f"{self.config.references!r}")
        cleaned = reference_options(controller.info, self.config.references).clean_contacts
        # the targets' functions import clips as ``reference_options(info)`` says: as judged
        self.controller_info = {**controller.info, "clean_contacts": cleaned}
        self.judge = Judge.of(checkpoint=self.config.checkpoint, rfc=rfc, clean_contacts=cleaned,
                              relative_positions=self.config.relative_positions)

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._client is not None:
            self._checkpoint_future = None
            self._client.close()
            self._client = None

    def _parallel(self):
        """(context, Parallel, checkpoint argument): loky reads the checkpoint file; a Dask
        cluster gets its bytes, scattered to every worker once per evaluator."""
        import joblib
        c = self.config
        if c.scheduler:
            if self._client is None:
                from distributed import Client
                self._client = Client(c.scheduler, set_as_default=False)
                blob = CheckpointBlob.read(c.checkpoint)
                self._checkpoint_future = self._client.scatter(blob, broadcast=True, hash=False)
            return (joblib.parallel_config(backend="dask", client=self._client),
                    joblib.Parallel(return_as="generator_unordered"), self._checkpoint_future)
        return (None, joblib.Parallel(n_jobs=c.jobs, backend="loky", return_as="generator_unordered"),
                c.checkpoint)

    def _tasks(self, keyed: list[tuple[str, DesignSpec]], clips: Sequence[Clip],
               todo: set[tuple[str, str]]) -> list[Task]:
        """Each design's unfinished clips in items of up to ``task_steps`` control steps, dealt
        into tasks (longest first, each to the task with the fewest steps) whose pairs play in
        lockstep: a multiple of the workers, enough that none holds much over ``task_steps``.
        A pair's numbers do not depend on the pairs beside it (``Controller.act``,
        ``vec_env.step_all``), so they do not change with the number of workers or after a
        resume (tested)."""
        items = []
        for key, spec in keyed:
            chunk, steps = [], 0
            for clip in sorted(clips, key=lambda c: -c.n_frames):
                if (key, clip.name) not in todo:
                    continue
                chunk.append(clip)
                steps += clip.n_frames - 1
                if steps >= self.config.task_steps:
                    items.append((key, spec, chunk))
                    chunk, steps = [], 0
            if chunk:
                items.append((key, spec, chunk))
        if not items:
            return []
        size = lambda item: sum(c.n_frames - 1 for c in item[2])
        jobs = max(self.config.jobs, 1)
        n = max(1, -(-sum(size(it) for it in items) // self.config.task_steps))
        n = min(len(items), -(-n // jobs) * jobs)
        tasks: list[Task] = [[] for _ in range(n)]
        load = [0] * n
        for item in sorted(items, key=size, reverse=True):
            k = load.index(min(load))
            tasks[k].append(item)
            load[k] += size(item)
        return tasks

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        """``[fn(item) for item in items]`` in the evaluator's workers (in this process with
        one job and no scheduler): for the work a search does per design before scoring it
        (projecting onto the constraints measures the body, ~50 ms each), which would otherwise
        leave the workers idle. ``fn`` and the items must pickle."""
        items = list(items)
        c = self.config
        if len(items) <= 1 or (not c.scheduler and c.jobs <= 1):
            return [fn(item) for item in items]
        import contextlib
        import joblib
        context, _, _ = self._parallel()
        parallel = (joblib.Parallel() if c.scheduler else
                    joblib.Parallel(n_jobs=c.jobs, backend="loky"))
        with context if context is not None else contextlib.nullcontext():
            return list(parallel(joblib.delayed(fn)(item) for item in items))

    def evaluate(self, designs: Sequence[DesignSpec], clips: Sequence[Clip], *,
                 on_result: Callable[[PairResult], None] | None = None) -> list[list[PairResult]]:
        """``out[i][j]``: design ``i`` on clip ``j``. Pairs already in the store are not run
        again; ``on_result`` is called once per pair as it finishes (stored ones first)."""
        clips = list(clips)
        names = [c.name for c in clips]
        if len(set(names)) != len(names):
            raise ValueError(f"clip names must be unique; repeated: "
                             f"{sorted({n for n in names if names.count(n) > 1})}")
        keyed = [(spec_key(s), s) for s in designs]
        done: dict[tuple[str, str], PairResult] = {}
        todo: set[tuple[str, str]] = set()
        for key, _ in keyed:
            for c in clips:
                found = self.store.get(key, c.name) if self.store is not None else None
                if found is not None:
                    if (key, c.name) not in done and on_result:
                        on_result(found)
                    done[(key, c.name)] = found
                else:
                    todo.add((key, c.name))
        unique = list({k: (k, s) for k, s in keyed}.values())
        tasks = self._tasks(unique, clips, todo)
        for result in self._run(tasks):
            done[(result.design, result.clip)] = result
            self.evaluations += 1
            self.steps += result.steps
            if self.store is not None:
                self.store.add(result)
            if on_result:
                on_result(result)
        return [[done[(key, c.name)] for c in clips] for key, _ in keyed]

    def _run(self, tasks: list) -> Iterable[PairResult]:
        """Results of ``tasks`` as they finish. A worker process that dies (a crash in
        MuJoCo, the out-of-memory killer, a kill) breaks the pool and every unfinished task
        with it: those run once more; if the pool breaks again, what is left runs one task at
        a time, and a task that takes its worker down alone is scored as failed with the
        reason (``WORKER_DIED``)."""
        c = self.config
        if not tasks:
            return
        if not c.scheduler and c.jobs <= 1:
            for task in tasks:
                yield from run_task(c.checkpoint, self.rfc, task, c.relative_positions)
            return
        deaths = worker_death_errors()
        left = list(tasks)
        for _attempt in range(2):
            done: set[tuple[str, str]] = set()
            try:
                for result in self._parallel_results(left):
                    done.add((result.design, result.clip))
                    yield result
                return
            except deaths as err:
                left = [[(key, spec, [cl for cl in chunk if (key, cl.name) not in done])
                         for key, spec, chunk in task] for task in left]
                left = [[item for item in task if item[2]] for task in left]
                left = [task for task in left if task]
                self._worker_died(err, len(left))
        # the pool broke twice: one design's clips at a time
        for key, spec, chunk in [item for task in left for item in task]:
            try:
                yield from self._parallel_results([[(key, spec, chunk)]])
            except deaths as err:
                self._worker_died(err, 0)
                reason = f"{WORKER_DIED} ({type(err).__name__}: {str(err)[:160]})"
                for clip in chunk:
                    yield failed_result(key, clip, reason)

    def _parallel_results(self, tasks: list) -> Iterable[PairResult]:
        import contextlib
        import joblib
        context, parallel, checkpoint = self._parallel()
        relative = self.config.relative_positions
        calls = (joblib.delayed(run_task)(checkpoint, self.rfc, task, relative) for task in tasks)
        with context if context is not None else contextlib.nullcontext():
            for part in parallel(calls):
                yield from part

    def _worker_died(self, err: BaseException, retried: int) -> None:
        self.worker_deaths += 1
        then = (f"running its {retried} unfinished task(s) again" if retried else
                "scoring the task that was running alone on it as failed")
        warnings.warn(f"a worker process died ({type(err).__name__}); {then}", RuntimeWarning,
                      stacklevel=3)


def summarize_pairs(results: Sequence[PairResult], *, objective: str = "episode") -> dict:
    """Success rate over all pairs (mean-distance rule; ``success_rate_max``: UHC's
    largest-distance rule); mean MPJPE, MPJPE-g, acceleration error (mm) and residual force
    (body weights; pairs stored before it was recorded left out) over the pairs that ran; the
    summed imitation return until each first failure (``return``) and the summed search score
    (``objective``: ``OBJECTIVES[objective]``); counts of errors and divergences."""
    ran = [r for r in results if math.isfinite(r.mpjpe)]
    mean = lambda k: float(np.mean([getattr(r, k) for r in ran])) if ran else float("nan")
    forces = [r.residual_bw for r in ran if math.isfinite(r.residual_bw)]
    return {"clips": len(results), "success_rate": success_rate(r.success for r in results),
            "success_rate_max": success_rate(r.success_max for r in results),
            "mpjpe": mean("mpjpe"), "mpjpe_g": mean("mpjpe_g"), "accel": mean("accel"),
            "residual_bw": float(np.mean(forces)) if forces else float("nan"),
            "return": float(sum(r.objective("episode") for r in results)),
            "objective": float(sum(r.objective(objective) for r in results)),
            "errors": sum(1 for r in results if r.error and not r.diverged),
            "diverged": sum(1 for r in results if r.diverged)}
