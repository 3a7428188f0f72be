"""The motion library: clips from folders, file lists or index files, with categories, a
deterministic train/validation/test split (scene clips set apart), mirrored copies and a cache of
imported clips.

A folder import reports each broken file and goes on with the rest; files that are not motion
(READMEs, licences, ASF skeletons, CSV indexes, the DeepMimic character file) are skipped.
"""
from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from bodies.errors import InputError
from controller.motion.clip import Clip, mirror
from controller.motion.importing import IMPORTER_VERSION, ImportOptions, import_clip, not_motion_reason
from controller.motion.retarget import RETARGET_VERSION, default_body
from controller.motion.scene import is_scene
from controller.motion.source import MotionFormatError, NotMotionFile

TEST_FRACTION = 0.1
VAL_FRACTION = 0.1
SPLITS = ("train", "val", "test", "scene")
INDEX_SUFFIXES = (".list", ".index")
DEFAULT_CACHE = Path.home() / ".cache" / "evo-design" / "clips"


class ClipNotFound(InputError, KeyError):
    """A clip name or category the library does not hold (a ``KeyError`` too, as a lookup)."""

    def __str__(self) -> str:            # the message, not KeyError's repr of it
        return str(self.args[0]) if self.args else ""


def builtin_motion_files() -> list[Path]:
    """The DeepMimic clips that the ``pybullet`` wheel ships (15 files)."""
    import pybullet_data

    return sorted((Path(pybullet_data.getDataPath()) / "data" / "motions").glob("humanoid3d_*.txt"))


def default_motion_paths() -> list[str]:
    """The library the project trains and evaluates on: ``../shared/motions`` beside the
    checkout when it is there (its DeepMimic folder holds the built-in clips too, same names),
    else the built-in clips."""
    shared = Path(__file__).resolve().parents[3] / "shared" / "motions"
    return [str(shared)] if shared.is_dir() else [str(p) for p in builtin_motion_files()]


def base_name(name: str) -> str:
    return name[: -len("_mirror")] if name.endswith("_mirror") else name


def _hash(text: str) -> str:
    return hashlib.sha1(text.encode()).hexdigest()


def assign_splits(clips: Sequence[Clip], *, test_fraction: float = TEST_FRACTION,
                  val_fraction: float = VAL_FRACTION) -> dict[str, str]:
    """name -> "train" | "val" | "test": per category of n originals, ranked by a hash of their
    names (deterministic, independent of order), the first round(test_fraction x n) go to test
    and the next round(val_fraction x n) to val (the validation split every choice of what to
    ship is made on; the test split is measured once per shipped model); a mirrored copy
    follows its original. The test split is the one assigned before the validation split
    existed: val comes out of the training clips."""
    by_cat: dict[str, set[str]] = {}
    for c in clips:
        by_cat.setdefault(c.category, set()).add(base_name(c.name))
    side: dict[str, str] = {}
    for names in by_cat.values():
        ranked = sorted(names, key=lambda n: (_hash(n), n))
        n_test = int(np.floor(test_fraction * len(ranked) + 0.5))
        n_val = int(np.floor(val_fraction * len(ranked) + 0.5))
        side.update({n: "test" for n in ranked[:n_test]})
        side.update({n: "val" for n in ranked[n_test:n_test + n_val]})
    return {c.name: side.get(base_name(c.name), "train") for c in clips}


def expand_paths(paths: Iterable[str | Path]) -> list[Path]:
    """Files from folders (recursively, sorted), plain files, and index files (one path per
    line, relative to the index, ``#`` comments)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(f for f in p.rglob("*") if f.is_file())
        elif p.suffix.lower() in INDEX_SUFFIXES and p.is_file():
            for line in p.read_text().splitlines():
                line = line.split("#", 1)[0].strip()
                if line:
                    q = Path(line)
                    out += expand_paths([q if q.is_absolute() else p.parent / q])
        else:
            out.append(p)
    return out


def _code_signature(root: Path | None = None) -> str:
    """A hash of the motion sub-package's code (every module under ``root``, default
    ``controller/motion``, found by walking it, with its path), so an edit anywhere in the
    import pipeline, or a new module, re-imports even where nobody bumped ``IMPORTER_VERSION``."""
    h = hashlib.sha1()
    here = Path(__file__).resolve().parent if root is None else Path(root)
    for path in sorted(here.rglob("*.py")):
        h.update(path.relative_to(here).as_posix().encode() + b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()


_IMPORTER_CODE_SIG = _code_signature()


class ClipCache:
    """Imported clips as ``.npz``, keyed by the source bytes (and its ASF), the importer and
    retargeter versions, the options, the base body and its hinge orders and limits, so any
    change re-imports."""

    def __init__(self, root: str | Path | None = DEFAULT_CACHE) -> None:
        self.root = Path(root) if root else None
        self._body_sig: str | None = None

    def _key(self, path: Path, options: ImportOptions) -> str:
        if self._body_sig is None:
            from bodies.skeleton import HINGE_ORDER, JOINT_LIMITS_DEG
            h = hashlib.sha1(np.round(default_body().geometry.joints, 9).tobytes())
            # the retargeter reads the hinge orders and limits (the twists it picks)
            h.update(repr(sorted(HINGE_ORDER.items())).encode())
            h.update(repr(sorted(JOINT_LIMITS_DEG.items())).encode())
            self._body_sig = h.hexdigest()
        h = hashlib.sha1()
        h.update(path.read_bytes())
        if path.suffix.lower() == ".amc":
            from controller.motion.formats.asf_amc import find_asf
            try:
                asf, _ = find_asf(path, options.asf)
                h.update(Path(asf).read_bytes())
            except (MotionFormatError, OSError):
                pass
        h.update(_IMPORTER_CODE_SIG.encode())
        h.update(f"{IMPORTER_VERSION}/{RETARGET_VERSION}/{options.fps}/{options.project_limits}/"
                 f"{self._body_sig}".encode())
        if options.clean_contacts:
            h.update(b"/clean_contacts")
        return h.hexdigest()[:16]

    def load(self, path: Path, options: ImportOptions) -> Clip:
        if self.root is None:
            return import_clip(path, options=options)
        entry = self.root / f"{path.stem}-{self._key(path, options)}.npz"
        if entry.is_file():
            try:
                # the key is the content: an identical file elsewhere shares the entry
                return replace(Clip.load(entry), source=str(path))
            except (OSError, ValueError, KeyError):
                entry.unlink(missing_ok=True)
        clip = import_clip(path, options=options)
        self.root.mkdir(parents=True, exist_ok=True)
        # a name of its own per writer: processes importing the same file at once (training
        # workers, a search) each rename a whole file into place, the last one winning
        fd, tmp = tempfile.mkstemp(dir=self.root, prefix=f".{path.stem}-", suffix=".npz")
        os.close(fd)
        try:
            clip.save(tmp)
            os.replace(tmp, entry)
        finally:
            Path(tmp).unlink(missing_ok=True)
        return clip


@dataclass
class ImportReport:
    clips: list[Clip] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)   # (file, error message)
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (file, reason)
    renamed: list[tuple[str, str]] = field(default_factory=list)  # (file, its clip's new name)

    def summary(self) -> dict:
        """Counts, categories, the rates' sources (``fps_source`` kinds), the clips whose rate
        is not their file's own (the CMU table's or the AMC default, with why), how the rest
        poses were found (``rest_pose`` sources), the clips whose rest is guessed and the
        renamed files."""
        from controller.motion.rate import rate_kind

        rests = [c.meta.get("rest_pose", {}) for c in self.clips]
        return {"imported": len(self.clips), "failed": len(self.failed), "skipped": len(self.skipped),
                "categories": dict(sorted(Counter(c.category for c in self.clips).items())),
                "fps_sources": dict(sorted(Counter(rate_kind(c.meta.get("fps_source", "unknown"))
                                                   for c in self.clips).items())),
                "rest_pose_sources": dict(sorted(Counter(r.get("source", "unknown")
                                                         for r in rests).items())),
                "fps_corrected": {c.name: c.meta["fps_source"] for c in self.clips
                                  if rate_kind(c.meta.get("fps_source", "")) in ("cmu-table", "default")},
                "rest_guessed": sorted(c.name for c in self.clips if rest_guessed(c)),
                "renamed": {f: name for f, name in self.renamed}}


def rest_guessed(clip: Clip) -> bool:
    """Whether the clip's rest pose was guessed from a motion frame (``rest_pose.stand``: a
    motion frame taken as the rest, or offsets laid out from a frame that does not stand)."""
    rest = clip.meta.get("rest_pose", {})
    return rest.get("source") == "motion frame" or bool(rest.get("guessed", False))


def unique_names(sources: Sequence[str | Path], names: Sequence[str] | None = None) -> list[str]:
    """One clip name per source file, all different: its name (``names``, default the file's
    stem; a clip file's own name, which may differ from its file's), and where files share a
    name, each qualified by as few of its folders as tell them apart (``indian/04.bvh``,
    ``martial/04.bvh`` -> ``indian_04``, ``martial_04``), a number added where even the whole
    path does not (``_2``, ``_3``). A name no other file has is kept."""
    paths = [Path(s) for s in sources]
    names = [p.stem for p in paths] if names is None else list(names)
    if len(names) != len(paths):
        raise ValueError(f"{len(names)} names for {len(paths)} files")
    for stem in sorted({n for n, k in Counter(names).items() if k > 1}):
        group = [i for i, n in enumerate(names) if n == stem]
        deepest = max(len(paths[i].parent.parts) for i in group)
        for depth in range(1, deepest + 1):
            cand = ["_".join([*paths[i].parent.parts[-depth:], stem]).lstrip("/") or stem for i in group]
            if len(set(cand)) == len(cand):
                break
        for i, name in zip(group, cand):
            names[i] = name
    used: set[str] = set()
    out = []
    for n in names:
        m, k = n, 2
        while m in used:        # a whole path repeated, or a qualified name that is another stem
            m, k = f"{n}_{k}", k + 1
        used.add(m)
        out.append(m)
    return out


def _load_one(path: Path, options: ImportOptions, cache_root: str | None):
    try:
        return "ok", ClipCache(cache_root).load(path, options)
    except NotMotionFile as err:
        return "skipped", str(err)
    except MotionFormatError as err:
        return "failed", str(err)
    except Exception as err:  # noqa: BLE001 - an importer bug on one odd file must not stop
        # the import of a whole folder (or a training run's library): that file fails
        return "failed", f"{path}: cannot import ({type(err).__name__}: {str(err)[:200]})"


def import_paths(paths: Iterable[str | Path], *, options: ImportOptions = ImportOptions(),
                 cache: str | Path | None = DEFAULT_CACHE, jobs: int = 1,
                 progress: bool = False) -> ImportReport:
    """Import every motion file under ``paths``; broken files are reported, not raised."""
    files = expand_paths(paths)
    report = ImportReport()
    todo = []
    for f in files:
        if not f.exists():
            report.failed.append((str(f), f"{f}: no such file or folder"))
            continue
        reason = not_motion_reason(f)
        if reason:
            report.skipped.append((str(f), reason))
        else:
            todo.append(f)
    seen: set[Path] = set()
    todo = [f for f in todo if not (f.resolve() in seen or seen.add(f.resolve()))]  # each file once
    cache_root = str(cache) if cache else None
    if jobs > 1 and len(todo) > 8:
        from joblib import Parallel, delayed

        results = Parallel(n_jobs=jobs, backend="loky")(
            delayed(_load_one)(f, options, cache_root) for f in todo)
    else:
        results = []
        for k, f in enumerate(todo):
            results.append(_load_one(f, options, cache_root))
            if progress:
                print(f"\r{k + 1}/{len(todo)} {f.name[:50]:50s}", end="", file=sys.stderr, flush=True)
        if progress and todo:
            print(file=sys.stderr)
    ok = [(f, value.name) for f, (status, value) in zip(todo, results) if status == "ok"]
    names = dict(zip((f for f, _ in ok), unique_names([f for f, _ in ok], [n for _, n in ok])))
    for f, (status, value) in zip(todo, results):
        if status == "ok":
            if names[f] != value.name:
                value = replace(value, name=names[f])
                report.renamed.append((str(f), names[f]))
            report.clips.append(value)
        elif status == "skipped":
            report.skipped.append((str(f), value))
        else:
            report.failed.append((str(f), value))
    return report


class MotionLibrary:
    """Clips by name, with categories and the split: "train", "val", "test", or "scene" for a clip
    that stands on something that is not the floor (``controller.motion.scene``), kept out of
    training and testing unless ``include_scene`` (then it takes its train/val/test place).
    The assignment is made over every clip, scene clips too, so keeping them out moves no
    other clip between the splits."""

    def __init__(self, clips: Iterable[Clip], *, mirrored: bool = False,
                 include_scene: bool = False) -> None:
        clips = list(clips)
        if mirrored:
            clips += [mirror(c) for c in clips if not c.mirrored]
        self.clips: dict[str, Clip] = {}
        for c in clips:
            if c.name in self.clips:
                raise ValueError(f"two clips are named {c.name!r} ({self.clips[c.name].source} and {c.source})")
            self.clips[c.name] = c
        self.include_scene = include_scene
        self.split = self.stored_split(assign_splits(list(self.clips.values())))

    @classmethod
    def load(cls, paths: Iterable[str | Path] | None = None, *, mirrored: bool = False,
             options: ImportOptions = ImportOptions(), cache: str | Path | None = DEFAULT_CACHE,
             jobs: int = 1, include_scene: bool = False) -> tuple["MotionLibrary", ImportReport]:
        """From folders, files or index files (default: the built-in DeepMimic clips)."""
        report = import_paths(builtin_motion_files() if paths is None else paths, options=options,
                              cache=cache, jobs=jobs)
        return cls(report.clips, mirrored=mirrored, include_scene=include_scene), report

    def stored_split(self, split: Mapping[str, str]) -> dict[str, str]:
        """A split as this library keeps it: ``split`` (its own, or one recorded elsewhere,
        such as a checkpoint's ``info["split"]``) with the library's scene clips marked
        "scene", unless it includes them."""
        out = dict(split)
        if not self.include_scene:
            out.update({name: "scene" for name in out
                        if name in self.clips and is_scene(self.clips[name])})
        return out

    def scene_names(self) -> list[str]:
        """The library's scene clips (whether or not it includes them in its splits)."""
        return sorted(n for n, c in self.clips.items() if is_scene(c))

    def __len__(self) -> int:
        return len(self.clips)

    def __getitem__(self, name: str) -> Clip:
        try:
            return self.clips[name]
        except KeyError:
            raise ClipNotFound(f"no clip named {name!r}; the library has {sorted(self.clips)[:10]}"
                           f"{' ...' if len(self.clips) > 10 else ''}") from None

    def categories(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {}
        for c in self.clips.values():
            out.setdefault(c.category, []).append(c.name)
        return {k: sorted(v) for k, v in sorted(out.items())}

    def category(self, name: str) -> list[Clip]:
        cats = self.categories()
        if name not in cats:
            raise ClipNotFound(f"no clips in category {name!r}; categories: {sorted(cats)}")
        return [self.clips[n] for n in cats[name]]

    def names(self, split: str | None = None) -> list[str]:
        """Clip names, sorted: all (``None``) or those of a split ("train", "val", "test",
        "scene")."""
        if split not in (None, *SPLITS):
            raise ValueError(f"split must be one of {', '.join(map(repr, SPLITS))}, got {split!r}")
        return sorted(n for n in self.clips if split is None or self.split[n] == split)
