"""Parsimony: after a search (either method), the fields of the found design that buy no
imitation go back to the search's start (the base design, with ``--init`` and ``--fix``).

The objective charges nothing for a field that does nothing, so a search in ~80 dimensions
leaves most of them wherever its random walk took them (the demo's body: 110 of 121 fields
moved). A field has moved as the report counts it (``evo_design.report.MOVED_BAR`` on the
design box's normalised values), here against the start, so that a ``--fix`` field never
counts, and on the design as it is scored: projected onto the constraints, its gears kept in
the preset's strength range (``SearchSpace.resolve``). The pass tries to reset the search
coordinates whose fields moved to the start's, a set at a time, and scores every reset as it
is scored in the search (projected and kept feasible: a reset the projection cannot put inside
the constraints is infeasible and fails). Its first round is the design groups (``beta``,
``weight``, ``height``, ``length``, ``size``, ``density``, ``friction``, ``gear``) and, beside
them, the moved coordinates in four quarters by how far they moved, least first; a set whose
reset loses too much is split in two halves (its less-moved half first), and so on down to
single coordinates. Each round's candidates are scored in one evaluator call (the workers run
them side by side). A reset holds when the design keeps its success rate on the targets and
keeps ``keep`` (default 0.95) of the search's gain over the start: objective >= best - (1 -
keep) (best - start). The resets that held in a round are then taken together when their union
holds too, else one at a time in order of their objectives, each kept only if it still holds;
what was reset leaves the sets still to try.

Why resets failed under constraints (measured on the issue's ``--constrain height_m=1.65:1.95
--fix beta.gender=1`` demo): not infeasibility (every reset was projected inside), but the
objective's roughness. The start there (gender fixed) scores 13.0 against the base body's 5.3,
so 5% of the gain is 0.45 of return, while the reset of a group that does nothing moves the
objective by more (the 8 group resets of the found body: 19.0-21.7 against its 22.0). A pass
then needs more designs to find the resets that hold: its budget is a count of designs
(``designs``, default ``DESIGNS``, at most half the designs the search scored:
``default_designs``), whatever a design costs (a tenth of the search's steps, the old budget,
bought 41 designs on the demo's 49-frame clip and 2 on a 900-frame one). ``steps``, when
given, caps its control steps as well. The pass is deterministic: run again on the same store
it simulates nothing, so a killed search's ``--resume`` repeats it for free.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from bodies import FIELDS, Design
from controller.motion.clip import Clip
from evo_design.evaluator import Evaluator
from evo_design.search.common import Evaluation, SearchSpace, scorer, search_clips

KEEP = 0.95
"""Fraction of the search's gain over the start a reset must keep."""

DESIGNS = 96
"""Designs the pass scores at most by default (``default_designs``)."""

_GROUPS = ("beta", "weight", "height", "length", "size", "density", "friction", "gear")
_QUARTERS = 4
"""The first round's sets by how far their coordinates moved."""

def default_designs(search_designs: int) -> int:
    """The pass's default budget for a search that scored ``search_designs`` designs:
    ``DESIGNS``, at most half as many as the search (a pass never costs more than half the
    search)."""
    return int(min(DESIGNS, max(search_designs, 0) // 2))


@dataclass
class ParsimonyResult:
    x: np.ndarray                    # the found design's coordinates after the pass
    objective: float                 # its objective
    success_rate: float              # its success rate on the targets
    moved_before: int                # search coordinates whose fields moved, before the pass
    moved_after: int                 # and after
    fields_before: int               # design fields moved from the start (fixed ones never)
    fields_after: int                # and after
    steps: int                       # control steps the pass spent
    evaluations: list[Evaluation] = field(default_factory=list)  # every design it scored


def _field_coordinates(space: SearchSpace) -> np.ndarray:
    """(121,) each design field's search coordinate (an R_ field's is its L_ twin's in a
    symmetric space; -1: a fixed field)."""
    of_key = {k: i for i, k in enumerate(space.keys)}
    return np.array([of_key.get(f.key.replace(".R_", ".L_") if space.symmetric else f.key, -1)
                     for f in FIELDS])


def moved_fields(design: Design, start: Design, coordinate: np.ndarray, bar: float) -> np.ndarray:
    """Indices of the design fields of ``design`` (as scored) that moved more than ``bar``
    (the design box's normalised values) from ``start``, fixed fields (``coordinate`` -1)
    left out."""
    far = np.abs(design.normalized() - start.normalized()) > bar
    return np.flatnonzero(far & (coordinate >= 0))


def simplify(x_best: np.ndarray, best: Evaluation, base_objective: float, *,
             space: SearchSpace, evaluator: Evaluator, clips: Sequence[Clip], config,
             keep_clips: Sequence[Clip] = (), designs: int = DESIGNS, steps: int | None = None,
             keep: float = KEEP, on_result: Callable | None = None) -> ParsimonyResult:
    """The pass (see the module docstring) from the search's best design ``x_best`` (its
    ``best`` Evaluation, the start's objective ``base_objective``); ``config`` the search's
    (its objective and keep weight); at most ``designs`` designs and, given, ``steps``
    control steps."""
    from evo_design.report import MOVED_BAR

    if not 0.0 < keep <= 1.0:
        raise ValueError(f"keep must be in (0, 1], got {keep}")
    if designs < 0 or (steps is not None and steps < 0):
        raise ValueError(f"designs and steps must be >= 0, got {designs} and {steps}")
    scored = search_clips(list(clips), list(keep_clips), config.keep_weight)
    cost = sum(c.n_frames - 1 for c in scored)
    score = scorer(config, len(clips))
    x0 = space.x0()
    start = space.design(x0)
    coordinate = _field_coordinates(space)

    def moved(x: np.ndarray) -> tuple[np.ndarray, int]:
        """(the coordinates whose fields moved, the number of fields) at ``x`` as scored."""
        f = moved_fields(space.design(x), start, coordinate, MOVED_BAR)
        return np.unique(coordinate[f]), int(f.size)

    current = np.array(x_best, dtype=float)
    coords, n_fields = moved(current)
    out = ParsimonyResult(x=current, objective=best.objective, success_rate=best.success_rate,
                          moved_before=int(coords.size), moved_after=0, fields_before=n_fields,
                          fields_after=0, steps=0)

    def room() -> int:
        left = designs - len(out.evaluations)
        if steps is not None:
            left = min(left, (steps - out.steps) // cost)
        return max(left, 0)

    def evaluate(xs: list[np.ndarray]) -> list[Evaluation]:
        resolved = [space.resolve(x) for x in xs]
        grid = evaluator.evaluate([d for d, _ in resolved], scored, on_result=on_result)
        rows = []
        for x, (_, why), row in zip(xs, resolved, grid):
            out.steps += cost
            e = score(len(out.evaluations), -2, out.steps, x, row)
            if why:
                e.objective, e.error = 0.0, why
            out.evaluations.append(e)
            rows.append(e)
        return rows

    def holds(e: Evaluation) -> bool:
        return not e.error and e.objective >= threshold and e.success_rate >= best.success_rate

    def reset(x: np.ndarray, coords: np.ndarray) -> np.ndarray:
        y = x.copy()
        y[coords] = x0[coords]
        return y

    def halves(g: np.ndarray) -> list[np.ndarray]:
        return [g[: g.size // 2], g[g.size // 2:]]

    threshold = best.objective - (1.0 - keep) * max(best.objective - base_objective, 0.0)
    queue = _first_round(space, current, x0, coords[current[coords] != x0[coords]])
    while queue:
        n = room()
        if n < 1:
            break
        batch, queue = queue[:n], queue[n:]
        results = evaluate([reset(current, g) for g in batch])
        held = [(e, g) for e, g in zip(results, batch) if holds(e)]
        split = [h for e, g in zip(results, batch) if not holds(e) and g.size > 1
                 for h in halves(g)]
        if held:
            held.sort(key=lambda eg: -eg[0].objective)
            taken: list[np.ndarray] = []

            def take(e: Evaluation, g: np.ndarray) -> None:
                nonlocal current
                current = reset(current, g)
                out.objective, out.success_rate = e.objective, e.success_rate
                taken.append(g)

            union = np.unique(np.concatenate([g for _, g in held]))
            if len(held) > 1 and room() >= 1:
                (e,) = evaluate([reset(current, union)])
                if holds(e):
                    take(e, union)
            if not taken:
                take(*held[0])                 # the best of them held on this very design
                for _, g in held[1:]:          # the others, on what has been taken so far
                    if not np.setdiff1d(g, np.concatenate(taken)).size:
                        continue
                    if room() < 1:
                        break
                    (e,) = evaluate([reset(current, g)])
                    if holds(e):
                        take(e, g)
        # still to try: the sets not yet tried, then the halves of those that lost too
        # much, each less what has been reset since
        rest: list[np.ndarray] = []
        for g in queue + split:
            g = g[current[g] != x0[g]]
            if g.size and not any(np.array_equal(g, h) for h in rest):
                rest.append(g)
        queue = rest
    out.x = current
    coords, n_fields = moved(current)
    out.moved_after, out.fields_after = int(coords.size), n_fields
    return out


def _first_round(space: SearchSpace, x: np.ndarray, x0: np.ndarray,
                 coords: np.ndarray) -> list[np.ndarray]:
    """The first sets to reset: ``coords`` by design group, then in ``_QUARTERS`` sets by how
    far each moved (``|x - x0|``, least first); each set ordered least-moved first, so that
    its first half is the part more likely to buy nothing."""
    if not coords.size:
        return []
    order = coords[np.argsort(np.abs(x[coords] - x0[coords]), kind="stable")]
    keys = space.keys
    groups = [np.array([c for c in order if keys[c].split(".")[0] == g], dtype=int)
              for g in _GROUPS]
    quarters = ([q for q in np.array_split(order, _QUARTERS) if q.size]
                if order.size >= 2 * _QUARTERS else [])
    return [g for g in groups if g.size] + quarters
