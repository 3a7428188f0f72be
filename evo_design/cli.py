"""The ``evo-design`` command line: one entry point, one sub-command per job.

Results go to stdout (the last line of a command that reports numbers is one JSON object);
progress and errors go to stderr. Bad input exits with status 2 and a message naming the field.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from bodies import BodyBuildError, Design, DesignError, FIELDS, build_humanoid
from bodies.design import parse_assignments


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    pass


def _load_design(path: str | None, assignments: Sequence[str]) -> Design:
    design = Design.load(path) if path else Design.default()
    return design.with_values(parse_assignments(assignments)) if assignments else design


def cmd_body(args: argparse.Namespace) -> int:
    design = _load_design(args.design, args.set or [])
    humanoid = build_humanoid(design)
    path = humanoid.export(args.out)
    print(f"wrote {path} (+ {len(humanoid.assets)} STL meshes) and {args.out}/design.json",
          file=sys.stderr)
    print(json.dumps({**humanoid.summary(), "xml": str(path)}))
    return 0


def cmd_design(args: argparse.Namespace) -> int:
    if args.action == "default":
        design = Design.default()
    elif args.action == "random":
        design = Design.random(np.random.default_rng(args.seed), symmetric=args.symmetric)
    else:  # bounds
        for f in FIELDS:
            print(f"{f.key:24s} base {f.base:<8g} bounds [{f.low:g}, {f.high:g}] {f.unit}")
        return 0
    print(design.to_json())
    return 0


def _motion_errors():
    from controller.render import RenderError
    from controller.source import MotionFormatError
    return (MotionFormatError, RenderError, KeyError, FileNotFoundError)


def cmd_motion_import(args: argparse.Namespace) -> int:
    from controller.importers import ImportOptions
    from controller.library import import_paths

    report = import_paths(args.paths, options=ImportOptions(fps=args.fps, asf=args.asf),
                          cache=None if args.no_cache else args.cache, jobs=args.jobs,
                          progress=sys.stderr.isatty())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    clips = report.clips
    if args.mirror:
        from controller.clip import mirror
        clips = clips + [mirror(c) for c in clips]
    for clip in clips:
        clip.save(out / f"{clip.name}.npz")
    for _path, message in report.failed:
        print(f"failed: {message}", file=sys.stderr)
    summary = report.summary()
    summary["written"] = len(clips)
    print(json.dumps(summary))
    return 0


def _library(path: str | None, mirror: bool):
    from controller.library import MotionLibrary

    library, report = MotionLibrary.load(None if path is None else [path], mirrored=mirror)
    for _, message in report.failed:
        print(f"failed: {message}", file=sys.stderr)
    return library, report


def cmd_motion_list(args: argparse.Namespace) -> int:
    library, report = _library(args.dir, args.mirror)
    print(f"{'clip':44s} {'category':12s} {'frames':>6s} {'seconds':>8s}  split")
    for name in library.names():
        c = library[name]
        print(f"{name:44s} {c.category:12s} {c.n_frames:6d} {c.seconds:8.2f}  {library.split[name]}")
    print(json.dumps({"clips": len(library), "failed": len(report.failed),
                      "skipped": len(report.skipped), "categories": {k: len(v) for k, v in library.categories().items()}}))
    return 0


def resolve_clip(spec: str, *, library_dir: str | None = None):
    """A clip from a motion or clip file path, or a name in a library (default: built-in)."""
    from controller.importers import import_clip
    from controller.library import MotionLibrary, base_name
    from controller.clip import mirror

    if Path(spec).is_file():
        return import_clip(spec)
    if "/" in spec or Path(spec).suffix:
        from controller.source import MotionFormatError
        raise MotionFormatError(spec, "no such file (and not a clip name)")
    library, _ = MotionLibrary.load(None if library_dir is None else [library_dir])
    if spec.endswith("_mirror"):
        return mirror(library[base_name(spec)])
    return library[spec]


def cmd_motion_preview(args: argparse.Namespace) -> int:
    from controller.render import save_preview
    from controller.retarget import default_body

    clip = resolve_clip(args.clip, library_dir=args.library)
    path = save_preview(clip, default_body(), args.out)
    print(json.dumps({"clip": clip.name, "category": clip.category, "frames": clip.n_frames,
                      "out": str(path)}))
    return 0


def _controller_errors():
    from controller.checkpoint import CheckpointError
    return (CheckpointError, ValueError) + _motion_errors()


def _eval_clips(args: argparse.Namespace, controller):
    """The clips ``controller eval`` runs: --clips paths, or a split of the checkpoint's library."""
    from controller.library import MotionLibrary, import_paths
    if args.clips:
        report = import_paths(args.clips, jobs=args.jobs)
        for _path, message in report.failed:
            print(f"failed: {message}", file=sys.stderr)
        return report.clips
    info = controller.info
    split = info.get("split")
    if not split:
        raise ValueError("this checkpoint records no train/test split; give --clips")
    motions = info.get("motions") or None
    if motions is None:
        shared = Path(__file__).resolve().parents[2] / "shared" / "motions"
        motions = [str(shared)] if shared.is_dir() else None
    library, report = MotionLibrary.load(motions, mirrored=info.get("mirrored", True), jobs=args.jobs)
    names = [n for n in library.names() if split.get(n) == args.split]
    if not names:
        raise ValueError(f"no clips of the {args.split} split found (the checkpoint's library: "
                         f"{motions or 'built-in'})")
    if not args.mirrored:
        names = [n for n in names if not library[n].mirrored]
    return [library[n] for n in names]


def cmd_controller_eval(args: argparse.Namespace) -> int:
    from controller.checkpoint import Controller
    from controller.evaluate import evaluate, summarize

    controller = Controller.load(args.checkpoint)
    design = Design.load(args.design) if args.design else None
    clips = _eval_clips(args, controller)
    results = evaluate(str(args.checkpoint), clips, design=design, rfc=args.rfc, jobs=args.jobs)
    summary = summarize(results)
    print(f"{'clip':44s} {'category':12s} {'frames':>6s} {'ok':>3s} {'mpjpe':>7s} {'mpjpe_g':>8s} "
          f"{'accel':>6s} {'resets':>6s}")
    for r in results:
        print(f"{r.clip[:44]:44s} {r.category[:12]:12s} {r.frames:6d} {'yes' if r.success else 'no':>3s} "
              f"{r.mpjpe:7.1f} {r.mpjpe_g:8.1f} {r.accel:6.1f} {r.resets:6d}"
              + (f"  error: {r.error}" if r.error else ""))
    print(f"success {summary['success_rate']:.3f} over {summary['clips']} clips, MPJPE "
          f"{summary['mpjpe']:.1f} mm, MPJPE-g {summary['mpjpe_g']:.1f} mm, accel "
          f"{summary['accel']:.1f} mm/frame^2")
    if args.json:
        print(json.dumps(summary))
    return 0


def cmd_controller_play(args: argparse.Namespace) -> int:
    from controller.checkpoint import Controller
    from controller.evaluate import rollout
    from controller.metrics import imitation_metrics
    from controller.render import save_side_by_side

    controller = Controller.load(args.checkpoint)
    clip = resolve_clip(args.clip, library_dir=args.library)
    design = Design.load(args.design) if args.design else Design.default()
    r = rollout(controller, clip, design=design, rfc=args.rfc)
    model = build_humanoid(design).model
    path = save_side_by_side(model, r.qpos, r.ref_qpos, clip.fps, args.out)
    metrics = imitation_metrics(r.pred, r.ref, fell=bool(r.resets))
    print(json.dumps({"clip": clip.name, "out": str(path), "resets": r.resets, **metrics}))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evo-design", formatter_class=_Formatter,
        description="Physically valid character creation: build humanoid bodies from designs "
                    "(and, as the project grows, imitate motions with them and search for the "
                    "body that performs them best).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    body = sub.add_parser(
        "body", formatter_class=_Formatter, help="build a design's humanoid and export it",
        description="Build the MuJoCo humanoid of a design and write DIR/humanoid.xml with its "
                    "STL hull meshes beside it and DIR/design.json. The last stdout line is a "
                    "JSON object with mass_kg, height_m, nbody, njnt, nu, ngeom.")
    body.add_argument("--out", required=True, metavar="DIR", help="output folder")
    body.add_argument("--design", metavar="FILE.json", default=None,
                      help="design to start from (default: the base design)")
    body.add_argument("--set", action="append", metavar="KEY=VALUE",
                      help="change one field, repeatable: weight (total-mass scale), height "
                           "(global scale), beta.<phenotype>, length.<segment>, size.<segment>, "
                           "density.<segment> (kg/m^3), friction.<joint> (N*m), gear.<joint>; "
                           "<group>.all sets a whole group; `evo-design design bounds` lists them")
    body.set_defaults(func=cmd_body)

    design = sub.add_parser(
        "design", formatter_class=_Formatter, help="print a design as JSON, or the bounds table",
        description="default: the base design; random: uniform inside the bounds; bounds: every "
                    "field with its base value and bounds.")
    design.add_argument("action", choices=("default", "random", "bounds"))
    design.add_argument("--seed", type=int, default=0, help="seed for `random`")
    design.add_argument("--symmetric", action="store_true",
                        help="for `random`: tie every right-side field to its left twin")
    design.set_defaults(func=cmd_design)

    motion = sub.add_parser("motion", formatter_class=_Formatter,
                            help="import, list and preview motion clips",
                            description="Motion clips: DeepMimic JSON, BVH, ASF/AMC and AMASS .npz, "
                                        "retargeted onto the 24-joint skeleton at 30 Hz.")
    msub = motion.add_subparsers(dest="motion_command", required=True, metavar="ACTION")
    imp = msub.add_parser("import", formatter_class=_Formatter, help="import motion files",
                          description="Import files, folders (recursively) or index files (.list: "
                                      "one path a line) and write one .npz per clip to DIR. Broken "
                                      "files are reported and the rest go on; files that are not "
                                      "motion are skipped. The last stdout line is a JSON object "
                                      "with imported, failed, skipped and categories.")
    imp.add_argument("paths", nargs="+", metavar="PATH")
    imp.add_argument("--out", required=True, metavar="DIR")
    imp.add_argument("--fps", type=float, default=None,
                     help="capture rate to use instead of the file's (default: the file's own, or "
                          "the CMU table's for files named like CMU trials)")
    imp.add_argument("--asf", default=None, metavar="FILE",
                     help="skeleton for AMC files (default: found by subject/actor name)")
    imp.add_argument("--mirror", action="store_true", help="also write left-right mirrored copies")
    imp.add_argument("--jobs", type=int, default=2, help="worker processes")
    imp.add_argument("--cache", default=str(Path.home() / ".cache" / "evo-design" / "clips"),
                     help="cache of imported clips")
    imp.add_argument("--no-cache", action="store_true", help="import afresh, write no cache")
    imp.set_defaults(func=cmd_motion_import)

    lst = msub.add_parser("list", formatter_class=_Formatter, help="list clips",
                          description="List clips with category, frames, seconds and split; DIR "
                                      "holds motion files or imported clips (default: the "
                                      "built-in DeepMimic clips).")
    lst.add_argument("dir", nargs="?", default=None, metavar="DIR")
    lst.add_argument("--mirror", action="store_true", help="include mirrored copies")
    lst.set_defaults(func=cmd_motion_list)

    prev = msub.add_parser("preview", formatter_class=_Formatter, help="render a clip",
                           description="Render CLIP played kinematically on the default body: a "
                                       "PNG strip of frames or an MP4 video. CLIP is a motion or "
                                       "clip file, or a clip name as `motion list` shows it.")
    prev.add_argument("clip", metavar="CLIP")
    prev.add_argument("--out", required=True, metavar="FILE.png|FILE.mp4")
    prev.add_argument("--library", default=None, metavar="DIR",
                      help="where to look CLIP up by name (default: the built-in clips)")
    prev.set_defaults(func=cmd_motion_preview)

    from controller.checkpoint import SHIPPED
    ctrl = sub.add_parser("controller", formatter_class=_Formatter,
                          help="evaluate or watch the imitation controller",
                          description="The frozen, body-conditioned imitation controller.")
    csub = ctrl.add_subparsers(dest="controller_command", required=True, metavar="ACTION")
    ev = csub.add_parser("eval", formatter_class=_Formatter, help="score the controller on clips",
                         description="Roll the controller over whole clips (the body is put back "
                                     "on the reference where it fails, and the clip counts as "
                                     "failed) and print success, MPJPE, MPJPE-g and acceleration "
                                     "error per clip and overall.")
    group = ev.add_mutually_exclusive_group()
    group.add_argument("--clips", nargs="+", metavar="PATH",
                       help="motion files, folders of them, or folders of imported clips")
    group.add_argument("--split", choices=("train", "test"), default="test",
                       help="a split of the library the checkpoint was trained on")
    ev.add_argument("--mirrored", action="store_true", help="with --split: include mirrored copies")
    ev.add_argument("--design", default=None, metavar="FILE", help="design JSON (default: base body)")
    ev.add_argument("--rfc", default=None, choices=("none", "root", "foot", "all"),
                    help="residual forces (default: the checkpoint's)")
    ev.add_argument("--checkpoint", default=str(SHIPPED), metavar="FILE")
    ev.add_argument("--jobs", type=int, default=2, help="processes")
    ev.add_argument("--json", action="store_true", help="end with one JSON line of the results")
    ev.set_defaults(func=cmd_controller_eval)
    play = csub.add_parser("play", formatter_class=_Formatter, help="render a rollout",
                           description="Render the controller's rollout of CLIP (left) beside "
                                       "the reference (right): an MP4, or a PNG strip.")
    play.add_argument("clip", metavar="CLIP")
    play.add_argument("--out", required=True, metavar="FILE.mp4|FILE.png")
    play.add_argument("--library", default=None, metavar="DIR")
    play.add_argument("--design", default=None, metavar="FILE")
    play.add_argument("--rfc", default=None, choices=("none", "root", "foot", "all"))
    play.add_argument("--checkpoint", default=str(SHIPPED), metavar="FILE")
    play.set_defaults(func=cmd_controller_play)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    errors: tuple = (DesignError, BodyBuildError)
    if args.command == "motion":
        errors += _motion_errors()
    elif args.command == "controller":
        errors += _controller_errors()
    try:
        return args.func(args)
    except errors as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"evo-design {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
