"""One entry point for every motion format: a file -> a retargeted 30 Hz ``Clip``.

The format is chosen by extension and confirmed by content (DeepMimic ``.txt``/``.json``, BVH,
ASF/AMC, AMASS ``.npz``; an ``.npz`` that is already one of our clips loads as it is). Frame
rate: ``fps`` overrides the file's; otherwise the file's own rate, except for the one known wrong
header (the cgspeed CMU conversions' 120 Hz for trials captured at 60), by
``controller.motion.rate.capture_rate``. The clip's ``meta`` says which rate was used and why
(``fps_source``) and how its rest pose was found (``rest_pose``, ``controller.motion.rest_pose``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from bodies import Humanoid
from controller.motion.categories import category_for
from controller.motion.clip import CONTROL_FPS, Clip, resample
from controller.motion.contacts import plant_feet
from controller.motion.foot_ik import restore_ankles
from controller.motion.hinge_speed import HingeSpeedReport, limit_hinge_speed
from controller.motion.joint_limits import project_to_limits
from controller.motion.rate import capture_rate
from controller.motion.kinematics import ground
from controller.motion.retarget import default_body, retarget
from controller.motion.scene import scene_meta
from controller.motion.self_contact import CleaningReport, clean_self_contact
from controller.motion.source import MotionFormatError, NotMotionFile, SourceMotion, read_npz

IMPORTER_VERSION = 22
"""Bumped whenever an importer changes, so cached clips are re-imported."""

MAX_CLIP_SECONDS = 3600.0
"""The longest clip imported: an hour (a longer one is a wrong frame rate, e.g. a duration of
1e6 s a frame, and would take gigabytes once resampled to 30 Hz)."""

MOTION_SUFFIXES = (".txt", ".json", ".bvh", ".amc", ".npz")
_NOT_MOTION_SUFFIXES = (".md", ".csv", ".tsv", ".asf", ".pdf", ".png", ".jpg", ".html", ".py",
                        ".xml", ".stl", ".obj", ".mat", ".zip")
_NOT_MOTION_STEMS = ("readme", "license", "licence", "copying", "source", "notice", "authors")


@dataclass(frozen=True)
class ImportOptions:
    """fps: override of the capture rate (frames per second); asf: the skeleton for AMC files;
    project_limits: clamp poses into the skeleton's joint limits (``controller.motion.joint_limits``;
    off only to measure the raw retarget); clean_contacts: move poses out of self-interpenetration
    on the body (``controller.motion.self_contact``; off by default until the controller is
    trained on cleaned references)."""

    fps: float | None = None
    asf: str | None = None
    project_limits: bool = True
    clean_contacts: bool = False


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
        from controller.motion.formats.deepmimic import read_deepmimic
        return read_deepmimic(path)
    if suffix == ".bvh":
        from controller.motion.formats.bvh import read_bvh
        return read_bvh(path)
    if suffix == ".amc":
        from controller.motion.formats.asf_amc import read_amc
        return read_amc(path, asf=options.asf)
    from controller.motion.formats.amass import read_amass
    return read_amass(path)


def _is_clip_npz(path: Path) -> bool:
    try:
        return {"rot", "root_pos", "fps"} <= set(read_npz(path))
    except MotionFormatError:
        return False


def import_clip(path: str | Path, *, options: ImportOptions = ImportOptions(),
                body: Humanoid | None = None) -> Clip:
    """Read, retarget onto ``body`` (default: the base design) and resample to 30 Hz."""
    path = Path(path)
    if path.suffix.lower() == ".npz" and path.is_file() and _is_clip_npz(path):
        try:
            return Clip.load(path)
        except (KeyError, ValueError, TypeError, IndexError) as err:
            raise MotionFormatError(path, f"a broken clip file ({err})") from None
    motion = read_source(path, options=options)
    if options.fps is not None and not (np.isfinite(options.fps) and options.fps > 0):
        raise MotionFormatError(path, f"frame rate {options.fps!r} is not positive")
    fps, fps_source, rate_warnings = capture_rate(motion, override=options.fps)
    motion.fps = float(fps)
    motion.warnings = list(motion.warnings) + rate_warnings
    seconds = (motion.n_frames - 1) / motion.fps
    if seconds > MAX_CLIP_SECONDS:      # resampled to 30 Hz it would not fit in memory
        raise MotionFormatError(path, f"{motion.n_frames} frames at {fps:g} frames per second "
                                f"last {seconds:.3g} s, more than {MAX_CLIP_SECONDS:g} s: is the "
                                "frame rate right?")
    body = default_body() if body is None else body
    clip = retarget(motion, category=category_for(motion.name, hint=motion.category_hint), body=body)
    clip = resample(clip, CONTROL_FPS)
    if options.project_limits:
        raw = clip
        clip, cost = project_to_limits(raw, body)
        if cost.frames_changed:
            clip = restore_ankles(raw, clip, body)
    # resampling and the projection move the lowest point; then standing feet go on the floor
    clip = plant_feet(ground(clip, body), body)
    meta = {**clip.meta, "format": motion.fmt, "fps_source": fps_source,
            "rest_pose": dict(motion.rest_pose)}
    if options.clean_contacts:
        clip, cleaning, speed = clean_contacts(clip, body)
        meta["self_contact"] = asdict(cleaning)
        meta["hinge_speed"] = asdict(speed)
    meta.update(scene_meta(clip, body))     # standing on something: kept out of the splits
    return replace(clip, source_fps=float(fps), meta=meta)


def clean_contacts(clip: Clip, body: Humanoid) -> tuple[Clip, CleaningReport, HingeSpeedReport]:
    """The import's last step under ``clean_contacts``: an imported clip's hinges slowed to
    what a joint can follow (``hinge_speed.limit_hinge_speed``), moved out of
    self-interpenetration and the floor on ``body``, sliding feet lifted off it
    (``self_contact.clean_self_contact``, standing feet held), grounded and its standing feet
    planted again; planting lowers the frames between standing ones, so the contacts are
    cleaned once more after it, standing feet held where planting put them. ``motion check
    --clean-contacts`` applies the same step to the clips as imported."""
    slowed, speed = limit_hinge_speed(clip, body)
    cleaned, report = clean_self_contact(slowed, body)
    if not (report.frames_changed or speed.frames_changed):
        return clip, report, speed
    again, last = clean_self_contact(plant_feet(ground(cleaned, body), body), body)
    return again, replace(report, max_depth_after_m=last.max_depth_after_m), speed
