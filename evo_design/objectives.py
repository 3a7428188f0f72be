"""What a (design, clip) pair scores to a search: pure functions of its result (an
``evaluator.PairResult``: ``episode_return``, ``ret``, ``success``, ``frames``, ``mpjpe_judged``
in mm), chosen by name from ``OBJECTIVES``. No heavy imports, so the command line can list the
names."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

from evo_design.errors import SettingError

if TYPE_CHECKING:
    from evo_design.evaluator import PairResult

CLOSE_SCALE_MM = 100.0
"""MPJPE (mm) over which the ``close`` objective's bonus falls by a factor e."""


def episode_objective(r: "PairResult") -> float:
    """The imitation return until the first failure (the paper's: its episodes end there)."""
    return r.episode_return


def clip_objective(r: "PairResult") -> float:
    """The imitation return over the whole clip, the body put back where it failed."""
    return r.ret


def close_objective(r: "PairResult") -> float:
    """The episode's return, plus for a pair that gets through the whole clip a bonus of
    ``(frames - 1) * exp(-mpjpe_judged / CLOSE_SCALE_MM)``: at most one per control step, so
    passing outranks getting further, and among passing bodies a closer one ranks higher, its
    error in base-body heights so that a small body is not closer by being small (the return
    alone rewards getting through cleanly, which need not be close)."""
    bonus = 0.0
    if r.success and math.isfinite(r.mpjpe_judged):
        bonus = (r.frames - 1) * math.exp(-r.mpjpe_judged / CLOSE_SCALE_MM)
    return r.episode_return + bonus


OBJECTIVES: dict[str, Callable[["PairResult"], float]] = {
    "episode": episode_objective, "clip": clip_objective, "close": close_objective}
"""What a pair scores to a search, by name: pure functions of its result (``PairResult``)."""


def check_objective(name: str) -> None:
    """``ValueError`` naming the choices unless ``name`` is one of ``OBJECTIVES``."""
    if name not in OBJECTIVES:
        raise SettingError(f"objective must be one of {tuple(OBJECTIVES)}, got {name!r}")
