"""CMA-ES over the normalised design vector: the baseline design search.

The search starts from the base body (x0: its coordinates in the ``SearchSpace``), samples each
generation with ``cma`` (bounds [-1, 1], so every candidate is a valid design) and maximises
the objective of ``evo_design.search.common`` (``cma`` minimises its negative): the imitation
return summed over the target clips, plus ``keep_weight`` times the return on the keep clips.
The budget, in simulated control steps, is counted as there; the search stops before a
generation that would pass it.

Resumable: after every ``ask`` and every ``tell`` the strategy, the pending candidates, numpy's
global random state (``cma`` samples from it) and the history are pickled to ``state_path``.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from controller.motion.clip import Clip
from evo_design.errors import SettingError
from evo_design.evaluator import Evaluator, PairResult
from evo_design.search.common import (DEFAULT_BUDGET, DEFAULT_PRESET, DEFAULT_SYMMETRIC,
                                      Evaluation, SearchResult, SearchRun,
                                      SearchSpace, check_shared_settings, load_state)

__all__ = ["CmaConfig", "STATE_FORMAT", "cma_search"]
STATE_FORMAT = "evo-design cma state 1"


@dataclass
class CmaConfig:
    budget: int = DEFAULT_BUDGET   # control steps (a pair costs the clip's frames - 1)
    sigma0: float = 0.3            # initial step size, normalised units (a field spans [-1, 1])
    popsize: int | None = None     # candidates per generation (default: cma's 4 + 3 ln(dimension))
    symmetric: bool = DEFAULT_SYMMETRIC  # the symmetric half (R_ fields tied to L_; default)
    seed: int = 0                  # seeds cma's sampling (cma seeds numpy's global generator)
    objective: str = "episode"     # a pair's score: objectives.OBJECTIVES
    keep_weight: float = 0.0       # weight of the keep clips' return beside the targets'
    fixed: tuple[tuple[str, float], ...] = ()  # (key, value) fields left out of the search
    constraints: tuple[tuple[str, float, float], ...] = ()  # (property, low, high) on the body
    preset: str = DEFAULT_PRESET   # the ranges a body may take: presets.PRESET_NAMES (human)
    init: tuple[tuple[str, float], ...] = ()  # the start's (key, value) fields (): the base body

    def __post_init__(self) -> None:
        check_shared_settings(self)
        if not self.sigma0 > 0:
            raise SettingError(f"sigma0 must be > 0, got {self.sigma0}")
        if self.popsize is not None and self.popsize < 2:
            raise SettingError(f"popsize must be >= 2, got {self.popsize}")

    @classmethod
    def from_options(cls, *, budget: int, popsize: int | None, sigma0: float, symmetric: bool,
                     seed: int, objective: str, keep_weight: float,
                     fixed: tuple[tuple[str, float], ...] = (),
                     constraints: tuple[tuple[str, float, float], ...] = (),
                     preset: str = DEFAULT_PRESET,
                     init: tuple[tuple[str, float], ...] = ()) -> "CmaConfig":
        """The settings from the options every search method shares (``search.METHODS``)."""
        return cls(budget=budget, sigma0=sigma0, popsize=popsize, symmetric=symmetric,
                   seed=seed, objective=objective, keep_weight=keep_weight, fixed=fixed,
                   constraints=constraints, preset=preset, init=init)


def _revive(es) -> None:
    """Make an unpickled ``cma`` strategy behave as the one that was pickled, in a new
    process. Two things do not survive pickling as they are:

    * ``cma`` samples with ``np.random.randn``, a method of numpy's global generator; pickling
      pickles a private copy of that generator with the strategy, which would sample from the
      copy (in the state it was saved in) rather than from the saved random state. Every bound
      method of the copy is replaced by the global generator's.
    * its solution archives (``sent_solutions``, the boundary handler's repairs, ...) are keyed
      by ``hash(x.tobytes())``, and Python salts bytes hashes per process: in a new process
      ``tell`` would find none of the pending solutions, take them for new ones and update the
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
    run = SearchRun(clips, evaluator=evaluator, config=config, state_path=state_path,
                    keep_clips=keep_clips, on_result=on_result)

    def new() -> dict:
        x0 = SearchSpace.of(config).x0()
        opts = {"bounds": [-1.0, 1.0], "seed": config.seed + 1, "verbose": -9}  # cma: seed 0 = time
        if config.popsize:
            opts["popsize"] = config.popsize
        es = cma.CMAEvolutionStrategy(x0, config.sigma0, opts)
        return {"es": es, "pending": None, "random_state": np.random.get_state(), "x0": x0}

    resumed = resume and run.state_path.exists()
    state = run.open(resume=resume, fmt=STATE_FORMAT, kind="CMA-ES", new=new)
    if resumed:
        _revive(state["es"])
    es = state["es"]
    popsize = int(es.popsize)
    if not run.history and not run.fits(1 + popsize):
        raise SettingError(f"budget {config.budget} control steps is too small: the base design "
                         f"and one generation of {popsize} cost {run.cost * (1 + popsize)} on "
                         "these clips")

    if on_start:
        on_start(run.spent)

    if not run.history:                                  # the base design, evaluated first
        run.evaluate([state["x0"]], -1)
        run.save()

    stop = "budget"
    while True:
        if state["pending"] is None:
            reasons = {k: v for k, v in es.stop().items() if k not in ("maxfevals", "maxiter")}
            if reasons:
                stop = "cma: " + ", ".join(f"{k}={v}" for k, v in reasons.items())
                break
            if not run.fits(popsize):
                break
            np.random.set_state(state["random_state"])   # cma's stream, untouched by the rest
            pending = [np.asarray(x, dtype=float) for x in es.ask()]
            run.save(pending=pending, random_state=np.random.get_state())
        pending = state["pending"]
        scored = run.evaluate(pending, state["generation"])
        es.tell(pending, [-e.objective for e in scored])
        run.save(pending=None, generation=state["generation"] + 1)
        if on_generation:
            on_generation(run.history)

    return run.result(stop=stop, popsize=popsize)
