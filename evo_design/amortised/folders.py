"""Reading finished answers for the design model's measurements: ``design-for`` folders and
search folders, one target clip each (the zero-shot table, warm against cold start, the
amortised model against one search per clip: ``scripts/zero_shot.py``, ``warm_start.py``,
``amortised_vs_search.py``).

Costs are control steps, as a search's budget counts them: a design scored on a clip costs the
clip's frames - 1 (read off the folder's result store); an infeasible design is not simulated
and costs nothing.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

__all__ = ["DesignForAnswer", "SearchAnswer", "read_design_for", "read_search", "target_clip"]


def _result(folder: Path) -> dict:
    path = Path(folder) / "result.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path}: missing (not a finished search or design-for folder)") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err})") from None


def target_clip(folder: Path, doc: dict | None = None) -> str:
    """The single target clip a search or design-for folder was run on."""
    doc = _result(folder) if doc is None else doc
    run = doc.get("search") or doc.get("design_for")
    if not run:
        raise ValueError(f"{folder}/result.json: neither a search nor a design-for result")
    clips = run["clips"]
    if len(clips) != 1:
        raise ValueError(f"{folder}: {len(clips)} target clips; one per folder expected")
    return clips[0]


def design_cost(folder: Path, clip: str) -> int:
    """Control steps one design costs on ``clip`` (its frames - 1), from the result store."""
    with open(Path(folder) / "evaluations.jsonl") as fh:
        for line in fh:
            row = json.loads(line)
            if row["clip"] == clip:
                return int(row["steps"])
    raise ValueError(f"{folder}/evaluations.jsonl: no evaluation of {clip}")


@dataclass(frozen=True)
class DesignForAnswer:
    """One ``design-for`` folder: the base body and the best of the K designs on its clip."""

    folder: Path
    clip: str
    base_success: float
    base_mpjpe: float           # mm
    success: float              # the best design's
    mpjpe: float                # mm
    samples: int                # K
    ran: int                    # designs simulated (feasible)
    succeeding: int             # designs that succeed on the clip
    first_success_steps: int | None   # steps to the first succeeding design, in K's order
    steps: int                  # steps of all K
    height_m: float             # the best body's
    mass_kg: float
    seen: bool | None           # the model trained on this clip (None: not recorded)
    model: str


def read_design_for(folder: Path) -> DesignForAnswer:
    folder = Path(folder)
    doc = _result(folder)
    if "design_for" not in doc:
        raise ValueError(f"{folder}/result.json: not a design-for result")
    clip = target_clip(folder, doc)
    cost = design_cost(folder, clip)
    with open(folder / "designs.csv") as fh:
        rows = list(csv.DictReader(fh))
    ran, first, succeeding = 0, None, 0
    for r in rows:
        if r["error"]:
            continue
        ran += 1
        if float(r["success_rate"]) >= 1.0:
            succeeding += 1
            first = ran * cost if first is None else first
    best = next(r for r in rows if int(r["index"]) == int(doc["design_for"]["best_index"]))
    seen = doc["design_for"].get("targets_trained_on")
    return DesignForAnswer(
        folder=folder, clip=clip, base_success=doc["base"]["target"]["success_rate"],
        base_mpjpe=doc["base"]["target"]["mpjpe"], success=doc["best"]["target"]["success_rate"],
        mpjpe=doc["best"]["target"]["mpjpe"], samples=len(rows), ran=ran, succeeding=succeeding,
        first_success_steps=first, steps=ran * cost, height_m=float(best["height_m"]),
        mass_kg=float(best["mass_kg"]), seen=None if seen is None else clip in seen,
        model=doc["design_for"]["model"])


@dataclass(frozen=True)
class SearchAnswer:
    """One search folder: its best on its clip and the steps at each design of its history."""

    folder: Path
    clip: str
    success: float
    mpjpe: float                # mm
    steps: int                  # the search's spent control steps
    history: tuple              # (steps after the design, it succeeds on the clip), in order
    best_mpjpe: tuple = ()      # (steps after the design, MPJPE in mm of the best so far by
                                #  the search's score), in order; failed designs never best

    @property
    def first_success_steps(self) -> int | None:
        """Control steps at the first design that succeeds on the clip; None if none does."""
        return next((s for s, ok in self.history if ok), None)


def read_search(folder: Path) -> SearchAnswer:
    folder = Path(folder)
    doc = _result(folder)
    if "search" not in doc:
        raise ValueError(f"{folder}/result.json: not a search result")
    with open(folder / "history.csv") as fh:
        rows = list(csv.DictReader(fh))
    history = tuple((int(r["steps"]), float(r["success_rate"]) >= 1.0) for r in rows)
    best, track = -math.inf, []
    for r in rows:
        score, mpjpe = float(r["objective"]), float(r["mpjpe"])
        if not r["error"] and math.isfinite(score) and math.isfinite(mpjpe) and score > best:
            best, current = score, mpjpe
            track.append((int(r["steps"]), current))
    return SearchAnswer(folder=folder, clip=target_clip(folder, doc),
                        success=doc["best"]["target"]["success_rate"],
                        mpjpe=doc["best"]["target"]["mpjpe"], steps=int(doc["search"]["steps"]),
                        history=history, best_mpjpe=tuple(track))
