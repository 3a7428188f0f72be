"""CMA-ES over the normalised design vector: the baseline design search.

The search starts from the base body (x0 = ``Design.default().normalized()``), samples each
generation with ``cma`` (bounds [-1, 1], so every candidate is a valid design), scores every
candidate with the frozen controller on the target clips (``evo_design.evaluator``) and
maximises the imitation return summed over them (``cma`` minimises its negative), plus, with
``keep_weight`` > 0, that weight times the return on ``keep_clips`` (general motion, e.g. the
training split's walks and runs: a body that still walks, the paper's Table 3 check, made part
of the objective instead of only measured after). The budget
is counted in simulated control steps (a pair costs the clip's frames - 1; the base design's
evaluation counts too); the search stops before a generation that would pass it.

Resumable: after every ``ask`` and every ``tell`` the strategy, the pending candidates, numpy's
global random state (``cma`` samples from it) and the history are pickled to ``state_path``;
with the evaluator's ``ResultStore`` a resumed search repeats no finished evaluation and ends
exactly where an uninterrupted one would.
"""
from __future__ import annotations

import hashlib
import math
import os
import pickle
import time
import warnings
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from bodies import Design
from bodies.errors import InputError
from controller.motion.clip import Clip
from evo_design.evaluator import Evaluator, PairResult, summarize_pairs
from evo_design.objectives import check_objective

DEFAULT_BUDGET = 200_000
"""Control steps of a default search (see the README for what it takes on two cores)."""
STATE_FORMAT = "evo-design cma state 1"


class SearchStateError(InputError):
    """A saved search that cannot be resumed with these settings (the message names the field)."""


@dataclass
class CmaConfig:
    budget: int = DEFAULT_BUDGET   # control steps (a pair costs the clip's frames - 1)
    sigma0: float = 0.3            # initial step size, normalised units (a field spans [-1, 1])
    popsize: int | None = None     # candidates per generation (default: cma's 4 + 3 ln(dimension))
    symmetric: bool = False        # search the symmetric half (every R_ field tied to its L_ twin)
    seed: int = 0                  # seeds cma's sampling (cma seeds numpy's global generator)
    objective: str = "episode"     # a pair's score: objectives.OBJECTIVES
    keep_weight: float = 0.0       # weight of the keep clips' return beside the targets'

    def __post_init__(self) -> None:
        check_objective(self.objective)
        check_keep_weight(self.keep_weight)
        if not self.sigma0 > 0:
            raise ValueError(f"sigma0 must be > 0, got {self.sigma0}")
        if self.popsize is not None and self.popsize < 2:
            raise ValueError(f"popsize must be >= 2, got {self.popsize}")
        if self.budget < 1:
            raise ValueError(f"budget must be >= 1 control step, got {self.budget}")

    @classmethod
    def from_options(cls, *, budget: int, popsize: int | None, sigma0: float, symmetric: bool,
                     seed: int, objective: str, keep_weight: float) -> "CmaConfig":
        """The settings from the options every search method shares (``search.METHODS``)."""
        return cls(budget=budget, sigma0=sigma0, popsize=popsize, symmetric=symmetric,
                   seed=seed, objective=objective, keep_weight=keep_weight)


@dataclass
class Evaluation:
    """One design's score on all target clips (a row of ``history.csv``)."""

    index: int             # 0: the base design, then in order of evaluation
    generation: int        # -1 for the base design
    steps: int             # control steps spent so far, this evaluation included
    objective: float       # OBJECTIVES' score summed over the targets (+ keep_weight x keep_return)
    success_rate: float    # fraction of target clips imitated successfully
    mpjpe: float           # mm, mean over the clips that ran
    mpjpe_g: float         # mm
    accel: float           # mm/frame^2
    errors: int            # pairs that could not run or diverged
    error: str             # the first pair's reason, if any
    x: list[float]         # the design in the search space (normalised, maybe the symmetric half)
    keep_return: float = 0.0           # the objective summed over the keep clips (none: 0)
    keep_success: float = math.nan     # success rate on the keep clips (none: NaN)


@dataclass
class SearchResult:
    best: Design
    best_objective: float
    base_objective: float
    history: list[Evaluation]
    steps: int             # control steps spent
    generations: int
    stop: str              # why the search ended: "budget" or cma's own criteria
    seconds: float         # wall-clock over every session of the search
    popsize: int
    dimension: int

    def best_curve(self) -> tuple[np.ndarray, np.ndarray]:
        """(steps, best objective so far) after every evaluation."""
        steps = np.array([e.steps for e in self.history])
        best = np.maximum.accumulate(np.array([e.objective for e in self.history]))
        return steps, best


def _design(x: np.ndarray, symmetric: bool) -> Design:
    return Design.from_normalized(np.asarray(x, dtype=float), symmetric=symmetric, clip=True)


def check_keep_weight(weight: float) -> None:
    if not (math.isfinite(weight) and weight >= 0.0):
        raise ValueError(f"keep_weight must be a finite number >= 0, got {weight}")


def search_clips(clips: Sequence[Clip], keep_clips: Sequence[Clip], keep_weight: float) -> list[Clip]:
    """The clips every design is evaluated on: the targets, then the keep clips (checked
    against ``keep_weight``: keep clips without a weight would spend budget for nothing)."""
    clips, keep = list(clips), list(keep_clips)
    if not clips:
        raise ValueError("a search needs at least one target clip")
    if bool(keep) != (keep_weight > 0):
        raise ValueError(f"keep clips ({len(keep)}) and keep_weight ({keep_weight}) go together: "
                         "give both or neither")
    short = [c.name for c in clips + keep if c.n_frames < 2]
    if short:           # a one-frame clip costs no steps: the budget would never run out
        raise ValueError(f"search clips need >= 2 frames to be imitated; too short: {short[:5]}")
    return clips + keep


def scorer(config, n_target: int) -> Callable[..., Evaluation]:
    """``_score`` with a search's objective and keep weight bound (CMA-ES's and PPO's config):
    (index, generation, steps, x, row) -> Evaluation, the row's first ``n_target`` pairs the
    targets'."""
    return lambda *a: _score(*a, config.objective, n_target=n_target, keep_weight=config.keep_weight)


def _score(index: int, generation: int, steps: int, x: np.ndarray, row: Sequence[PairResult],
           objective: str, *, n_target: int | None = None, keep_weight: float = 0.0) -> Evaluation:
    """A design's Evaluation from its pairs: the first ``n_target`` (default all) on the
    target clips, the rest on the keep clips."""
    n = len(row) if n_target is None else n_target
    s = summarize_pairs(row[:n], objective=objective)
    keep = summarize_pairs(row[n:], objective=objective) if len(row) > n else None
    errors = [r.error for r in row if r.error]
    keep_return = keep["objective"] if keep else 0.0
    return Evaluation(index=index, generation=generation, steps=steps,
                      objective=s["objective"] + keep_weight * keep_return,
                      success_rate=s["success_rate"], mpjpe=s["mpjpe"], mpjpe_g=s["mpjpe_g"],
                      accel=s["accel"], errors=len(errors), error=errors[0] if errors else "",
                      x=[float(v) for v in x], keep_return=keep_return,
                      keep_success=keep["success_rate"] if keep else math.nan)


def _save(path: Path, state: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(state, fh)
    os.replace(tmp, path)


def _revive(es) -> None:
    """Make an unpickled ``cma`` strategy behave as the one that was pickled, in a new
    process. Two things do not survive pickling as they are:

    * ``cma`` samples with ``np.random.randn``, a method of numpy's global generator; pickling
      pickles a private copy of that generator with the strategy, so a resumed search sampled
      from the copy (in the state it was saved in) rather than from the saved random state.
      Every bound method of the copy is replaced by the global generator's.
    * its solution archives (``sent_solutions``, the boundary handler's repairs, ...) are keyed
      by ``hash(x.tobytes())``, and Python salts bytes hashes per process: in a new process
      ``tell`` found none of the pending solutions, took them for new ones and updated the
      distribution differently. Every archive is re-keyed with this process's hash.
    """
    from cma.utilities.utils import SolutionDict

    copy = getattr(es.opts.get("randn"), "__self__", None)
    if not isinstance(copy, np.random.RandomState) or copy is np.random.mtrand._rand:
        copy = None
    stack, seen = [es], set()
    while stack:
        obj = stack.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, SolutionDict):
            remap = {old: obj.key(x) for old, x in obj._unhashed_keys.items()}
            obj.data = {remap.get(k, k): v for k, v in obj.data.items()}
            obj.data_with_same_key = {remap.get(k, k): v for k, v in obj.data_with_same_key.items()}
            obj._unhashed_keys = {remap[k]: x for k, x in obj._unhashed_keys.items()}
            continue
        places = [vars(obj)] if hasattr(obj, "__dict__") else []
        if isinstance(obj, dict):
            places.append(obj)
        for place in places:
            for key, value in list(place.items()):
                if copy is not None and getattr(value, "__self__", None) is copy:
                    place[key] = getattr(np.random.mtrand._rand, value.__name__)
                elif isinstance(value, dict) or (hasattr(value, "__dict__")
                                                 and type(value).__module__.startswith("cma")):
                    stack.append(value)


def load_state(path: Path, *, fmt: str, kind: str, config, clips: Sequence[Clip],
               checkpoint: str, keep_clips: Sequence[Clip] = ()) -> dict:
    """A search's pickled state (``fmt``), checked against this search's settings, clips and
    controller so that a resume goes on with the same search (shared by CMA-ES and PPO)."""
    try:
        with open(path, "rb") as fh:
            state = pickle.load(fh)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError) as err:
        raise SearchStateError(f"{path}: not a readable search state ({err})") from None
    if not isinstance(state, dict) or state.get("format") != fmt:
        raise SearchStateError(f"{path}: not an evo-design {kind} search state")
    saved = state["config"]
    defaults = {f.name: f.default for f in fields(config)}   # settings newer than the state
    for key, value in asdict(config).items():
        if key != "budget" and saved.get(key, defaults[key]) != value:
            raise SearchStateError(f"{path}: the saved search has {key} = {saved.get(key)!r}, "
                                   f"this one {value!r}; resume with the same settings")
    names = [c.name for c in clips]
    if state["clips"] != names:
        raise SearchStateError(f"{path}: the saved search targets clips {state['clips'][:5]}, "
                               f"this one {names[:5]}")
    keep = [c.name for c in keep_clips]
    if state.get("keep_clips", []) != keep:
        raise SearchStateError(f"{path}: the saved search keeps clips {state.get('keep_clips', [])[:5]}, "
                               f"this one {keep[:5]}")
    digest = state.get("checkpoint_sha256")
    if digest is not None:          # the controller by content: a moved copy is the same judge
        if checkpoint_digest(checkpoint) != digest:
            raise SearchStateError(f"{path}: the saved search used another controller "
                                   f"({state['checkpoint']}, sha256 {digest[:12]}...) than {checkpoint}")
    elif state["checkpoint"] != str(checkpoint):    # a state saved before digests were recorded
        raise SearchStateError(f"{path}: the saved search used controller {state['checkpoint']}, "
                               f"this one {checkpoint}")
    return state


def checkpoint_digest(path: str | Path) -> str:
    """sha256 of the controller file: what a search's saved state checks on resume."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_frozen(checkpoint: str | Path, state: dict) -> None:
    """Raise when the controller file no longer has the sha256 the search started with: a
    search's judge must not change under it (a state saved before digests were kept: no check)."""
    digest = state.get("checkpoint_sha256")
    if digest is not None and checkpoint_digest(checkpoint) != digest:
        raise RuntimeError(f"{checkpoint} changed during the search: the controller must stay "
                           "frozen")


def _load(path: Path, *, config: CmaConfig, clips: Sequence[Clip], checkpoint: str,
          keep_clips: Sequence[Clip] = ()) -> dict:
    state = load_state(path, fmt=STATE_FORMAT, kind="CMA-ES", config=config, clips=clips,
                       checkpoint=checkpoint, keep_clips=keep_clips)
    _revive(state["es"])
    return state


def cma_search(clips: Sequence[Clip], *, evaluator: Evaluator, config: CmaConfig | None = None,
               state_path: str | Path, resume: bool = False, keep_clips: Sequence[Clip] = (),
               on_start: Callable[[int], None] | None = None,
               on_result: Callable[[PairResult], None] | None = None,
               on_generation: Callable[[list[Evaluation]], None] | None = None) -> SearchResult:
    """Run (or, with ``resume``, continue) a CMA-ES search for ``clips``. ``on_start`` gets
    the control steps a resumed search had spent, ``on_result`` every pair as it finishes (a
    resumed generation's stored pairs too), ``on_generation`` the history after a generation.
    ``keep_clips``: general motion whose return counts with ``config.keep_weight``."""
    with warnings.catch_warnings():          # cma warns that matplotlib (its plots) is missing
        warnings.simplefilter("ignore")
        import cma

    config = config or CmaConfig()
    clips, keep_clips = list(clips), list(keep_clips)
    scored = search_clips(clips, keep_clips, config.keep_weight)
    state_path = Path(state_path)
    cost = sum(c.n_frames - 1 for c in scored)    # control steps per design
    score = scorer(config, len(clips))
    t_start = time.perf_counter()

    if resume and state_path.exists():
        state = _load(state_path, config=config, clips=clips, checkpoint=evaluator.config.checkpoint,
                      keep_clips=keep_clips)
    else:
        if state_path.exists():
            raise SearchStateError(f"{state_path}: a search is saved here; resume it or start "
                                   "in another folder")
        x0 = Design.default().normalized(symmetric=config.symmetric)
        opts = {"bounds": [-1.0, 1.0], "seed": config.seed + 1, "verbose": -9}  # cma: seed 0 = time
        if config.popsize:
            opts["popsize"] = config.popsize
        es = cma.CMAEvolutionStrategy(x0, config.sigma0, opts)
        state = {"format": STATE_FORMAT, "config": asdict(config), "clips": [c.name for c in clips],
                 "keep_clips": [c.name for c in keep_clips],
                 "checkpoint": str(evaluator.config.checkpoint),
                 "checkpoint_sha256": checkpoint_digest(evaluator.config.checkpoint), "es": es, "pending": None,
                 "generation": 0, "history": [], "random_state": np.random.get_state(),
                 "seconds": 0.0, "x0": x0}
        _save(state_path, state)
    es = state["es"]
    history: list[Evaluation] = state["history"]
    popsize = int(es.popsize)
    if cost + popsize * cost > config.budget and not history:
        raise ValueError(f"budget {config.budget} control steps is too small: the base design "
                         f"and one generation of {popsize} cost {cost * (1 + popsize)} on these clips")

    if on_start:
        on_start(history[-1].steps if history else 0)

    def seconds() -> float:
        return state["seconds"] + time.perf_counter() - t_start

    if not history:                                      # the base design, evaluated first
        x0 = state["x0"]
        row = evaluator.evaluate([_design(x0, config.symmetric)], scored, on_result=on_result)[0]
        history.append(score(0, -1, cost, x0, row))
        _save(state_path, {**state, "seconds": seconds()})

    stop = "budget"
    while True:
        if state["pending"] is None:
            reasons = {k: v for k, v in es.stop().items() if k not in ("maxfevals", "maxiter")}
            if reasons:
                stop = "cma: " + ", ".join(f"{k}={v}" for k, v in reasons.items())
                break
            if history[-1].steps + popsize * cost > config.budget:
                break
            np.random.set_state(state["random_state"])   # cma's stream, untouched by the rest
            pending = [np.asarray(x, dtype=float) for x in es.ask()]
            state.update(pending=pending, random_state=np.random.get_state())
            _save(state_path, {**state, "seconds": seconds()})
        pending = state["pending"]
        designs = [_design(x, config.symmetric) for x in pending]
        grid = evaluator.evaluate(designs, scored, on_result=on_result)
        generation = state["generation"]
        for x, row in zip(pending, grid):
            history.append(score(len(history), generation, history[-1].steps + cost, x, row))
        es.tell(pending, [-e.objective for e in history[-len(pending):]])
        state.update(pending=None, generation=generation + 1)
        _save(state_path, {**state, "seconds": seconds()})
        if on_generation:
            on_generation(history)

    check_frozen(evaluator.config.checkpoint, state)
    best = max(history, key=lambda e: (e.objective, -e.index))
    return SearchResult(best=_design(np.array(best.x), config.symmetric),
                        best_objective=best.objective, base_objective=history[0].objective,
                        history=history, steps=history[-1].steps, generations=state["generation"],
                        stop=stop, seconds=seconds(), popsize=popsize, dimension=len(state["x0"]))


def write_history_csv(path: str | Path, history: Sequence[Evaluation], *, symmetric: bool) -> None:
    """One row per evaluated design: its scores, the best objective so far, and every design
    field's value (``FIELDS`` keys, as ``evo-design body --set`` takes them)."""
    import csv
    from bodies import FIELDS

    best = -math.inf
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")     # a kill while writing leaves the old file whole
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["index", "generation", "steps", "objective", "best_objective", "success_rate",
                    "mpjpe", "mpjpe_g", "accel", "errors", "error", "keep_return", "keep_success"]
                   + [f.key for f in FIELDS])
        for e in history:
            best = max(best, e.objective)
            values = _design(np.array(e.x), symmetric).array()
            w.writerow([e.index, e.generation, e.steps, f"{e.objective:.6g}", f"{best:.6g}",
                        f"{e.success_rate:.4g}", f"{e.mpjpe:.4g}", f"{e.mpjpe_g:.4g}",
                        f"{e.accel:.4g}", e.errors, e.error, f"{e.keep_return:.6g}",
                        f"{e.keep_success:.4g}"] + [f"{v:.6g}" for v in values])
    os.replace(tmp, path)
