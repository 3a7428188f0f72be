"""One entry point for every motion format: a file -> a retargeted 30 Hz ``Clip``.

The format is chosen by extension and confirmed by content (DeepMimic ``.txt``/``.json``, BVH,
ASF/AMC, AMASS ``.npz``; an ``.npz`` that is already one of our clips loads as it is). Frame
rate: ``fps`` overrides the file's; a file named like a CMU trial takes the true capture rate
from ``data/cmu_trials.csv``; otherwise the file's own rate.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bodies import Humanoid
from controller.categories import category_for, cmu_fps
from controller.clip import CONTROL_FPS, Clip, resample
from controller.contacts import plant_feet
from controller.kinematics import ground
from controller.retarget import default_body, retarget
from controller.source import MotionFormatError, NotMotionFile, SourceMotion

IMPORTER_VERSION = 12
"""Bumped whenever an importer changes, so cached clips are re-imported."""

MOTION_SUFFIXES = (".txt", ".json", ".bvh", ".amc", ".npz")
_NOT_MOTION_SUFFIXES = (".md", ".csv", ".tsv", ".asf", ".pdf", ".png", ".jpg", ".html", ".py",
                        ".xml", ".stl", ".obj", ".mat", ".zip")
_NOT_MOTION_STEMS = ("readme", "license", "licence", "copying", "source", "notice", "authors")


@dataclass(frozen=True)
class ImportOptions:
    """fps: override of the capture rate (frames per second); asf: the skeleton for AMC files."""

    fps: float | None = None
    asf: str | None = None


def not_motion_reason(path: Path) -> str | None:
    """Why ``path`` is not a motion file by its name alone (None: it may be one)."""
    name = path.name.lower()
    if path.suffix.lower() in _NOT_MOTION_SUFFIXES:
        return f"{path.suffix} files are not motion"
    if any(name.startswith(s) for s in _NOT_MOTION_STEMS):
        return "documentation or licence"
    if path.suffix.lower() not in MOTION_SUFFIXES:
        return f"unknown extension {path.suffix or '(none)'}"
    return None


def _looks_like_json(path: Path) -> bool:
    with open(path, "rb") as fh:
        head = fh.read(256).lstrip()
    return head.startswith(b"{")


def read_source(path: str | Path, *, options: ImportOptions = ImportOptions()) -> SourceMotion:
    """The file as a ``SourceMotion``. Raises ``NotMotionFile`` for files to skip and
    ``MotionFormatError`` (naming the file, and the line or frame) for broken motion files."""
    path = Path(path)
    reason = not_motion_reason(path)
    if reason:
        raise NotMotionFile(f"{path}: {reason}")
    if not path.is_file():
        raise MotionFormatError(path, "no such file")
    suffix = path.suffix.lower()
    if suffix in (".txt", ".json"):
        if not _looks_like_json(path):
            raise NotMotionFile(f"{path}: a text file that is not DeepMimic JSON")
        from controller.deepmimic import read_deepmimic
        return read_deepmimic(path)
    if suffix == ".bvh":
        from controller.bvh import read_bvh
        return read_bvh(path)
    if suffix == ".amc":
        from controller.asf_amc import read_amc
        return read_amc(path, asf=options.asf)
    from controller.amass import read_amass
    return read_amass(path)


def _is_clip_npz(path: Path) -> bool:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {"rot", "root_pos", "fps"} <= set(z.files)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError):
        return False


def import_clip(path: str | Path, *, options: ImportOptions = ImportOptions(),
                body: Humanoid | None = None) -> Clip:
    """Read, retarget onto ``body`` (default: the base design) and resample to 30 Hz."""
    path = Path(path)
    if path.suffix.lower() == ".npz" and path.is_file() and _is_clip_npz(path):
        try:
            return Clip.load(path)
        except (KeyError, ValueError) as err:
            raise MotionFormatError(path, f"a broken clip file ({err})") from None
    motion = read_source(path, options=options)
    fps = options.fps or cmu_fps(motion.name) or motion.fps
    if not np.isfinite(fps) or fps <= 0:
        raise MotionFormatError(path, f"frame rate {fps!r} is not positive")
    motion.fps = float(fps)
    body = default_body() if body is None else body
    clip = retarget(motion, category=category_for(motion.name, hint=motion.category_hint), body=body)
    # resampling can move the lowest point; then standing feet are put on the floor
    clip = plant_feet(ground(resample(clip, CONTROL_FPS), body), body)
    return replace(clip, source_fps=float(fps), meta={**clip.meta, "format": motion.fmt})
