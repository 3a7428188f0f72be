"""The judge of a score: everything besides the design and the clip that a pair's numbers
depend on. Every store of scores records it (a search's state, the evaluator's result store,
``evaluate --out``), so that resuming or reusing them under another judge is refused, naming
each field that differs.

A pair's result (``evo_design.evaluator.PairResult``) is one rollout of the frozen controller;
besides the design and the clip it depends on exactly these (``Judge``'s fields):

- the controller file, by content (its SHA-256: weights, observation statistics and the
  environment it runs in, termination distance and reward weights included);
- the residual-force mode the rollouts run with (``--rfc``; default the controller's own);
- the references: the clips as imported or cleaned (``--references``; default as the
  controller trained on them, ``controller.checkpoint.reference_options``);
- the position units: errors and the failure distance in base-body heights (``relative``, the
  search's default) or in metres (``absolute``, ``--absolute-positions``);
- the importer that made the references (``controller.motion.importing.IMPORTER_VERSION``,
  bumped whenever an import changes what a file becomes: a rate or rest-pose rule, a
  retargeting step), since a clip is matched by its name.

Not in it, because a stored pair does not depend on them: the objective (a function of the
stored pair, applied when it is read; a search checks it with its other settings), the preset,
the constraints and the fixed fields (which designs are scored, not how), the workers and the
task size (a pair's numbers do not depend on its batch: tested).

Stores written before the judge was recorded are refused: what scored them cannot be told
from them. ``--rescore`` starts over in place, the old files kept beside under a name that
says when they were set aside (``set_aside``).
"""
from __future__ import annotations

import hashlib
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Mapping

from bodies.errors import InputError

RESCORE_HINT = ("give the settings that scored them, another output, or --rescore to score "
                "afresh (the old files are kept aside)")
"""What a refused resume or reuse can do instead, ending every judge error."""


class JudgeError(InputError):
    """A judge record that is not one (the message names where it was read)."""


def file_digest(path: str | Path) -> str:
    """sha256 of a file's content, read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class Judge:
    """What scores a pair, besides the design and the clip (see the module's docstring)."""

    controller_sha256: str   # sha256 of the controller checkpoint file
    rfc: str                 # residual-force mode of the rollouts (controller.sim.rfc)
    references: str          # the clips as "imported" or "cleaned" (ImportOptions.clean_contacts)
    positions: str           # position errors in "relative" (base-body heights) or "absolute" units
    importer: str            # IMPORTER_VERSION of the import that made the references

    def __post_init__(self) -> None:
        if self.references not in ("imported", "cleaned"):
            raise JudgeError(f"references must be 'imported' or 'cleaned', got {self.references!r}")
        if self.positions not in ("relative", "absolute"):
            raise JudgeError(f"positions must be 'relative' or 'absolute', got {self.positions!r}")

    @classmethod
    def of(cls, *, checkpoint: str | Path, rfc: str, clean_contacts: bool,
           relative_positions: bool) -> "Judge":
        """The judge of rollouts of the controller in ``checkpoint`` (read for its digest) on
        references made by this code's importer."""
        from controller.motion.importing import IMPORTER_VERSION
        return cls(controller_sha256=file_digest(checkpoint), rfc=str(rfc),
                   references="cleaned" if clean_contacts else "imported",
                   positions="relative" if relative_positions else "absolute",
                   importer=str(IMPORTER_VERSION))

    def record(self) -> dict[str, str]:
        """The judge as plain strings, as every store writes it."""
        return asdict(self)

    @classmethod
    def from_record(cls, record: Any, *, source: str) -> "Judge":
        """The judge a store recorded; ``JudgeError`` naming ``source`` when it is not one."""
        names = [f.name for f in fields(cls)]
        if (not isinstance(record, Mapping) or sorted(record) != sorted(names)
                or not all(isinstance(record[n], str) for n in names)):
            raise JudgeError(f"{source}: not a judge record (expected the strings {names}, "
                             f"got {record!r:.200})")
        return cls(**{n: record[n] for n in names})

    def differences(self, now: "Judge") -> list[str]:
        """Each field where ``now`` differs from this (stored) judge: "field: stored vs now"."""
        out = []
        for f in fields(self):
            stored, current = getattr(self, f.name), getattr(now, f.name)
            if stored != current:
                out.append(f"{f.name}: {_shown(stored)} stored vs {_shown(current)} now")
        return out


def _shown(value: str) -> str:
    return repr(value[:16] + "...") if len(value) == 64 else repr(value)


def judge_mismatch(source: str, stored: Judge, now: Judge) -> str | None:
    """The message refusing scores in ``source`` that ``stored`` judged when ``now`` would
    (None when they are the same judge)."""
    diff = stored.differences(now)
    if not diff:
        return None
    return (f"{source}: scored by another judge than this run's ({'; '.join(diff)}); "
            + RESCORE_HINT)


def unjudged(source: str) -> str:
    """The message refusing scores in ``source`` that record no judge (written before)."""
    return (f"{source}: written before scores recorded their judge (controller, references, "
            "position units, rfc, importer), so what scored them cannot be checked; " + RESCORE_HINT)


def set_aside(path: str | Path) -> Path | None:
    """Rename the file or folder ``path`` to ``NAME.rescored-YYYYmmddTHHMMSSZ`` beside it
    (before the suffix for a file: ``results.rescored-...csv``; ``-2``, ``-3`` ... when taken)
    and return the new path; None when nothing is there. Nothing is deleted."""
    path = Path(path)
    if not path.exists():
        return None
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    stem, suffix = (path.stem, path.suffix) if path.is_file() else (path.name, "")
    for n in range(1, 1000):
        target = path.with_name(f"{stem}.rescored-{stamp}{'' if n == 1 else f'-{n}'}{suffix}")
        if not target.exists():
            path.rename(target)
            return target
    raise JudgeError(f"{path}: could not find a free name to set it aside")
