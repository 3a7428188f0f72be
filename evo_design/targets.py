"""Which clips a design search and its before/after check use.

A search has three sets of clips, all looked up in one motion library (the one the frozen
controller was trained on unless told otherwise):

- the targets: clip names, motion files or folders, or every clip of a category;
- the test split: the checkpoint's held-out clips (unmirrored), on which base and found body
  are compared afterwards to see whether the found body kept general motion;
- the keep clips: a few short training-split clips, one per category in turn, whose return the
  objective may add (``keep_weight``) so that the search itself keeps general motion.

Every function takes plain values (no command-line namespace). Files that fail to import are
reported through ``warn`` (default: a ``failed: ...`` line on stderr) and the rest go on.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable, Sequence

from bodies.errors import InputError

MOTION_SUFFIXES = (".bvh", ".amc", ".npz", ".txt", ".json", ".list")
"""Suffixes that mark a clip spec as a path rather than a clip name."""


class TargetError(InputError):
    """The clips asked for cannot be chosen (no training split to keep clips from, a count out
    of range); the message names the setting."""


def _stderr(message: str) -> None:
    print(message, file=sys.stderr)


def _report_failed(report, warn: Callable[[str], None]) -> None:
    for _path, message in report.failed:
        warn(f"failed: {message}")


def resolve_clip(spec: str, *, library_dir: str | None = None, options=None):
    """A clip from a motion or clip file path, or a name in a library (default: built-in);
    ``NAME_mirror`` is the mirrored copy of clip ``NAME``; imported with ``options`` (an
    ``ImportOptions``; default: as imported)."""
    from controller.motion.importing import ImportOptions, import_clip
    from controller.motion.library import MotionLibrary, base_name
    from controller.motion.clip import mirror

    options = options or ImportOptions()
    if Path(spec).is_file():
        return import_clip(spec, options=options)
    if "/" in spec or Path(spec).suffix:
        from controller.motion.source import MotionFormatError
        raise MotionFormatError(spec, "no such file (and not a clip name)")
    library, _ = MotionLibrary.load(None if library_dir is None else [library_dir], options=options)
    if spec.endswith("_mirror"):
        return mirror(library[base_name(spec)])
    return library[spec]


def search_library(info: dict, library_dir: str | None, *, include_scene: bool = False,
                   warn: Callable[[str], None] = _stderr):
    """The library clip names and categories are looked up in: ``library_dir``, else the one
    the checkpoint was trained on (``info["motions"]``; ``../shared/motions`` when it records
    none), else the built-in clips; mirrored copies included (``NAME_mirror``); its scene clips
    out of its splits unless ``include_scene``; imported as the controller's references were
    (cleaned when it trained on cleaned ones: ``reference_options``)."""
    from controller.checkpoint import reference_options
    from controller.motion.library import MotionLibrary
    if library_dir is not None:
        paths = [library_dir]
    else:
        from controller.motion.library import default_motion_paths
        paths = info.get("motions") or default_motion_paths()
    library, report = MotionLibrary.load(paths, mirrored=True, jobs=2, include_scene=include_scene,
                                         options=reference_options(info))
    _report_failed(report, warn)
    return library


def test_split(info: dict, limit: int | None, *, include_scene: bool = False,
               warn: Callable[[str], None] = _stderr) -> list:
    """The checkpoint's test split (``info["split"]``; unmirrored clips, by name; scene clips
    left out unless ``include_scene``), the first ``limit`` of them (``None``: all; 0: none)."""
    split = info.get("split") or {}
    if not split or limit == 0:
        return []
    library = (_test_library(info, split, warn, include_scene)
               or search_library(info, None, include_scene=include_scene, warn=warn))
    split = library.stored_split(split)
    names = [n for n in library.names() if split.get(n) == "test" and not library[n].mirrored]
    return [library[n] for n in names[:limit]]


def _test_library(info: dict, split: dict, warn: Callable[[str], None], include_scene: bool):
    """Only the files of the training library that hold test-split clips (a file's clip is
    named after its stem), so a search does not import the whole library for its check; None
    when they do not hold every test clip (then the caller loads the whole library)."""
    from controller.checkpoint import reference_options
    from controller.motion.library import MotionLibrary, default_motion_paths, expand_paths
    wanted = {n for n, s in split.items() if s == "test" and not n.endswith("_mirror")}
    files = [f for f in expand_paths(info.get("motions") or default_motion_paths())
             if f.stem in wanted]
    if not files:
        return None
    library, report = MotionLibrary.load(files, jobs=2, include_scene=include_scene,
                                         options=reference_options(info))
    if not wanted <= set(library.clips):
        return None
    _report_failed(report, warn)
    return library


test_split.__test__ = False    # a function of the package, not a test for pytest to collect


def keep_clips(info: dict, *, keep_weight: float, count: int, targets: Sequence = (),
               include_scene: bool = False, warn: Callable[[str], None] = _stderr) -> list:
    """With ``keep_weight`` > 0: ``count`` training-split clips (unmirrored; ``targets``, and
    scene clips unless ``include_scene``, left out) that stand for general motion, as the test split does: round-robin over the training
    split's categories, the most common first, the shortest clip of each (ties by name), so a
    design costs few extra control steps. ``[]`` when ``keep_weight`` <= 0."""
    if keep_weight <= 0:
        return []
    if count < 1:
        raise TargetError(f"--keep-clips must be >= 1 with --keep-weight, got {count}")
    library = search_library(info, None, include_scene=include_scene, warn=warn)
    split = library.stored_split(info.get("split") or {})
    skip = {t.name for t in targets}
    by_cat: dict[str, list] = {}
    for name in library.names():
        c = library[name]
        if not c.mirrored and split.get(name) == "train" and name not in skip:
            by_cat.setdefault(c.category, []).append(c)
    if not by_cat:
        raise TargetError("--keep-weight: the checkpoint records no training split to keep "
                          "clips from")
    queues = [sorted(v, key=lambda c: (c.n_frames, c.name))
              for _, v in sorted(by_cat.items(), key=lambda kv: (-len(kv[1]), kv[0]))]
    picked = []
    while len(picked) < count and any(queues):
        for q in queues:
            if q and len(picked) < count:
                picked.append(q.pop(0))
    return picked


def clip_specs(specs: Sequence[str], lookup: Callable[[str], object], *,
               warn: Callable[[str], None] = _stderr, options=None) -> list:
    """Clips from names (``lookup(name)``, called only for a name) and paths (files or
    folders, imported with ``options``, an ``ImportOptions``; default: as imported); the first
    clip of each name, in order."""
    from controller.motion.importing import ImportOptions
    from controller.motion.library import import_paths
    from controller.motion.source import MotionFormatError
    clips = []
    for spec in specs:
        if Path(spec).exists():
            report = import_paths([spec], jobs=2, options=options or ImportOptions())
            _report_failed(report, warn)
            if not report.clips:
                raise MotionFormatError(spec, "no motion clips found there")
            clips += report.clips
        elif "/" in spec or Path(spec).suffix in MOTION_SUFFIXES:
            raise MotionFormatError(spec, "no such file or folder (and not a clip name)")
        else:
            clips.append(lookup(spec))
    seen: dict[str, object] = {}
    for c in clips:
        seen.setdefault(c.name, c)
    return list(seen.values())


def named_clip(info: dict, spec: str, *, library_dir: str | None = None,
               warn: Callable[[str], None] = _stderr,
               library: Callable[[], object] | None = None):
    """One clip, as a search names it: a motion file, or a name (``NAME_mirror``: the mirrored
    copy) in ``library_dir``, else in the checkpoint's training library. Only the files named
    like the clip are imported when they hold it (a clip is named after its file's stem), so
    one clip does not cost the whole library's import (cold, 450 s on two cores); else the
    whole library is searched (``library()``, default :func:`lazy_library`'s). Imported as the
    controller's references were (``reference_options``)."""
    from controller.motion.clip import mirror
    from controller.checkpoint import reference_options
    from controller.motion.library import MotionLibrary, base_name, default_motion_paths, expand_paths
    if Path(spec).exists() or "/" in spec or Path(spec).suffix in MOTION_SUFFIXES:
        return clip_specs([spec], lambda name: None, warn=warn, options=reference_options(info))[0]
    stem = base_name(spec)
    paths = [library_dir] if library_dir is not None else (info.get("motions") or default_motion_paths())
    files = [f for f in expand_paths(paths) if f.stem == stem]
    if files:
        library, report = MotionLibrary.load(files, mirrored=False, options=reference_options(info))
        _report_failed(report, warn)
        if stem in library.clips:
            return mirror(library[stem]) if spec != stem else library[stem]
    return (library or lazy_library(info, library_dir, warn=warn))()[spec]


def lazy_library(info: dict, library_dir: str | None, *, include_scene: bool = False,
                 warn: Callable[[str], None] = _stderr) -> Callable[[], object]:
    """A function returning :func:`search_library`, loaded on its first call and kept."""
    cache: dict = {}

    def library():
        if "lib" not in cache:
            cache["lib"] = search_library(info, library_dir, include_scene=include_scene, warn=warn)
        return cache["lib"]

    return library


def target_clips(info: dict, *, specs: Sequence[str] | None, category: str | None,
                 library_dir: str | None, mirrored: bool, include_scene: bool = False,
                 warn: Callable[[str], None] = _stderr) -> list:
    """A search's target clips: every clip of ``category`` (its mirrored copies only with
    ``mirrored``; its scene clips only with ``include_scene``, else each left out with a
    warning), else the clips ``specs`` name (:func:`clip_specs`; a scene clip named is kept,
    with a warning that no body can do it on a floor)."""
    from controller.motion.scene import is_scene, scene_of
    library = lazy_library(info, library_dir, include_scene=include_scene, warn=warn)
    if category:
        clips = library().category(category)
        if not mirrored:
            clips = [c for c in clips if not c.mirrored]
        scene = [c.name for c in clips if is_scene(c)]
        if scene and not include_scene:
            clips = [c for c in clips if c.name not in scene]
            warn(f"left out scene clip(s) of {category!r}: {', '.join(scene)} (they stand on "
                 "something that is not the floor; --include-scene keeps them)")
            if not clips:
                raise TargetError(f"category {category!r} has only scene clips ({', '.join(scene)}); "
                                  "--include-scene searches them")
        return clips
    from controller.checkpoint import reference_options
    clips = clip_specs(specs or (), lambda name: named_clip(info, name, library_dir=library_dir,
                                                            warn=warn, library=library), warn=warn,
                       options=reference_options(info))
    for c in clips:
        if is_scene(c):
            warn(f"{c.name} is a scene clip: it stands on something that is not the floor "
                 f"for {scene_of(c)['high_stretch_s']:.1f} s, which no body can do on a "
                 "floor; searching it as asked")
    return clips
