"""What every design search method shares: the scored history, the result, the clips a design
is judged on, the budget, the resumable state file and the loop's bookkeeping (``SearchRun``).

A design lives in the search space as ``x``, the normalised design vector (the symmetric half
with ``symmetric``), every field in [-1, 1]. Each design is scored with the frozen controller
on the target clips (``evo_design.evaluator``), the imitation return summed over them, plus,
with ``keep_weight`` > 0, that weight times the return on the keep clips (general motion: a
body that still walks). The budget is counted in simulated control steps: a design costs the
clips' frames - 1 (keep clips included), the base design's evaluation counts too, and a search
stops before a batch that would pass it.

The state is pickled to one file after every step that changes it (written to a temporary
file, then renamed, so a kill leaves the previous state whole); with the evaluator's
``ResultStore`` a resumed search repeats no finished evaluation and ends exactly where an
uninterrupted one would. ``load_state`` reads a state without running code it may carry (an
allow-list of classes, ``search/state_pickle.py``), also states saved when these classes lived
in other modules (``evo_design.cma_search``, ``evo_design.design_ppo``, and the methods' own
modules before this one held what they share).
"""
from __future__ import annotations

import csv
import functools
import math
import os
import pickle
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from bodies import FIELDS, Design
from bodies.design import SYMMETRIC_KEYS, expand_key
from bodies.errors import InputError
from controller.motion.clip import Clip
from evo_design.errors import SettingError
from evo_design.evaluator import Evaluator, PairResult, summarize_pairs
from evo_design.judge import Judge, JudgeError, file_digest, judge_mismatch, unjudged
from evo_design.presets import DEFAULT_PRESET

INFEASIBLE = "infeasible:"
"""How the error of a design that cannot meet the constraints starts."""

DEFAULT_BUDGET = 200_000
"""Control steps of a default search (see the README for what it takes on two cores)."""

DEFAULT_SYMMETRIC = True
"""A default search's designs: the symmetric half (every R_ field tied to its L_ twin). With
``DEFAULT_PRESET`` (``evo_design.presets``: the human ranges) and ``DEFAULT_BUDGET``, the
defaults of every method's config, the Python API's, and of the CLI's options, which read
them from here."""

SETTINGS_BEFORE_THEY_EXISTED = {"preset": "free"}
"""What a state saved before a setting existed searched with, where that is not the setting's
default now (the free box came before the presets; the default is the human preset)."""


class SearchStateError(InputError):
    """A saved search that cannot be resumed with these settings (the message names the file
    and the field)."""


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
    ret: float = math.nan              # the imitation return summed over the targets (a state
                                       # saved before this field: NaN)
    values: list[float] | None = None  # the design's field values (``Design.array()``) as
                                       # resolved when scored; None: not kept (older states)


@dataclass
class SearchResult:
    best: Design
    best_objective: float
    base_objective: float
    history: list[Evaluation]
    steps: int             # control steps spent
    generations: int
    stop: str              # why the search ended: "budget" or the method's own criteria
    seconds: float         # wall-clock over every session of the search
    popsize: int
    dimension: int

    def best_curve(self) -> tuple[np.ndarray, np.ndarray]:
        """(steps, best objective so far) after every evaluation."""
        steps = np.array([e.steps for e in self.history])
        best = np.maximum.accumulate(np.array([e.objective for e in self.history]))
        return steps, best


@functools.lru_cache(maxsize=8)
def _affine_map(preset: str, symmetric: bool) -> tuple[np.ndarray, np.ndarray]:
    """``SearchSpace._affine`` of a preset and a view (read-only arrays)."""
    from evo_design.presets import preset_named
    p = preset_named(preset)
    bounds = {f.key: (f.low, f.high) for f in FIELDS}
    a, c = [], []
    for key in (SYMMETRIC_KEYS if symmetric else tuple(f.key for f in FIELDS)):
        lo, hi = p.field_range(key)
        blo, bhi = bounds[key]
        a.append((hi - lo) / (bhi - blo))
        c.append((lo + hi - blo - bhi) / (bhi - blo))
    a, c = np.array(a), np.array(c)
    a.flags.writeable = c.flags.writeable = False
    return a, c


@dataclass(frozen=True)
class SearchSpace:
    """The coordinates a search moves: the normalised design vector (the symmetric half with
    ``symmetric``: every R_ field tied to its L_ twin) without the coordinates of the
    ``fixed`` fields ((key, value) pairs, keys as ``--set`` takes them), which keep their
    values in every design. A fixed L_ field of the symmetric half fixes its R_ twin too.
    Under ``preset`` (``evo_design.presets``) a coordinate's [-1, 1] spans the preset's range
    of its field, and the ``weight`` keeps the preset's tissue densities. The search starts
    from ``init`` ((key, value) fields over the base design; the base body when empty). With
    ``constraints`` ((property, low, high) triples, ``evo_design.constraints``) each design is
    projected onto them; one that cannot be is infeasible (``resolve``). Under a preset with a
    strength range (the human one) the gear fields are last kept where every motor's strength
    stays inside it (``presets.Preset.keep_strength``), or the design is infeasible."""

    symmetric: bool = False
    fixed: tuple[tuple[str, float], ...] = ()
    constraints: tuple[tuple[str, float, float], ...] = ()
    preset: str = "free"
    init: tuple[tuple[str, float], ...] = ()

    @classmethod
    def of(cls, config: Any) -> "SearchSpace":
        """A method config's space (configs saved before ``fixed``, ``constraints``, ``preset``
        and ``init`` existed fix and constrain nothing, in the free box, from the base body)."""
        return cls(symmetric=config.symmetric, fixed=tuple(getattr(config, "fixed", ())),
                   constraints=tuple(getattr(config, "constraints", ())),
                   preset=getattr(config, "preset", "free"), init=tuple(getattr(config, "init", ())))

    @property
    def _start(self) -> Design:
        return Design.default().with_values(dict(self.init)).with_values(dict(self.fixed))

    @property
    def _all_keys(self) -> tuple[str, ...]:
        return SYMMETRIC_KEYS if self.symmetric else tuple(f.key for f in FIELDS)

    @property
    def _free(self) -> np.ndarray:
        fixed = {k for key, _ in self.fixed for k in expand_key(key)}
        return np.array([i for i, k in enumerate(self._all_keys) if k not in fixed], dtype=int)

    @property
    def _affine(self) -> tuple[np.ndarray, np.ndarray]:
        """(a, c): the design's normalised coordinate is a x + c for the space's x in [-1, 1]
        (1 and 0 in the free box); computed once per (preset, symmetric)."""
        return _affine_map(self.preset, self.symmetric)

    @property
    def dimension(self) -> int:
        return int(self._free.size)

    @property
    def keys(self) -> tuple[str, ...]:
        """The design field of each coordinate (the L_ twin's for a tied pair)."""
        return tuple(self._all_keys[i] for i in self._free)

    def x0(self) -> np.ndarray:
        """The start: ``init`` (default the base design), with the fixed fields' values, its
        free coordinates, in [-1, 1]: a start on a bound of the space comes back from the
        normalisation up to 2e-16 past it (a design-for answer at the preset's smallest elbow),
        and cma refuses a mean outside its bounds."""
        a, c = self._affine
        full = self._start.normalized(symmetric=self.symmetric)
        return np.clip(((full - c) / a)[self._free], -1.0, 1.0)

    def resolve(self, x: np.ndarray | Sequence[float]) -> tuple[Design, str]:
        """(the design at ``x``, values past [-1, 1] clamped to the bounds, projected onto
        the constraints, its gears kept inside the preset's strength range, "") or (the
        unprojected design, why no projection, or no gear, meets them)."""
        full = self._start.normalized(symmetric=self.symmetric)
        x = np.asarray(x, dtype=float)
        if self.preset == "free":
            full[self._free] = x
        else:
            a, c = self._affine
            full[self._free] = a[self._free] * np.clip(x, -1.0, 1.0) + c[self._free]
        design = Design.from_normalized(full, symmetric=self.symmetric, clip=True)
        if self.fixed:
            design = design.with_values(dict(self.fixed))
        fixed = {k for key, _ in self.fixed for k in expand_key(key)}
        weight_range = None
        if self.preset != "free" and "weight" not in fixed:
            from evo_design.presets import preset_named
            weight_range = preset_named(self.preset).weight_range(design)
            w = min(max(design.weight, weight_range[0]), weight_range[1])
            if w != design.weight:
                design = design.with_values({"weight": w})
        unprojected = design
        if self.constraints:
            from evo_design.constraints import Constraint, project
            design, why = project(design, [Constraint(*c) for c in self.constraints],
                                  fixed=fixed, weight_range=weight_range)
            if why:
                return design, why
        if self.preset != "free":
            from evo_design.presets import preset_named
            design, why = preset_named(self.preset).keep_strength(design, fixed=fixed,
                                                                  symmetric=self.symmetric)
            if why:
                return unprojected, why
        return design, ""

    def design(self, x: np.ndarray | Sequence[float]) -> Design:
        """The design at ``x`` (see ``resolve``)."""
        return self.resolve(x)[0]


def design_from_x(x: np.ndarray | Sequence[float], space: SearchSpace | bool) -> Design:
    """The design at ``x`` in the search space (``True``/``False``: the symmetric half or the
    whole vector, nothing fixed; values past [-1, 1] clamped to the bounds)."""
    if isinstance(space, bool):
        space = SearchSpace(symmetric=space)
    return space.design(x)


def check_fixed(fixed) -> tuple[tuple[str, float], ...]:
    """``fixed`` ((key, value) pairs or a mapping) as a sorted tuple of pairs, every key a
    design field (``--set``'s keys) and every value inside its bounds (``DesignError`` names
    the field otherwise)."""
    pairs = tuple(sorted((str(k), float(v)) for k, v in (fixed.items() if isinstance(fixed, dict)
                                                         else fixed)))
    Design.default().with_values(dict(pairs))
    return pairs


def check_constraints(constraints) -> tuple[tuple[str, float, float], ...]:
    """``constraints`` (Constraints or (property, low, high) triples) as a tuple of triples in
    ``PROPERTIES`` order, each checked (``OptionError`` names a bad one)."""
    from evo_design.constraints import PROPERTIES, Constraint
    checked = [c if isinstance(c, Constraint) else Constraint(str(c[0]), float(c[1]), float(c[2]))
               for c in constraints]
    if len({c.prop for c in checked}) < len(checked):
        raise SettingError("a property is constrained twice")
    return tuple((c.prop, c.low, c.high) for c in sorted(checked, key=lambda c: PROPERTIES.index(c.prop)))


def check_shared_settings(config: Any) -> None:
    """Check (and normalise in place) the settings every method's config shares: objective,
    keep_weight, budget (>= 1 control step), fixed and init fields (sorted, inside the
    bounds), and the constraints merged under the preset's (``presets.Preset.merged``)."""
    from evo_design.objectives import check_objective
    from evo_design.presets import preset_named
    check_objective(config.objective)
    check_keep_weight(config.keep_weight)
    if config.budget < 1:
        raise SettingError(f"budget must be >= 1 control step, got {config.budget}")
    config.fixed = check_fixed(config.fixed)
    config.init = check_fixed(config.init)
    config.constraints = check_constraints(preset_named(config.preset).merged(config.constraints))


def check_keep_weight(weight: float) -> None:
    if not (math.isfinite(weight) and weight >= 0.0):
        raise SettingError(f"keep_weight must be a finite number >= 0, got {weight}")


def search_clips(clips: Sequence[Clip], keep_clips: Sequence[Clip], keep_weight: float) -> list[Clip]:
    """The clips every design is evaluated on: the targets, then the keep clips (checked
    against ``keep_weight``: keep clips without a weight would spend budget for nothing)."""
    clips, keep = list(clips), list(keep_clips)
    if not clips:
        raise SettingError("a search needs at least one target clip")
    if bool(keep) != (keep_weight > 0):
        raise SettingError(f"keep clips ({len(keep)}) and keep_weight ({keep_weight}) go together: "
                         "give both or neither")
    short = [c.name for c in clips + keep if c.n_frames < 2]
    if short:           # a one-frame clip costs no steps: the budget would never run out
        raise SettingError(f"search clips need >= 2 frames to be imitated; too short: {short[:5]}")
    return clips + keep


def scorer(config: Any, n_target: int) -> Callable[..., Evaluation]:
    """``score_design`` with a search's ``objective`` and ``keep_weight`` bound (any method's
    config): (index, generation, steps, x, row) -> Evaluation, the row's first ``n_target``
    pairs the targets'."""
    return lambda *a: score_design(*a, config.objective, n_target=n_target,
                                   keep_weight=config.keep_weight)


def score_design(index: int, generation: int, steps: int, x: np.ndarray, row: Sequence[PairResult],
                 objective: str, *, n_target: int | None = None,
                 keep_weight: float = 0.0) -> Evaluation:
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
                      keep_success=keep["success_rate"] if keep else math.nan,
                      ret=s["return"])


# ---- the state file -------------------------------------------------------------------------
def save_state(path: Path, state: dict) -> None:
    """Pickle ``state`` to ``path`` through a temporary file, so a kill leaves the old one."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(state, fh)
    os.replace(tmp, path)


def read_state(path: Path) -> Any:
    """The unpickled contents of a state file, read by ``state_pickle.StateUnpickler``, which
    admits only the project's, numpy's, cma's and ribs' classes on its allow-list and calls
    nothing else; ``SearchStateError`` naming the file when it cannot be read, and naming the
    class or call when it would load anything else (nothing it carries has run then)."""
    from evo_design.search.state_pickle import StateUnpickler

    def refuse(what: str) -> SearchStateError:
        return SearchStateError(f"{path}: refused: the search state would load {what}, which "
                                "a search state does not hold (see evo_design/search/"
                                "state_pickle.py); nothing in it was run")
    try:
        with open(path, "rb") as fh:
            return StateUnpickler(fh, path=path, refuse=refuse).load()
    except SearchStateError:
        raise
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError, IndexError,
            KeyError, TypeError, ValueError, OverflowError) as err:
        raise SearchStateError(f"{path}: not a readable search state ({err})") from None


def load_state(path: Path, *, fmt: str, kind: str, config: Any, clips: Sequence[Clip],
               checkpoint: str, keep_clips: Sequence[Clip] = (), judge: Judge | None = None) -> dict:
    """A search's pickled state (``fmt``), checked against this search's judge (with
    ``judge``: ``check_state_judge``), settings, clips and controller so that a resume goes on
    with the same search; ``kind`` names the method in messages."""
    state = read_state(path)
    if not isinstance(state, dict) or state.get("format") != fmt:
        raise SearchStateError(f"{path}: not an evo-design {kind} search state")
    if judge is not None:
        check_state_judge(path, state, judge)
    saved = state["config"]
    defaults = {**{f.name: f.default for f in fields(config)},   # settings newer than the
                **SETTINGS_BEFORE_THEY_EXISTED}                    # state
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
    elif state["checkpoint"] != str(checkpoint):    # a state that records no digest
        raise SearchStateError(f"{path}: the saved search used controller {state['checkpoint']}, "
                               f"this one {checkpoint}")
    return state


def check_state_judge(path: Path, state: dict, judge: Judge) -> None:
    """``SearchStateError`` naming each field that differs when the saved search was scored
    by another judge than ``judge`` (``evo_design.judge``), or when it records none (a state
    saved before states recorded it: what scored it cannot be checked)."""
    record = state.get("judge")
    if record is None:
        raise SearchStateError(unjudged(str(path)))
    try:
        stored = Judge.from_record(record, source=str(path))
    except JudgeError as err:
        raise SearchStateError(str(err)) from None
    message = judge_mismatch(f"{path} (the saved search)", stored, judge)
    if message:
        raise SearchStateError(message)


def checkpoint_digest(path: str | Path) -> str:
    """sha256 of the controller file: what a search's saved state checks on resume (the
    judge's own digest, ``evo_design.judge.file_digest``)."""
    return file_digest(path)


def check_frozen(checkpoint: str | Path, state: dict) -> None:
    """Raise when the controller file no longer has the sha256 the search started with: a
    search's judge must not change under it (a state that records no digest: no check)."""
    digest = state.get("checkpoint_sha256")
    if digest is not None and checkpoint_digest(checkpoint) != digest:
        raise RuntimeError(f"{checkpoint} changed during the search: the controller must stay "
                           "frozen")


def resolve_all(space: SearchSpace, xs: Sequence[np.ndarray], evaluator: Any) -> list[tuple[Design, str]]:
    """``space.resolve`` of every point: in the evaluator's workers (``Evaluator.map``) when
    the space has constraints to project onto (each measures the body, ~50 ms), else here."""
    run = getattr(evaluator, "map", None)
    if run is not None and space.constraints:
        return run(space.resolve, list(xs))
    return [space.resolve(x) for x in xs]


# ---- the loop's bookkeeping -----------------------------------------------------------------
class SearchRun:
    """One session of a search: its clips and cost per design, the state (new or resumed),
    the history, the budget and the wall-clock, shared by every method's loop.

    ``state`` is the dict pickled to ``state_path``; ``history`` is its list of Evaluations.
    """

    def __init__(self, clips: Sequence[Clip], *, evaluator: Evaluator, config: Any,
                 state_path: str | Path, keep_clips: Sequence[Clip] = (),
                 on_result: Callable[[PairResult], None] | None = None) -> None:
        self.clips, self.keep_clips = list(clips), list(keep_clips)
        self.scored = search_clips(self.clips, self.keep_clips, config.keep_weight)
        self.config = config
        self.evaluator = evaluator
        self.on_result = on_result
        self.state_path = Path(state_path)
        self.checkpoint = str(evaluator.config.checkpoint)
        self._judge: Judge | None = getattr(evaluator, "judge", None)   # what scores it
        self.cost = sum(c.n_frames - 1 for c in self.scored)    # control steps per design
        self.score = scorer(config, len(self.clips))
        self.state: dict = {}
        self._t_start = time.perf_counter()

    def open(self, *, resume: bool, fmt: str, kind: str,
             new: Callable[[], dict]) -> dict:
        """The saved state with ``resume`` (when one is saved), else a new one: the header
        every method keeps (format, settings, clips, controller, the evaluator's judge) and
        what ``new()`` adds, saved at once. A state saved where a new search would start is
        refused, and so is one saved under another judge (or none) on resume."""
        if resume and self.state_path.exists():
            self.state = load_state(self.state_path, fmt=fmt, kind=kind, config=self.config,
                                    clips=self.clips, checkpoint=self.checkpoint,
                                    keep_clips=self.keep_clips, judge=self._judge)
            return self.state
        if self.state_path.exists():
            raise SearchStateError(f"{self.state_path}: a search is saved here; resume it or "
                                   "start in another folder")
        header = {"format": fmt, "config": asdict(self.config),
                  "clips": [c.name for c in self.clips],
                  "keep_clips": [c.name for c in self.keep_clips], "checkpoint": self.checkpoint,
                  "checkpoint_sha256": checkpoint_digest(self.checkpoint)}
        if self._judge is not None:
            header["judge"] = self._judge.record()
        self.state = {**header, **new(), "generation": 0, "history": [], "seconds": 0.0}
        save_state(self.state_path, self.state)
        return self.state

    @property
    def history(self) -> list[Evaluation]:
        return self.state["history"]

    @property
    def spent(self) -> int:
        """Control steps spent so far (0 before the base design)."""
        history = self.state.get("history")
        return history[-1].steps if history else 0

    def fits(self, designs: int) -> bool:
        """Whether ``designs`` more evaluations stay within the budget."""
        return self.spent + designs * self.cost <= self.config.budget

    def seconds(self) -> float:
        """Wall-clock over every session of the search so far."""
        return self.state["seconds"] + time.perf_counter() - self._t_start

    def save(self, **updates: Any) -> None:
        """Update the state with ``updates`` and save it, with the wall-clock so far."""
        self.state.update(updates)
        save_state(self.state_path, {**self.state, "seconds": self.seconds()})

    def evaluate(self, xs: Sequence[np.ndarray], generation: int) -> list[Evaluation]:
        """Score the designs at ``xs`` (one evaluator call), append them to the history, each
        charged ``cost`` control steps, and return their Evaluations."""
        space = SearchSpace.of(self.config)
        xs = [np.asarray(x, dtype=float) for x in xs]
        resolved = resolve_all(space, xs, self.evaluator)
        feasible = [d for d, why in resolved if not why]
        rows = iter(self.evaluator.evaluate(feasible, self.scored, on_result=self.on_result)
                    if feasible else [])
        grid = [next(rows) if not why else self._infeasible(d, why) for d, why in resolved]
        for x, (design, _), row in zip(xs, resolved, grid):
            e = self.score(len(self.history), generation, self.spent + self.cost, x, row)
            e.values = [float(v) for v in design.array()]
            self.history.append(e)
        return self.history[len(self.history) - len(xs):]

    def _infeasible(self, design: Design, why: str) -> list[PairResult]:
        """The row of a design no projection fits the constraints: every pair failed with
        ``why``, not simulated, kept in the evaluator's store like any other result (the
        budget charges it as a design)."""
        from evo_design.evaluator import design_key, failed_result
        key = design_key(design)
        row = [failed_result(key, clip, why) for clip in self.scored]
        store = getattr(self.evaluator, "store", None)
        for r in row:
            if store is not None and (key, r.clip) not in store:
                store.add(r)
            if self.on_result is not None:
                self.on_result(r)
        return row

    def result(self, cls: type = SearchResult, *, stop: str, popsize: int,
               **extra: Any) -> Any:
        """The search's ``cls`` result, the best design the one with the highest objective
        (the earliest of equals) among the feasible ones, after checking the controller
        stayed frozen."""
        check_frozen(self.checkpoint, self.state)
        history = self.history
        best = best_evaluation(history)
        return cls(best=SearchSpace.of(self.config).design(np.array(best.x)),
                   best_objective=best.objective, base_objective=history[0].objective,
                   history=history, steps=history[-1].steps,
                   generations=self.state["generation"], stop=stop, seconds=self.seconds(),
                   popsize=popsize, dimension=len(self.state["x0"]), **extra)


def best_evaluation(history: Sequence[Evaluation]) -> Evaluation:
    """The feasible evaluation with the highest objective (the earliest of equals)."""
    feasible = [e for e in history if not e.error.startswith(INFEASIBLE)]
    if not feasible:
        raise SettingError("no design the search scored meets the constraints; widen them")
    return max(feasible, key=lambda e: (e.objective, -e.index))


def evaluation_values(e: Evaluation, space: SearchSpace | bool) -> list[float]:
    """The field values of ``e``'s design: kept from when it was scored, else resolved from
    its ``x`` once and kept (resolving projects onto the constraints, which measures the
    body: ~40 ms, too slow to repeat for a whole history every generation)."""
    if e.values is None:
        e.values = [float(v) for v in design_from_x(np.array(e.x), space).array()]
    return e.values


def write_history_csv(path: str | Path, history: Sequence[Evaluation], *,
                      space: SearchSpace | bool) -> None:
    """One row per evaluated design: its scores, the best objective so far, and every design
    field's value (``FIELDS`` keys, as ``evo-design body --set`` takes them)."""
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
            values = evaluation_values(e, space)
            w.writerow([e.index, e.generation, e.steps, f"{e.objective:.6g}", f"{best:.6g}",
                        f"{e.success_rate:.4g}", f"{e.mpjpe:.4g}", f"{e.mpjpe_g:.4g}",
                        f"{e.accel:.4g}", e.errors, e.error, f"{e.keep_return:.6g}",
                        f"{e.keep_success:.4g}"] + [f"{v:.6g}" for v in values])
    os.replace(tmp, path)
