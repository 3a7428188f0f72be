"""``evo-design controller eval|play|convert``: score the frozen controller on clips, render a
rollout, convert a trusted file of the old format to tensors and plain data."""
from __future__ import annotations

import argparse
import json
import sys

from bodies import Design, build_humanoid
from evo_design.errors import OptionError
from evo_design.targets import resolve_clip


def eval_clips(args: argparse.Namespace, controller) -> tuple[list, list[str]]:
    """(the clips ``controller eval`` runs, the ``--clips`` files that failed to import, each
    named on stderr with its reason): ``--clips`` paths, or a split of the checkpoint's
    library (its mirrored copies only with ``--mirrored``; its scene clips, listed on stderr,
    only with ``--include-scene``), imported as the references it trained on (cleaned or not)
    unless ``--references`` says which."""
    from controller.checkpoint import reference_options
    from controller.motion.library import MotionLibrary, import_paths
    info = controller.info
    options = reference_options(info, args.references)
    if args.clips:
        report = import_paths(args.clips, jobs=args.jobs, options=options)
        for _path, message in report.failed:
            print(f"failed: {message}", file=sys.stderr)
        return report.clips, [str(path) for path, _ in report.failed]
    split = info.get("split")
    if not split:
        raise OptionError("this checkpoint records no train/test split; give --clips")
    from controller.motion.library import default_motion_paths
    motions = info.get("motions") or default_motion_paths()
    library, report = MotionLibrary.load(motions, mirrored=info.get("mirrored", True), jobs=args.jobs,
                                         include_scene=args.include_scene, options=options)
    trained_on = [n for n, s in library.split.items() if s == "val" and split.get(n) == "train"]
    if args.split == "val" and "val" not in split.values() and trained_on:
        split = {**split, **{n: "val" for n in trained_on}}
        shown = [n for n in trained_on if args.mirrored or not library[n].mirrored]
        print(f"warning: this checkpoint was trained before the validation split existed: the "
              f"library's {len(shown)} validation clips were among its training clips",
              file=sys.stderr)
    kept = library.stored_split(split)
    scene = [n for n in library.names() if split.get(n) == args.split and kept[n] == "scene"
             and (args.mirrored or not library[n].mirrored)]
    if scene:
        print(f"left out of the {args.split} split: scene clip(s) {', '.join(scene)} (they stand "
              "on something that is not the floor; --include-scene keeps them)", file=sys.stderr)
    names = [n for n in library.names() if kept.get(n) == args.split]
    if not names:
        raise OptionError(f"no clips of the {args.split} split found (the checkpoint's library: "
                          f"{motions})")
    if not args.mirrored:
        names = [n for n in names if not library[n].mirrored]
    return [library[n] for n in names], []


def _failed_files(failed: list[str]) -> int:
    """Name the ``--clips`` files that did not import (as ``motion import`` does): exit 1."""
    n = len(failed)
    print(f"evo-design controller eval: {n} file{'s' if n != 1 else ''} failed to import, "
          f"not scored: {', '.join(failed)}", file=sys.stderr)
    return 1


def cmd_controller_eval(args: argparse.Namespace) -> int:
    """Score the controller on the clips (the table, the summary line, ``--json``'s line);
    exit 1, after scoring the clips that imported, when any ``--clips`` file did not."""
    from controller.checkpoint import Controller
    from controller.rollouts import evaluate, summarize

    controller = Controller.load(args.checkpoint)
    design = Design.load(args.design) if args.design else None
    clips, failed = eval_clips(args, controller)
    if not clips:
        if failed:
            return _failed_files(failed)
        raise OptionError(f"--clips {' '.join(args.clips)}: no motion files found")
    results = evaluate(str(args.checkpoint), clips, design=design, rfc=args.rfc, jobs=args.jobs,
                       relative_positions=True if args.relative_positions else None)
    summary = summarize(results)
    print(f"{'clip':44s} {'category':12s} {'frames':>6s} {'ok':>3s} {'max':>3s} {'mpjpe':>7s} "
          f"{'mpjpe_g':>8s} {'accel':>6s} {'resets':>6s} {'resid':>5s}")
    for r in results:
        print(f"{r.clip[:44]:44s} {r.category[:12]:12s} {r.frames:6d} {'yes' if r.success else 'no':>3s} "
              f"{'yes' if r.success_max else 'no':>3s} {r.mpjpe:7.1f} {r.mpjpe_g:8.1f} {r.accel:6.1f} "
              f"{r.resets:6d} {r.residual_bw:5.2f}" + (f"  error: {r.error}" if r.error else ""))
    print(f"success {summary['success_rate']:.3f} over {summary['clips']} clips (largest-distance "
          f"rule: {summary['success_rate_max']:.3f}), MPJPE {summary['mpjpe']:.1f} mm, MPJPE-g "
          f"{summary['mpjpe_g']:.1f} mm, accel {summary['accel']:.1f} mm/frame^2, residual force "
          f"{summary['residual_bw']:.3f} body weights ({100 * summary['residual_steps']:.0f}% of steps)")
    if args.json:
        print(json.dumps(summary))
    return _failed_files(failed) if failed else 0


def cmd_controller_play(args: argparse.Namespace) -> int:
    from controller.checkpoint import Controller, reference_options
    from controller.rollouts import rollout
    from controller.sim.metrics import imitation_metrics
    from controller.motion.render import save_side_by_side

    controller = Controller.load(args.checkpoint)
    clip = resolve_clip(args.clip, library_dir=args.library,
                        options=reference_options(controller.info))   # as it trained on them
    design = Design.load(args.design) if args.design else Design.default()
    r = rollout(controller, clip, design=design, rfc=args.rfc)
    model = build_humanoid(design).model
    path = save_side_by_side(model, r.qpos, r.ref_qpos, clip.fps, args.out)
    metrics = imitation_metrics(r.pred, r.ref, fell=bool(r.resets))
    print(json.dumps({"clip": clip.name, "out": str(path), "resets": r.resets, **metrics}))
    return 0


def cmd_controller_convert(args: argparse.Namespace) -> int:
    """Rewrite a trusted old-format controller, training state or design model (numpy arrays
    inside) as tensors and plain data, which every command then reads without running code."""
    from controller.files import convert_old_file
    print(f"loading {args.old} with pickle (weights_only=False): this runs any code the file "
          "carries; convert only files you trust", file=sys.stderr)
    kind = convert_old_file(args.old, args.new)
    print(json.dumps({"converted": str(args.old), "out": str(args.new), "kind": kind}))
    return 0
