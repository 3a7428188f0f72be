"""Motion categories from file names and the project's own index files in ``data/``.

``data/categories.csv``: DeepMimic clip names and HDM05 class names -> category.
``data/cmu_trials.csv``: every CMU trial id (``SS_TT``) -> true capture rate and category,
tabulated from the CMU index by ``scripts/make_cmu_table.py``.
"""
from __future__ import annotations

import csv
import functools
import re
from pathlib import Path

DATA = Path(__file__).resolve().parents[2] / "data"
_CMU_NAME = re.compile(r"^(\d{1,3})_(\d{1,3})(?:_.*)?$")
_HDM05_NAME = re.compile(r"^HDM_([a-z]+)_(.+?)_\d{3}(?:_\d+)?$")


@functools.lru_cache(maxsize=1)
def _named() -> dict[tuple[str, str], str]:
    with open(DATA / "categories.csv", newline="") as fh:
        return {(r["source"], r["name"]): r["category"] for r in csv.DictReader(fh)}


@functools.lru_cache(maxsize=1)
def cmu_trials() -> dict[str, tuple[float, str]]:
    """CMU trial id -> (capture rate in frames per second, category)."""
    with open(DATA / "cmu_trials.csv", newline="") as fh:
        return {r["id"]: (float(r["fps"]), r["category"]) for r in csv.DictReader(fh)}


def cmu_trial_id(name: str) -> str | None:
    """``61_05``, ``61_05_scaled``, ``5_6`` -> ``61_05``/``05_06``; other names -> None."""
    m = _CMU_NAME.match(name)
    return f"{int(m.group(1)):02d}_{int(m.group(2)):02d}" if m else None


def cmu_fps(name: str) -> float | None:
    """The true capture rate of a file named like a CMU trial (many conversions carry a wrong
    rate in their header, e.g. the salsa BVHs say 120 but were captured at 60)."""
    trial = cmu_trial_id(name)
    return cmu_trials().get(trial, (None, None))[0] if trial else None


def category_for(name: str, *, hint: str | None = None) -> str:
    """The category of a clip named ``name`` (a file stem): DeepMimic names, HDM05 classes,
    CMU trials, then the importer's hint, else ``other``."""
    named = _named()
    base = name[: -len("_mirror")] if name.endswith("_mirror") else name
    if base.startswith("humanoid3d_"):
        return named.get(("deepmimic", base[len("humanoid3d_"):]), "other")
    m = _HDM05_NAME.match(base)
    if m:
        return named.get(("hdm05", m.group(2)), m.group(2))
    trial = cmu_trial_id(base)
    if trial and trial in cmu_trials():
        return cmu_trials()[trial][1]
    if hint:
        return named.get(("deepmimic", hint)) or named.get(("hdm05", hint)) or hint
    return "other"
