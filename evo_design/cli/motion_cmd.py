"""``evo-design motion import|list|preview|check``: bring motion files in, list, render and
check clips."""
from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

from evo_design.targets import clip_specs, resolve_clip


def _print_failed(report) -> None:
    for _path, message in report.failed:
        print(f"failed: {message}", file=sys.stderr)


def cmd_motion_import(args: argparse.Namespace) -> int:
    """Import what imports and write it; exit 1 (after the JSON line) when any file failed."""
    from controller.motion.importing import ImportOptions
    from controller.motion.library import import_paths

    report = import_paths(args.paths, options=ImportOptions(fps=args.fps, asf=args.asf,
                                                        project_limits=not args.no_limits,
                                                        clean_contacts=args.clean_contacts),
                          cache=None if args.no_cache else args.cache, jobs=args.jobs,
                          progress=sys.stderr.isatty())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    clips = report.clips
    if args.mirror:
        from controller.motion.clip import mirror
        clips = clips + [mirror(c) for c in clips]
    for path, name in report.renamed:
        print(f"renamed: {path} -> {name}.npz (another file has the name {Path(path).stem})",
              file=sys.stderr)
    written = []
    for clip in clips:
        target = out / f"{clip.name}.npz"
        clash = _clash(target, clip, written)
        if clash:
            report.failed.append((clip.source, f"{clip.source}: not written: {clash}"))
            continue
        clip.save(target)
        written.append(target)
    from controller.motion.library import rest_guessed
    for clip in report.clips:
        if rest_guessed(clip):
            rest = clip.meta["rest_pose"]
            print(f"rest pose guessed: {clip.name} ({clip.source}): {rest.get('source')} from "
                  f"frame {rest.get('frame')}, {rest.get('deg_from_standing', float('nan')):.0f} deg "
                  "from standing", file=sys.stderr)
    _print_failed(report)
    summary = report.summary()
    summary["failed"] = len(report.failed)
    summary["written"] = len(written)
    print(json.dumps(summary))
    if report.failed:
        n = len(report.failed)
        print(f"evo-design motion import: {n} file{'s' if n != 1 else ''} failed: "
              f"{', '.join(path for path, _ in report.failed)}", file=sys.stderr)
        return 1
    return 0


def _clash(target: Path, clip, written: list[Path]) -> str | None:
    """Why ``clip`` must not be written to ``target`` (None: it may): nothing is overwritten
    but a clip imported earlier from the same source file (a re-import)."""
    if target in written:
        return f"{target} was written by another clip of this import"
    if not target.exists():
        return None
    from controller.motion.clip import Clip
    try:
        old = Clip.load(target).source
    except Exception:  # noqa: BLE001 - whatever it is, it is not ours to replace
        return f"{target} exists and is not a clip file"
    if old and Path(old).resolve() == Path(clip.source).resolve():
        return None
    return f"{target} exists and holds a clip from {old or 'an unknown source'}"


def cmd_motion_list(args: argparse.Namespace) -> int:
    from controller.motion.library import MotionLibrary

    library, report = MotionLibrary.load(None if args.dir is None else [args.dir],
                                         mirrored=args.mirror, include_scene=args.include_scene)
    _print_failed(report)
    print(f"{'clip':44s} {'category':12s} {'frames':>6s} {'seconds':>8s}  split")
    for name in library.names():
        c = library[name]
        print(f"{name:44s} {c.category:12s} {c.n_frames:6d} {c.seconds:8.2f}  {library.split[name]}")
    scene = library.scene_names()
    if scene:
        print(f"scene clips (they stand on something that is not the floor"
              f"{'' if args.include_scene else '; out of the splits, --include-scene keeps them'}): "
              f"{', '.join(scene)}")
    print(json.dumps({"clips": len(library), "failed": len(report.failed),
                      "skipped": len(report.skipped), "scene": scene,
                      "categories": {k: len(v) for k, v in library.categories().items()}}))
    return 0


def cmd_motion_preview(args: argparse.Namespace) -> int:
    from controller.motion.render import save_preview
    from controller.motion.retarget import default_body

    clip = resolve_clip(args.clip, library_dir=args.library)
    path = save_preview(clip, default_body(), args.out)
    print(json.dumps({"clip": clip.name, "category": clip.category, "frames": clip.n_frames,
                      "out": str(path)}))
    return 0


def check_clips(specs: list[str], *, library_dir: str | None = None) -> tuple[list, list[dict]]:
    """The clips ``specs`` name (files, folders, or names in ``library_dir``, default the
    built-in clips; ``NAME_mirror`` too), each spec resolved as ``evo_design.targets.clip_specs``
    does and imported through the clip cache; a spec that fails is recorded and the rest go on.
    Returns (clips, failed), failed as ``{"spec", "error"}`` (the error names the file)."""
    from bodies.errors import InputError
    from controller.motion.library import MotionLibrary

    library: dict = {}

    def get_library():
        if "lib" not in library:
            library["lib"], report = MotionLibrary.load(
                None if library_dir is None else [library_dir], mirrored=True)
            for _path, message in report.failed:
                print(f"failed: {message}", file=sys.stderr)
        return library["lib"]

    clips: dict[str, object] = {}
    failed: list[dict] = []
    for spec in specs:
        errors: list[str] = []

        def warn(message: str, _errors=errors) -> None:
            print(message, file=sys.stderr)
            _errors.append(message.removeprefix("failed: "))

        try:
            found = clip_specs([spec], lambda name: get_library()[name], warn=warn)
        except InputError as err:           # a bad path, an unknown name: this spec only
            found = []
            if not errors:               # (a folder whose files all failed: those are listed)
                print(f"failed: {err}", file=sys.stderr)
                errors.append(str(err))
        failed += [{"spec": spec, "error": e} for e in errors]
        for clip in found:
            clips.setdefault(clip.name, clip)
    return list(clips.values()), failed


def _origin(clip) -> dict:
    """What a clip says of how it was read: its capture rate and why, its rest pose's source
    (``importing.import_clip``'s meta; "unknown" for clips imported before they said)."""
    return {"source_fps": clip.source_fps, "fps_source": clip.meta.get("fps_source", "unknown"),
            "rest_pose": clip.meta.get("rest_pose", {"source": "unknown"})}


def _rest_label(rest: dict) -> str:
    """The rest pose's source for the table: GUESSED with the frame and its distance from
    standing where it is a guess."""
    source = rest.get("source", "unknown")
    if source == "motion frame" or rest.get("guessed"):
        return (f"GUESSED {'frame' if source == 'motion frame' else 'offsets'} {rest.get('frame')} "
                f"({rest.get('deg_from_standing', 0):.0f} deg)")
    return source + (f" {rest['frame']}" if source == "t-pose frame" else "")


def cmd_motion_check(args: argparse.Namespace) -> int:
    """Measure every clip on the base body, with its rate's and rest pose's source (a rest
    guessed from a motion frame is flagged: the table's GUESSED, stderr and the summary's
    ``rest_guessed``); exit 1 (after the JSON line) when any file failed."""
    import time
    from controller.motion.retarget import default_body
    from controller.sim.reference_check import aggregate, check_reference

    start = time.perf_counter()
    clips, failed = check_clips(args.paths, library_dir=args.library)
    body = default_body()
    checks = []
    for k, clip in enumerate(clips):
        if args.clean_contacts:
            from controller.motion.importing import clean_contacts
            checks.append(check_reference(clean_contacts(clip, body)[0], body, before=clip))
        else:
            checks.append(check_reference(clip, body))
        if sys.stderr.isatty():
            print(f"\r{k + 1}/{len(clips)} {clip.name[:50]:50s}", end="", file=sys.stderr, flush=True)
    if sys.stderr.isatty() and clips:
        print(file=sys.stderr)
    from controller.motion.library import rest_guessed
    from controller.motion.rate import rate_kind

    origin = [_origin(clip) for clip in clips]
    if args.json:
        print(json.dumps([{**c.row(), **o} for c, o in zip(checks, origin)]))
    else:
        print(f"{'clip':40s} {'frames':>6s} {'max mm':>7s} {'p95 mm':>7s} {'worst pair':22s} "
              f"{'floor mm':>8s} {'limit deg':>9s} {'stance mm':>9s} {'fps':>5s} {'rate from':15s} "
              f"{'rest pose':24s} scene")
        for c, o in zip(checks, origin):
            stance = "-" if c.stance_foot_median_mm is None else f"{c.stance_foot_median_mm:.1f}"
            print(f"{c.name:40s} {c.frames:6d} {c.max_penetration_mm:7.1f} {c.p95_penetration_mm:7.1f} "
                  f"{c.worst_pair or '-':22s} {c.floor_penetration_mm:8.1f} "
                  f"{c.joint_limit_excess_deg:9.2f} {stance:>9s} {o['source_fps']:5.0f} "
                  f"{rate_kind(o['fps_source']):15s} {_rest_label(o['rest_pose']):24s} "
                  f"{'yes' if c.scene else ''}")
    guessed = [clip.name for clip in clips if rest_guessed(clip)]
    for clip in clips:
        if rest_guessed(clip):
            rest = clip.meta["rest_pose"]
            print(f"rest pose guessed: {clip.name}: {rest.get('source')} from motion frame "
                  f"{rest.get('frame')}, {rest.get('deg_from_standing', float('nan')):.0f} deg from "
                  "standing", file=sys.stderr)
    summary = aggregate(checks, failed)
    summary["rest_guessed"] = guessed
    summary["fps_sources"] = dict(sorted(Counter(rate_kind(o["fps_source"]) for o in origin).items()))
    summary["seconds"] = round(time.perf_counter() - start, 1)
    print(json.dumps(summary))
    if failed:
        print(f"evo-design motion check: {len(failed)} failed: "
              f"{', '.join(sorted({f['spec'] for f in failed}))}", file=sys.stderr)
        return 1
    return 0
