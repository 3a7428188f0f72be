"""MAP-Elites over body descriptors: several distinct bodies for the target clips, not one.

A quality-diversity search (pyribs, ``ribs``). Every design is scored as in every method
(``evo_design.search.common``: the objective, the budget in control steps, the history) and
described by two figures measured without a build (``bodies.measures``): its standing height
(m) and its mass (kg). A grid over those two (``cells``, default 10 x 10) keeps in each cell
its best design, the cell's elite; the search's answer is the whole archive, and its best
elite is the ``best`` the other methods report.

The grid's ranges come from the search's constraints (its preset merged with ``--constrain``):
``height_m``'s range; ``mass_kg``'s, or else ``bmi``'s times the height range squared (the
human preset: 1.40-1.95 m, BMI 17-35 -> 33.3-133.1 kg, of which the BMI band is a wedge);
a property nothing constrains (``--preset free``) gets ``FREE_RANGES``.

The search starts from the start design (the base body), evaluated first, then asks each
batch of ``emitters`` emitters of one kind (``EMITTERS``):

* ``es``: CMA-ME (``EvolutionStrategyEmitter``): CMA-ES from the start, step ``sigma0``,
  its samples clipped to [-1, 1] (ribs's bounds resample, which never ends for a mean on a
  bound: the base body's zero joint friction is one) and ranked by what they do to the archive (new cells first, then
  improved ones, by how much), the parents those that were added; an emitter that adds nothing
  in a batch restarts from a random elite.
* ``iso``: MAP-Elites with the iso+line operator (``IsoLineEmitter``): a random elite plus
  Gaussian noise (``sigma0`` / 3) plus a step (``LINE_SIGMA`` x a standard normal) along the
  line to another random elite, clipped to [-1, 1].

A design that cannot meet the constraints (``SearchSpace.resolve``'s reason) is scored as the
other methods score it (history, store, budget) and never enters the archive; nor does one
measured outside the grid (possible only where ``FREE_RANGES`` bound it). ribs's ``Scheduler``
adds every solution it is told of to its archive, so a batch is asked and told here as the
scheduler does it, the excluded designs told to their emitters as not added and ranked below
every design the archive saw.

Resumable: after every ask and every tell the archive, the emitters (ribs draws from the
generators they and the archive hold, not numpy's global one, so pickling them saves the random
state), the pending batch and the history are pickled to ``state_path``; with the evaluator's
store a resumed search repeats no finished evaluation and ends where an uninterrupted one does.
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from bodies import FIELDS, Design
from bodies.measures import measure
from controller.motion.clip import Clip
from evo_design.errors import SettingError
from evo_design.evaluator import Evaluator, PairResult
from evo_design.search.common import (DEFAULT_BUDGET, DEFAULT_PRESET, DEFAULT_SYMMETRIC,
                                      Evaluation, INFEASIBLE, SearchResult,
                                      SearchRun, SearchSpace, check_shared_settings,
                                      evaluation_values)

__all__ = ["DESCRIPTORS", "EMITTERS", "Elite", "MapElitesConfig", "MapElitesResult",
           "STATE_FORMAT", "descriptor_ranges", "map_elites_search", "shown_elites",
           "write_archive_csv"]
STATE_FORMAT = "evo-design map-elites state 1"

DESCRIPTORS = ("height_m", "mass_kg")
"""What a cell of the grid tells apart: standing height (m) and mass (kg)."""

EMITTERS = ("es", "iso")
"""The emitter kinds (see the module docstring)."""

FREE_RANGES = {"height_m": (0.6, 2.6), "mass_kg": (10.0, 300.0)}
"""A descriptor's range where no constraint bounds it (m, kg): wider than the bodies the free
design box gave any search so far (0.85-1.95 m, 25-130 kg)."""

LINE_SIGMA = 0.2
"""The iso+line operator's step along the line between two elites (ribs's default), a
fraction of their distance."""

_SHUT_OUT = -1e30
"""The improvement an excluded design is told with: below any design the archive saw."""


@dataclass
class MapElitesConfig:
    budget: int = DEFAULT_BUDGET   # control steps (a pair costs the clip's frames - 1)
    sigma0: float = 0.3            # es: CMA-ES's initial step; iso: 3 x the noise; normalised units
    popsize: int | None = None     # designs per emitter per batch (es: 4 + 3 ln(dimension); iso: 16)
    emitter: str = "es"            # the emitters' kind: EMITTERS
    emitters: int = 3              # emitters asked each batch
    cells: tuple[int, int] = (10, 10)  # the grid's cells along height and along mass
    symmetric: bool = DEFAULT_SYMMETRIC  # the symmetric half (R_ fields tied to L_; default)
    seed: int = 0                  # seeds the archive's and the emitters' generators
    objective: str = "episode"     # a pair's score: objectives.OBJECTIVES
    keep_weight: float = 0.0       # weight of the keep clips' return beside the targets'
    fixed: tuple[tuple[str, float], ...] = ()  # (key, value) fields left out of the search
    constraints: tuple[tuple[str, float, float], ...] = ()  # (property, low, high) on the body
    preset: str = DEFAULT_PRESET   # the ranges a body may take: presets.PRESET_NAMES (human)
    init: tuple[tuple[str, float], ...] = ()  # the start's (key, value) fields (): the base body

    def __post_init__(self) -> None:
        check_shared_settings(self)
        if self.emitter not in EMITTERS:
            raise SettingError(f"emitter must be one of {EMITTERS}, got {self.emitter!r}")
        if not self.sigma0 > 0:
            raise SettingError(f"sigma0 must be > 0, got {self.sigma0}")
        if self.popsize is not None and self.popsize < 2:
            raise SettingError(f"popsize must be >= 2, got {self.popsize}")
        if self.emitters < 1:
            raise SettingError(f"emitters must be >= 1, got {self.emitters}")
        self.cells = tuple(int(c) for c in self.cells)
        if len(self.cells) != len(DESCRIPTORS) or min(self.cells) < 1:
            raise SettingError(f"cells must be {len(DESCRIPTORS)} counts >= 1 (height, mass), "
                               f"got {self.cells}")

    @classmethod
    def from_options(cls, *, budget: int, popsize: int | None, sigma0: float, symmetric: bool,
                     seed: int, objective: str, keep_weight: float,
                     fixed: tuple[tuple[str, float], ...] = (),
                     constraints: tuple[tuple[str, float, float], ...] = (),
                     preset: str = DEFAULT_PRESET, init: tuple[tuple[str, float], ...] = (),
                     emitter: str = "es", emitters: int = 3,
                     cells: tuple[int, int] = (10, 10)) -> "MapElitesConfig":
        """The settings from the options every search method shares (``search.METHODS``) and
        this method's own (``emitter``, ``emitters``, ``cells``)."""
        return cls(budget=budget, sigma0=sigma0, popsize=popsize, symmetric=symmetric,
                   seed=seed, objective=objective, keep_weight=keep_weight, fixed=fixed,
                   constraints=constraints, preset=preset, init=init, emitter=emitter,
                   emitters=emitters, cells=tuple(cells))


def descriptor_ranges(constraints: Sequence[tuple[str, float, float]]
                      ) -> tuple[tuple[float, float], tuple[float, float]]:
    """((low, high) height in m, (low, high) mass in kg) of the grid under ``constraints``
    ((property, low, high) triples, ``evo_design.constraints``; see the module docstring)."""
    given = {p: (lo, hi) for p, lo, hi in constraints}
    height = given.get("height_m", FREE_RANGES["height_m"])
    if "mass_kg" in given:
        mass = given["mass_kg"]
    elif "bmi" in given:
        mass = (given["bmi"][0] * height[0] ** 2, given["bmi"][1] * height[1] ** 2)
    else:
        mass = FREE_RANGES["mass_kg"]
    return (float(height[0]), float(height[1])), (float(mass[0]), float(mass[1]))


@dataclass
class Elite:
    """One cell's best design."""

    cell: tuple[int, int]      # its (height, mass) cell, counted from the low ends
    height_m: float            # standing height, m (bodies.measures)
    mass_kg: float             # mass, kg
    evaluation: Evaluation     # its scores and search-space coordinates (a history row)

    @property
    def succeeds(self) -> bool:
        """Whether it imitates every target clip successfully."""
        return self.evaluation.success_rate >= 1.0


@dataclass
class MapElitesResult(SearchResult):
    elites: list[Elite] = field(default_factory=list)  # the archive, best objective first
    ranges: tuple[tuple[float, float], ...] = ()       # the grid's (low, high) per descriptor
    cells: tuple[int, ...] = ()                        # its cells per descriptor
    emitter: str = "es"                                # the emitters' kind


def _archive(config: MapElitesConfig, dimension: int, ranges, seeds):
    from ribs.archives import GridArchive
    return GridArchive(solution_dim=dimension, dims=list(config.cells), ranges=list(ranges),
                       seed=int(seeds[0]), extra_fields={"evaluation": ((), np.int64)})


def _emitters(config: MapElitesConfig, archive, x0: np.ndarray, seeds) -> list:
    from ribs.emitters import EvolutionStrategyEmitter, IsoLineEmitter
    n = x0.size
    if config.emitter == "es":      # unbounded: ribs resamples out-of-bounds samples, forever
        batch = config.popsize or 4 + int(3 * math.log(n))   # for a mean on a bound
        return [EvolutionStrategyEmitter(archive, x0=x0, sigma0=config.sigma0, ranker="2imp",
                                         selection_rule="filter", restart_rule="no_improvement",
                                         batch_size=batch, seed=int(s))
                for s in seeds]
    bounds = [(-1.0, 1.0)] * n
    return [IsoLineEmitter(archive, iso_sigma=config.sigma0 / 3, line_sigma=LINE_SIGMA, x0=x0,
                           bounds=bounds, batch_size=config.popsize or 16, seed=int(s))
            for s in seeds]


def _describe(space: SearchSpace, xs: Sequence[np.ndarray], scored: Sequence[Evaluation],
              ranges, *, mapper=None) -> tuple[np.ndarray, np.ndarray]:
    """(measures, admitted): each design's (height m, mass kg) and whether it may enter the
    archive (feasible and inside the grid). The designs are the ones scored (their kept
    values); ``mapper`` (the evaluator's ``map``) measures them in its workers."""
    designs = [Design.from_array(np.array(e.values)) if e.values is not None else space.design(x)
               for x, e in zip(xs, scored)]
    bodies = mapper(measure, designs) if mapper is not None else [measure(d) for d in designs]
    measures, admitted = [], []
    for m, e in zip(bodies, scored):
        point = (m.height_m, m.mass_kg)
        measures.append(point)
        admitted.append(not e.error.startswith(INFEASIBLE)
                        and all(lo <= v <= hi for v, (lo, hi) in zip(point, ranges)))
    return np.array(measures, dtype=float), np.array(admitted, dtype=bool)


def _tell(archive, emitters: list, batch: Sequence[np.ndarray], scored: Sequence[Evaluation],
          measures: np.ndarray, admitted: np.ndarray) -> None:
    """Add the admitted designs of ``batch`` to ``archive`` and tell each emitter its own
    (as ``ribs.schedulers.Scheduler.tell`` does, the excluded told as not added, ranked last)."""
    solutions = np.stack(batch)
    objective = np.array([e.objective for e in scored], dtype=float)
    status = np.zeros(len(batch), dtype=np.int32)
    value = np.full(len(batch), _SHUT_OUT)
    if admitted.any():
        info = archive.add(solutions[admitted], objective[admitted], measures[admitted],
                           evaluation=np.array([e.index for e in scored])[admitted])
        status[admitted], value[admitted] = info["status"], info["value"]
    pos = 0
    for emitter in emitters:
        part = slice(pos, pos + emitter.batch_size)
        emitter.tell(solutions[part], objective[part], measures[part],
                     {"status": status[part], "value": value[part]})
        pos = part.stop


def _elites(archive, history: Sequence[Evaluation]) -> list[Elite]:
    """The archive's elites, best objective first (the earliest of equals)."""
    data = archive.data(["index", "measures", "evaluation"])
    elites = []
    for index, (h, m), k in zip(data["index"], data["measures"], data["evaluation"]):
        cell = tuple(int(c) for c in archive.int_to_grid_index(np.array([index]))[0])
        elites.append(Elite(cell=cell, height_m=float(h), mass_kg=float(m),
                            evaluation=history[int(k)]))
    return sorted(elites, key=lambda e: (-e.evaluation.objective, e.evaluation.index))


def map_elites_search(clips: Sequence[Clip], *, evaluator: Evaluator,
                      config: MapElitesConfig | None = None, state_path: str | Path,
                      resume: bool = False, keep_clips: Sequence[Clip] = (),
                      on_start: Callable[[int], None] | None = None,
                      on_result: Callable[[PairResult], None] | None = None,
                      on_generation: Callable[[list[Evaluation]], None] | None = None
                      ) -> MapElitesResult:
    """Run (or, with ``resume``, continue) a MAP-Elites search for ``clips``. ``on_start``
    gets the control steps a resumed search had spent, ``on_result`` every pair as it
    finishes (a resumed batch's stored pairs too), ``on_generation`` the history after a
    batch. ``keep_clips``: general motion whose return counts with ``config.keep_weight``."""
    config = config or MapElitesConfig()
    mapper = getattr(evaluator, "map", None)
    run = SearchRun(clips, evaluator=evaluator, config=config, state_path=state_path,
                    keep_clips=keep_clips, on_result=on_result)
    space = SearchSpace.of(config)
    ranges = descriptor_ranges(config.constraints)

    def new() -> dict:
        x0 = space.x0()
        seeds = np.random.SeedSequence(config.seed).generate_state(1 + config.emitters)
        archive = _archive(config, x0.size, ranges, seeds)
        start = np.clip(x0, -1.0, 1.0)        # the same design (resolve clamps), inside ribs's bounds
        return {"archive": archive, "emitters": _emitters(config, archive, start, seeds[1:]),
                "pending": None, "x0": x0, "ranges": ranges}

    state = run.open(resume=resume, fmt=STATE_FORMAT, kind="MAP-Elites", new=new)
    archive, emitters = state["archive"], state["emitters"]
    popsize = sum(e.batch_size for e in emitters)
    if not run.history and not run.fits(1 + popsize):
        raise SettingError(f"budget {config.budget} control steps is too small: the base design "
                           f"and one batch of {popsize} cost {run.cost * (1 + popsize)} on "
                           "these clips")
    if on_start:
        on_start(run.spent)

    if not run.history:                                  # the start design, evaluated first
        x0 = state["x0"]
        scored = run.evaluate([x0], -1)
        measures, admitted = _describe(space, [x0], scored, ranges, mapper=mapper)
        if not admitted[0]:
            raise SettingError(f"the start design ({measures[0][0]:.3f} m, {measures[0][1]:.1f} kg"
                               f"{', ' + scored[0].error if scored[0].error else ''}) is outside "
                               f"the archive (height {ranges[0][0]:g}-{ranges[0][1]:g} m, mass "
                               f"{ranges[1][0]:g}-{ranges[1][1]:g} kg): start from a design "
                               "inside it (--init) or widen --constrain")
        archive.add(x0[None], [scored[0].objective], measures, evaluation=[scored[0].index])
        run.save()

    while True:
        if state["pending"] is None:
            if not run.fits(popsize):
                break
            pending = [np.clip(np.asarray(x, dtype=float), -1.0, 1.0)   # the es samples'
                       for e in emitters for x in e.ask()]                 # repair: clipping
            run.save(pending=pending)
        pending = state["pending"]
        scored = run.evaluate(pending, state["generation"])
        measures, admitted = _describe(space, pending, scored, ranges, mapper=mapper)
        _tell(archive, emitters, pending, scored, measures, admitted)
        run.save(pending=None, generation=state["generation"] + 1)
        if on_generation:
            on_generation(run.history)

    elites = _elites(archive, run.history)
    result = run.result(MapElitesResult, stop="budget", popsize=popsize, elites=elites,
                        ranges=tuple(ranges), cells=tuple(config.cells), emitter=config.emitter)
    result.best = space.design(np.array(elites[0].evaluation.x))   # the best elite
    result.best_objective = elites[0].evaluation.objective
    return result


def shown_elites(elites: Sequence[Elite], count: int = 8) -> list[Elite]:
    """The elites a picture shows, lowest first: the best succeeding elite of each height
    column, ``count`` of those columns spread evenly over the succeeding heights when there
    are more, topped up with the next best elites (succeeding ones first) when fewer."""
    if count < 1:
        raise SettingError(f"count must be >= 1, got {count}")
    ranked = sorted(elites, key=lambda e: (not e.succeeds, -e.evaluation.objective,
                                           e.evaluation.index))
    columns: dict[int, Elite] = {}
    for e in ranked:
        if e.succeeds:
            columns.setdefault(e.cell[0], e)
    picks = [columns[c] for c in sorted(columns)]
    if len(picks) > count:
        picks = [picks[round(k * (len(picks) - 1) / (count - 1))] for k in range(count)] \
            if count > 1 else picks[:1]
    for e in ranked:
        if len(picks) >= count:
            break
        if e not in picks:
            picks.append(e)
    return sorted(picks, key=lambda e: (e.height_m, e.mass_kg))


def write_archive_csv(path: str | Path, result: MapElitesResult, *, space: SearchSpace) -> None:
    """One row per elite, best first: ``height_m``, ``mass_kg``, ``success_rate``, ``mpjpe``
    (mm), ``return`` (the imitation return on the targets), then ``objective`` (the searched
    score), ``cell_height`` and ``cell_mass`` (its cell), ``index`` (its ``history.csv`` row),
    and every design field's value (``FIELDS`` keys, as ``evo-design body --set`` takes them)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["height_m", "mass_kg", "success_rate", "mpjpe", "return", "objective",
                    "cell_height", "cell_mass", "index"] + [f.key for f in FIELDS])
        for e in result.elites:
            ev = e.evaluation
            values = evaluation_values(ev, space)
            w.writerow([f"{e.height_m:.6g}", f"{e.mass_kg:.6g}", f"{ev.success_rate:.4g}",
                        f"{ev.mpjpe:.4g}", f"{ev.ret:.6g}", f"{ev.objective:.6g}", e.cell[0],
                        e.cell[1], ev.index] + [f"{v:.6g}" for v in values])
    os.replace(tmp, path)
