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
from controller.sim.rfc import RFC_MODES
from evo_design.objectives import OBJECTIVES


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
    from controller.motion.render import RenderError
    from controller.motion.source import MotionFormatError
    return (MotionFormatError, RenderError, KeyError, FileNotFoundError)


def cmd_motion_import(args: argparse.Namespace) -> int:
    from controller.motion.importing import ImportOptions
    from controller.motion.library import import_paths

    report = import_paths(args.paths, options=ImportOptions(fps=args.fps, asf=args.asf),
                          cache=None if args.no_cache else args.cache, jobs=args.jobs,
                          progress=sys.stderr.isatty())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    clips = report.clips
    if args.mirror:
        from controller.motion.clip import mirror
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
    from controller.motion.library import MotionLibrary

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
    from controller.motion.importing import import_clip
    from controller.motion.library import MotionLibrary, base_name
    from controller.motion.clip import mirror

    if Path(spec).is_file():
        return import_clip(spec)
    if "/" in spec or Path(spec).suffix:
        from controller.motion.source import MotionFormatError
        raise MotionFormatError(spec, "no such file (and not a clip name)")
    library, _ = MotionLibrary.load(None if library_dir is None else [library_dir])
    if spec.endswith("_mirror"):
        return mirror(library[base_name(spec)])
    return library[spec]


def cmd_motion_preview(args: argparse.Namespace) -> int:
    from controller.motion.render import save_preview
    from controller.motion.retarget import default_body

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
    from controller.motion.library import MotionLibrary, import_paths
    if args.clips:
        report = import_paths(args.clips, jobs=args.jobs)
        for _path, message in report.failed:
            print(f"failed: {message}", file=sys.stderr)
        return report.clips
    info = controller.info
    split = info.get("split")
    if not split:
        raise ValueError("this checkpoint records no train/test split; give --clips")
    from controller.motion.library import default_motion_paths
    motions = info.get("motions") or default_motion_paths()
    library, report = MotionLibrary.load(motions, mirrored=info.get("mirrored", True), jobs=args.jobs)
    names = [n for n in library.names() if split.get(n) == args.split]
    if not names:
        raise ValueError(f"no clips of the {args.split} split found (the checkpoint's library: "
                         f"{motions})")
    if not args.mirrored:
        names = [n for n in names if not library[n].mirrored]
    return [library[n] for n in names]


def cmd_controller_eval(args: argparse.Namespace) -> int:
    from controller.checkpoint import Controller
    from controller.rollouts import evaluate, summarize

    controller = Controller.load(args.checkpoint)
    design = Design.load(args.design) if args.design else None
    clips = _eval_clips(args, controller)
    results = evaluate(str(args.checkpoint), clips, design=design, rfc=args.rfc, jobs=args.jobs,
                       relative_positions=True if args.relative_positions else None)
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
    from controller.rollouts import rollout
    from controller.sim.metrics import imitation_metrics
    from controller.motion.render import save_side_by_side

    controller = Controller.load(args.checkpoint)
    clip = resolve_clip(args.clip, library_dir=args.library)
    design = Design.load(args.design) if args.design else Design.default()
    r = rollout(controller, clip, design=design, rfc=args.rfc)
    model = build_humanoid(design).model
    path = save_side_by_side(model, r.qpos, r.ref_qpos, clip.fps, args.out)
    metrics = imitation_metrics(r.pred, r.ref, fell=bool(r.resets))
    print(json.dumps({"clip": clip.name, "out": str(path), "resets": r.resets, **metrics}))
    return 0



# ---- design search ------------------------------------------------------------------------
def _finite(obj):
    """``obj`` with NaN and infinities as None (strict JSON)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _search_library(info: dict, library_dir: str | None):
    """The library clip names and categories are looked up in: ``library_dir``, else the one
    the checkpoint was trained on (``../shared/motions`` when it records none), else the
    built-in clips; mirrored copies included (``NAME_mirror``)."""
    from controller.motion.library import MotionLibrary
    if library_dir is not None:
        paths = [library_dir]
    else:
        from controller.motion.library import default_motion_paths
        paths = info.get("motions") or default_motion_paths()
    library, report = MotionLibrary.load(paths, mirrored=True, jobs=2)
    for _, message in report.failed:
        print(f"failed: {message}", file=sys.stderr)
    return library


def _test_split(info: dict, limit: int | None) -> list:
    """The checkpoint's test split (unmirrored clips, by name), the first ``limit`` of them."""
    split = info.get("split") or {}
    if not split or limit == 0:
        return []
    library = _search_library(info, None)
    names = [n for n in library.names() if split.get(n) == "test" and not library[n].mirrored]
    return [library[n] for n in names[:limit]]


def _keep_clips(info: dict, args: argparse.Namespace, targets: Sequence = ()) -> list:
    """With ``--keep-weight`` > 0: ``--keep-clips`` training-split clips (unmirrored, targets
    left out) that stand for general motion, as the test split does (the paper's Table 3
    check, which stays for measuring): round-robin over the training split's categories, the
    most common first, the shortest clip of each (ties by name), so a design costs few steps."""
    if args.keep_weight <= 0:
        return []
    if args.keep_clips < 1:
        raise ValueError(f"--keep-clips must be >= 1 with --keep-weight, got {args.keep_clips}")
    split = info.get("split") or {}
    library = _search_library(info, None)
    skip = {t.name for t in targets}
    by_cat: dict[str, list] = {}
    for name in library.names():
        c = library[name]
        if not c.mirrored and split.get(name) == "train" and name not in skip:
            by_cat.setdefault(c.category, []).append(c)
    if not by_cat:
        raise ValueError("--keep-weight: the checkpoint records no training split to keep clips from")
    queues = [sorted(v, key=lambda c: (c.n_frames, c.name))
              for _, v in sorted(by_cat.items(), key=lambda kv: (-len(kv[1]), kv[0]))]
    picked = []
    while len(picked) < args.keep_clips and any(queues):
        for q in queues:
            if q and len(picked) < args.keep_clips:
                picked.append(q.pop(0))
    return picked


def _clip_specs(specs: Sequence[str], library_getter) -> list:
    """Clips from names (looked up in the library) and paths (files or folders, imported)."""
    from controller.motion.library import import_paths
    from controller.motion.source import MotionFormatError
    clips = []
    for spec in specs:
        if Path(spec).exists():
            report = import_paths([spec], jobs=2)
            for _path, message in report.failed:
                print(f"failed: {message}", file=sys.stderr)
            if not report.clips:
                raise MotionFormatError(spec, "no motion clips found there")
            clips += report.clips
        elif "/" in spec or Path(spec).suffix in (".bvh", ".amc", ".npz", ".txt", ".json", ".list"):
            raise MotionFormatError(spec, "no such file or folder (and not a clip name)")
        else:
            clips.append(library_getter()[spec])
    seen: dict[str, object] = {}
    for c in clips:
        seen.setdefault(c.name, c)
    return list(seen.values())


def _target_clips(args: argparse.Namespace, info: dict) -> list:
    cache: dict = {}

    def library():
        if "lib" not in cache:
            cache["lib"] = _search_library(info, args.library)
        return cache["lib"]

    if args.category:
        clips = library().category(args.category)
        if not args.mirrored:
            clips = [c for c in clips if not c.mirrored]
        return clips
    return _clip_specs(args.clip or args.clips, library)


def _evaluator_config(args: argparse.Namespace):
    from evo_design.evaluator import EvaluatorConfig
    if args.backend == "dask" and not args.scheduler:
        raise ValueError("--backend dask needs --scheduler ADDRESS (a Dask scheduler)")
    if args.scheduler and args.backend != "dask":
        raise ValueError("--scheduler is for --backend dask")
    if args.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
    return EvaluatorConfig(checkpoint=str(args.checkpoint), jobs=args.jobs,
                           scheduler=args.scheduler if args.backend == "dask" else None,
                           relative_positions=not args.absolute_positions)


_METRICS = ("success_rate", "mpjpe", "mpjpe_g", "accel")


def _before_after_table(result: dict) -> str:
    units = {"success_rate": "", "mpjpe": " mm", "mpjpe_g": " mm", "accel": " mm/fr^2"}

    def fmt(key: str, v: float | None) -> str:
        if v is None or not np.isfinite(v):
            return "-"
        return f"{v:.3f}" if key == "success_rate" else f"{v:.1f}"

    lines = [f"{'':22s} {'target: base -> found':>26s}   {'test split: base -> found':>26s}"]
    scored = any(result[b][p].get("objective", result[b][p]["return"]) != result[b][p]["return"]
                 for b in ("base", "best") for p in ("target", "test_split"))
    for key in _METRICS + ("return",) + (("objective",) if scored else ()):
        cells = []
        for part in ("target", "test_split"):
            a, b = result["base"][part].get(key), result["best"][part].get(key)
            cells.append(f"{fmt(key, a):>11s} -> {fmt(key, b):<11s}")
        lines.append(f"{key + units.get(key, ''):22s} {cells[0]:>26s}   {cells[1]:>26s}")
    n_t, n_s = result["base"]["target"]["clips"], result["base"]["test_split"]["clips"]
    lines.append(f"({n_t} target clip{'s' if n_t != 1 else ''}, {n_s} test-split clips)")
    return "\n".join(lines)


_STATE_FILES = {"cma": "cma_state.pkl", "ppo": "ppo_state.pkl"}
_METHOD_NAMES = {"cma": "CMA-ES", "ppo": "PPO design policy"}


def _method_config(args: argparse.Namespace, method: str, seed: int):
    """The search settings of ``method`` from the shared flags: ``--popsize`` is CMA-ES's
    population and PPO's designs per update, ``--sigma0`` the initial step / std of both."""
    from evo_design.search.cma import CmaConfig
    from evo_design.search.ppo import PpoConfig
    if method == "cma":
        return CmaConfig(budget=args.budget, sigma0=args.sigma0, popsize=args.popsize,
                         symmetric=args.symmetric, seed=seed, objective=args.objective,
                         keep_weight=args.keep_weight)
    if method == "ppo":
        return PpoConfig(budget=args.budget, batch_size=args.popsize or PpoConfig.batch_size,
                         sigma0=args.sigma0, symmetric=args.symmetric, seed=seed,
                         objective=args.objective, keep_weight=args.keep_weight)
    raise ValueError(f"method must be one of {tuple(_STATE_FILES)}, got {method!r}")


def _state_path(out: Path, method: str, resume: bool, *, quiet: bool = False) -> Path:
    """Where ``method``'s search state lives in ``out``, checked against ``--resume`` and
    against a search of the other method saved there."""
    for other, name in _STATE_FILES.items():
        if other != method and (out / name).exists():
            raise ValueError(f"{out} holds a {other} search ({name}); choose another --out for "
                             f"a {method} search")
    path = out / _STATE_FILES[method]
    if path.exists() and not resume:
        raise ValueError(f"{out} holds a search already ({path.name}); pass --resume to go on "
                         "with it, or choose another --out")
    if resume and not path.exists() and not quiet:
        print(f"nothing saved in {out} yet: starting a new search", file=sys.stderr)
    return path


def _run_search(method: str, targets: list, config, *, evaluator, state_path: Path, resume: bool,
                history_csv: Path, progress: bool, desc: str, keep: Sequence = ()):
    """One search (``cma_search`` or ``ppo_search``) with a progress bar over the budget;
    DIR/history.csv every 10 generations and at the end."""
    from tqdm import tqdm
    from evo_design.search.cma import cma_search, write_history_csv
    from evo_design.search.ppo import ppo_search

    search = {"cma": cma_search, "ppo": ppo_search}[method]
    bar = tqdm(total=config.budget, unit="step", file=sys.stderr, dynamic_ncols=True,
               disable=not progress, desc=desc)

    def on_result(r):
        bar.update(r.steps)

    def on_generation(history):
        bar.set_postfix(gen=history[-1].generation + 1,
                        best=f"{max(e.objective for e in history):.2f}")
        if (history[-1].generation + 1) % 10 == 0:
            write_history_csv(history_csv, history, symmetric=config.symmetric)

    try:
        result = search(targets, evaluator=evaluator, config=config, state_path=state_path,
                        resume=resume, keep_clips=keep, on_start=bar.update, on_result=on_result,
                        on_generation=on_generation)
    finally:
        bar.close()
    write_history_csv(history_csv, result.history, symmetric=config.symmetric)
    return result


def _write_updates_csv(path: Path, updates: Sequence[dict]) -> None:
    """PPO's per-update statistics (losses, KL, clip fraction, sigma, mean shift)."""
    import csv
    if not updates:
        return
    keys = list(updates[0])
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for u in updates:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in u.items()})


def _objective_name(config) -> str:
    """What a search's objective is called in its messages: the paper's is the return."""
    return "return" if config.objective == "episode" and not config.keep_weight else "objective"


def cmd_search(args: argparse.Namespace) -> int:
    import time
    from dataclasses import asdict
    from evo_design.report import search_checks
    from evo_design.evaluator import Evaluator, ResultStore, summarize_pairs

    if args.test_clips is not None and args.test_clips < 0:
        raise ValueError(f"--test-clips must be >= 0, got {args.test_clips}")
    method = args.method
    config = _method_config(args, method, args.seed)
    out = Path(args.out)
    state_path = _state_path(out, method, args.resume)
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    with Evaluator(_evaluator_config(args), store=ResultStore(out / "evaluations.jsonl")) as ev:
        info = ev.controller_info
        targets = _target_clips(args, info)
        if not targets:
            raise ValueError("no target clips")
        tests = _test_split(info, args.test_clips)
        keep = _keep_clips(info, args, targets)
        print(f"searching ({_METHOD_NAMES[method]}) for a body for {len(targets)} clip(s): "
              f"{', '.join(c.name for c in targets[:6])}{' ...' if len(targets) > 6 else ''}; "
              f"budget {config.budget} control steps"
              + (f"; keeping {', '.join(c.name for c in keep)} (weight {config.keep_weight})"
                 if keep else ""), file=sys.stderr)
        result = _run_search(method, targets, config, evaluator=ev, state_path=state_path,
                             resume=args.resume, history_csv=out / "history.csv",
                             progress=not args.no_progress, desc=method, keep=keep)
        print(f"search done: {result.stop}; {result.steps} control steps, {len(result.history)} "
              f"designs, {result.generations} generations; {_objective_name(config)} "
              f"{result.base_objective:.3f} "
              f"(base) -> {result.best_objective:.3f} (found)", file=sys.stderr)

        base = Design.default()
        names = {c.name for c in targets}
        extra = [c for c in tests if c.name not in names]
        grid = ev.evaluate([base, result.best], targets + extra)
        by_name = lambda row: {r.clip: r for r in row}
        report: dict = {}
        for label, row in zip(("base", "best"), grid):
            rows = by_name(row)
            report[label] = {
                "target": summarize_pairs([rows[c.name] for c in targets], objective=config.objective),
                "test_split": summarize_pairs([rows[c.name] for c in tests], objective=config.objective),
            }
    result.best.save(out / "best_design.json")
    humanoid = build_humanoid(result.best)
    humanoid.export(out)
    base_body = build_humanoid(base)
    steps, best = result.best_curve()
    from evo_design.plots import save_bodies, save_curves
    title = (f"{_METHOD_NAMES[method]}, {len(targets)} clip{'s' if len(targets) != 1 else ''}: "
             f"{', '.join(c.name for c in targets[:3])}{' ...' if len(targets) > 3 else ''}")
    save_curves(out / "curve.png", [(f"{method} (seed {config.seed})", steps, best)], title=title)
    pictures = {"curve": str(out / "curve.png")}
    try:
        save_bodies(out / "bodies.png", [("base", base_body), ("found", humanoid)],
                    clip=targets[0])
        pictures["bodies"] = str(out / "bodies.png")
    except Exception as err:  # noqa: BLE001 - no OpenGL must not lose a finished search
        print(f"warning: bodies.png not rendered ({err})", file=sys.stderr)
    search_info = {"method": method, "clips": [c.name for c in targets], "budget": config.budget,
                   "steps": result.steps, "evaluations": len(result.history),
                   "generations": result.generations, "popsize": result.popsize,
                   "dimension": result.dimension, "symmetric": config.symmetric,
                   "sigma0": config.sigma0, "seed": config.seed, "objective": config.objective,
                   "stop": result.stop, "search_seconds": result.seconds,
                   "base_objective": result.base_objective, "best_objective": result.best_objective,
                   "checkpoint": str(args.checkpoint),
                   "test_clips": [c.name for c in tests], "keep_clips": [c.name for c in keep],
                   "keep_weight": config.keep_weight, "config": asdict(config)}
    checks = search_checks(report)
    bodies = {label: {"height_m": h.height_m, "mass_kg": h.mass_kg}
              for label, h in (("base", base_body), ("best", humanoid))}
    document = {**report, "search": search_info, "checks": checks, "bodies": bodies,
                "best_design": result.best.as_flat()}
    if method == "ppo":
        document["policy_mean_design"] = result.mean_design.as_flat()
        _write_updates_csv(out / "ppo_updates.csv", result.updates)
    (out / "result.json").write_text(json.dumps(_finite(document), indent=2) + "\n")
    print(_before_after_table(report))
    print(f"found body: {humanoid.height_m:.2f} m, {humanoid.mass_kg:.1f} kg (base "
          f"{base_body.height_m:.2f} m, {base_body.mass_kg:.1f} kg)")
    for warning in checks["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    seconds = time.perf_counter() - t0
    print(json.dumps(_finite({"out": str(out), "method": method, "steps": result.steps,
                              "evaluations": len(result.history),
                              "base_objective": result.base_objective,
                              "best_objective": result.best_objective, "seconds": seconds,
                              "base": {p: {k: report["base"][p][k] for k in _METRICS}
                                       for p in ("target", "test_split")},
                              "best": {p: {k: report["best"][p][k] for k in _METRICS}
                                       for p in ("target", "test_split")},
                              "warnings": checks["warnings"], **pictures})))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    import time
    from evo_design import compare
    from evo_design.evaluator import Evaluator, ResultStore
    from evo_design.plots import save_bands

    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    if args.budget < 1:
        raise ValueError(f"--budget must be >= 1 control step, got {args.budget}")
    out = Path(args.out)
    runs = [(method, seed) for seed in range(args.seeds) for method in compare.METHODS]
    folders = {run: out / f"{run[0]}_seed{run[1]}" for run in runs}
    states = {run: _state_path(folders[run], run[0], args.resume, quiet=True) for run in runs}
    configs = {run: _method_config(args, *run) for run in runs}        # bad settings fail here
    t0 = time.perf_counter()
    ev_config = _evaluator_config(args)
    with Evaluator(ev_config) as ev:
        targets = _target_clips(args, ev.controller_info)
        keep = _keep_clips(ev.controller_info, args, targets)
    if not targets:
        raise ValueError("no target clips")
    print(f"comparing {', '.join(compare.METHODS)} on {len(targets)} clip(s): "
          f"{', '.join(c.name for c in targets[:6])}{' ...' if len(targets) > 6 else ''}; "
          f"{args.seeds} seed(s), budget {args.budget} control steps each", file=sys.stderr)
    rows, curves = [], {m: [] for m in compare.METHODS}
    for run in runs:
        method, seed = run
        folder = folders[run]
        folder.mkdir(parents=True, exist_ok=True)
        with Evaluator(ev_config, store=ResultStore(folder / "evaluations.jsonl")) as ev:
            result = _run_search(method, targets, configs[run], evaluator=ev,
                                 state_path=states[run], resume=args.resume,
                                 history_csv=folder / "history.csv",
                                 progress=not args.no_progress, desc=f"{method} seed {seed}",
                                 keep=keep)
        result.best.save(folder / "best_design.json")
        if method == "ppo":
            _write_updates_csv(folder / "ppo_updates.csv", result.updates)
        row = compare.run_row(method, seed, result)
        (folder / "run.json").write_text(json.dumps(_finite(row), indent=2) + "\n")
        rows.append(row)
        curves[method].append(result.best_curve())
        print(f"{method} seed {seed}: return {result.base_objective:.2f} (base) -> "
              f"{result.best_objective:.2f}, {result.seconds:.0f} s", file=sys.stderr)
    summary = compare.summarize_runs(rows)
    text = compare.table(summary)
    base = rows[0]["base_return"]
    names = ", ".join(c.name for c in targets[:3]) + (" ..." if len(targets) > 3 else "")
    footer = (f"{names}: base design return {base:.2f}; budget {args.budget} control steps per "
              f"run; mean ± std over seeds 0..{args.seeds - 1}")
    document = {"clips": [c.name for c in targets], "budget": args.budget, "seeds": args.seeds,
                "objective": args.objective, "symmetric": args.symmetric,
                "keep_clips": [c.name for c in keep], "keep_weight": args.keep_weight,
                "checkpoint": str(args.checkpoint), "base_return": base, "summary": summary,
                "runs": rows, "seconds": time.perf_counter() - t0}
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare.json").write_text(json.dumps(_finite(document), indent=2) + "\n")
    per_seed = ["", "| method | seed | best return | success | MPJPE (mm) | wall-clock (s) | "
                    "evaluations |", "|---|---|---|---|---|---|---|"]
    per_seed += [f"| {r['method']} | {r['seed']} | {r['best_return']:.2f} | "
                 f"{r['success_rate']:.3f} | {r['mpjpe']:.1f} | {r['seconds']:.0f} | "
                 f"{r['evaluations']} |" for r in rows]
    (out / "compare.md").write_text(f"# PPO vs CMA-ES: {names}\n\n{compare.table(summary, markdown=True)}"
                                    f"\n\n{footer}\n" + "\n".join(per_seed) + "\n")
    bands = [(f"{m}: mean, min-max over {len(curves[m])} seed(s)", *b[1:])
             for m, b in zip(curves, compare.curve_bands(curves))]
    save_bands(out / "compare.png", bands, title=f"PPO vs CMA-ES: {names}")
    print(text)
    print(footer)
    print(json.dumps(_finite({"out": str(out), "compare": str(out / "compare.json"),
                              "plot": str(out / "compare.png"), "summary": summary,
                              "seconds": document["seconds"]})))
    return 0


_PAIR_COLUMNS = ("line", "clip", "category", "frames", "success", "mpjpe", "mpjpe_g", "accel",
                 "resets", "first_failure", "ret", "episode_return", "diverged", "error")


def cmd_evaluate(args: argparse.Namespace) -> int:
    import csv
    from bodies import read_designs_csv
    from evo_design.evaluator import Evaluator, summarize_pairs

    rows = list(read_designs_csv(args.designs))          # a bad header raises, naming the file
    if not rows:
        raise DesignError(f"{args.designs}: no design rows")
    with Evaluator(_evaluator_config(args)) as ev:
        info = ev.controller_info
        cache: dict = {}

        def library():
            if "lib" not in cache:
                cache["lib"] = _search_library(info, args.library)
            return cache["lib"]

        clips = _clip_specs(args.clips, library) if args.clips else _test_split(info, None)
        if not clips:
            raise ValueError("no clips to evaluate on (the checkpoint records no test split: "
                             "give --clips)")
        good = [r for r in rows if r.design is not None]
        grid = ev.evaluate([r.design for r in good], clips)
    results = dict(zip((r.line for r in good), grid))
    table, summary_rows = [], []
    for r in rows:
        if r.design is None:
            print(f"line {r.line}: error: {r.error}", file=sys.stderr)
            table.append({"line": r.line, "error": r.error})
            summary_rows.append({"line": r.line, "error": r.error})
            continue
        pairs = results[r.line]
        s = summarize_pairs(pairs)
        summary_rows.append({"line": r.line, **{k: s[k] for k in _METRICS + ("return",)},
                             "errors": s["errors"] + s["diverged"]})
        for p in pairs:
            table.append({"line": r.line, **{k: getattr(p, k) for k in _PAIR_COLUMNS[1:]}})
    print(f"{'line':>5s} {'success':>8s} {'mpjpe':>7s} {'mpjpe_g':>8s} {'accel':>6s} {'return':>8s}")
    for s in summary_rows:
        if "error" in s:
            print(f"{s['line']:5d}  error: {s['error']}")
        else:
            print(f"{s['line']:5d} {s['success_rate']:8.3f} {s['mpjpe']:7.1f} {s['mpjpe_g']:8.1f} "
                  f"{s['accel']:6.1f} {s['return']:8.2f}" + (f"  ({s['errors']} failed pairs)"
                                                             if s["errors"] else ""))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=_PAIR_COLUMNS)
            w.writeheader()
            for row in table:
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
        print(f"wrote {args.out}", file=sys.stderr)
    print(json.dumps(_finite({"designs": len(rows), "bad_rows": len(rows) - len(good),
                              "clips": [c.name for c in clips], "pairs": len(good) * len(clips),
                              "out": args.out, "rows": summary_rows})))
    return 0


def cmd_categories(args: argparse.Namespace) -> int:
    from controller.checkpoint import Controller
    info = Controller.load(args.checkpoint).info if args.library is None else {}
    library = _search_library(info, args.library)
    cats = {}
    for name, members in library.categories().items():
        members = [n for n in members if args.mirrored or not library[n].mirrored]
        if members:
            cats[name] = members
    for name, members in cats.items():
        shown = ", ".join(members[:8]) + (f" ... (+{len(members) - 8})" if len(members) > 8 else "")
        print(f"{name:12s} {len(members):4d}  {shown}")
    print(json.dumps(cats))
    return 0


def _target_options(parser: argparse.ArgumentParser, *, paths: bool) -> None:
    """The target clips of a search: --clip NAME (repeatable), --category NAME, or (with
    ``paths``) --clips PATH..., and --mirrored."""
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--clip", action="append", metavar="NAME",
                        help="a clip name as `motion list` shows it (repeatable), or a file")
    target.add_argument("--category", metavar="NAME", help="every clip of a category "
                        "(`evo-design categories` lists them)")
    if paths:
        target.add_argument("--clips", nargs="+", metavar="PATH",
                            help="motion files or folders of them")
    parser.add_argument("--mirrored", action="store_true",
                        help="with --category: include the mirrored copies")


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
    ev.add_argument("--relative-positions", action="store_true",
                    help="position errors and the failure distance in base-body heights, as "
                         "`search` judges a body (default: the checkpoint's setting, metres); "
                         "the same on the base body")
    ev.add_argument("--rfc", default=None, choices=RFC_MODES,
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
    play.add_argument("--rfc", default=None, choices=RFC_MODES)
    play.add_argument("--checkpoint", default=str(SHIPPED), metavar="FILE")
    play.set_defaults(func=cmd_controller_play)

    def _compute_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--checkpoint", default=str(SHIPPED), metavar="FILE",
                       help="the frozen controller")
        p.add_argument("--jobs", "--workers", dest="jobs", type=int, default=2,
                       help="worker processes (loky)")
        p.add_argument("--backend", choices=("loky", "dask"), default="loky",
                       help="where the rollouts run: local processes, or a Dask cluster")
        p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="with --backend dask: the scheduler, e.g. tcp://10.0.0.5:8786")
        p.add_argument("--library", default=None, metavar="DIR",
                       help="where clip names and categories are looked up (default: the "
                            "checkpoint's training library, else the built-in clips)")
        p.add_argument("--absolute-positions", action="store_true",
                       help="position errors in metres on every body (default: in base-body "
                            "heights, so a small body gets no easier target)")

    from evo_design.search.cma import DEFAULT_BUDGET
    search = sub.add_parser(
        "search", formatter_class=_Formatter, help="find a body for a clip or a category",
        description="Search the design space (the normalised design vector, from the base "
                    "body: CMA-ES, or the paper's PPO design policy with --method ppo) for the "
                    "body the frozen controller imitates the target clips best with: the "
                    "imitation return summed over them. Writes "
                    "DIR/best_design.json, DIR/humanoid.xml (+ meshes), DIR/history.csv (every "
                    "evaluated design), DIR/result.json (base and found body on the target "
                    "clips and on the checkpoint's test split), DIR/curve.png and "
                    "DIR/bodies.png (PPO: also DIR/ppo_updates.csv); DIR/evaluations.jsonl and "
                    "DIR/cma_state.pkl (ppo_state.pkl) let --resume go on after a kill without "
                    "repeating an evaluation.")
    _target_options(search, paths=True)
    search.add_argument("--method", choices=("cma", "ppo"), default="cma",
                        help="CMA-ES, or PPO on a design policy pi(D | s_0, q_0) (the paper's)")
    search.add_argument("--budget", type=int, default=DEFAULT_BUDGET, metavar="STEPS",
                        help="simulated control steps (a design on a clip costs its frames - 1)")
    search.add_argument("--seed", type=int, default=0)
    search.add_argument("--out", default="out/search", metavar="DIR")
    search.add_argument("--resume", action="store_true",
                        help="go on with the search saved in DIR")
    search.add_argument("--sigma0", type=float, default=0.3,
                        help="CMA-ES initial step size, PPO's initial std (each field spans "
                             "[-1, 1])")
    search.add_argument("--popsize", type=int, default=None,
                        help="CMA-ES: candidates per generation (unset: 4 + 3 ln(dimension), "
                             "cma's default); PPO: designs sampled per update (unset: 16)")
    search.add_argument("--symmetric", action="store_true",
                        help="search the symmetric half: right-side fields tied to the left")
    search.add_argument("--objective", choices=tuple(OBJECTIVES), default="episode",
                        help="a clip's score: episode, the return until its first failure "
                             "(the paper's); clip, the return over the whole clip with the body "
                             "put back where it failed; close, the episode's return plus, for a "
                             "clip got through, a bonus that grows as its MPJPE falls")
    search.add_argument("--test-clips", type=int, default=None, metavar="N",
                        help="evaluate base and found body on only the first N clips of the "
                             "test split (unset: all; 0: none)")
    search.add_argument("--keep-weight", type=float, default=0.0, metavar="W",
                        help="add W x the return on general motion (--keep-clips clips of the "
                             "training split) to the objective, so the found body keeps what "
                             "the base body can do (0: the targets only, the paper's)")
    search.add_argument("--keep-clips", type=int, default=6, metavar="N",
                        help="with --keep-weight: N training clips, the shortest of each "
                             "category in turn, most common first (each design costs their "
                             "frames too)")
    search.add_argument("--no-progress", action="store_true", help="no progress bar")
    _compute_options(search)
    search.set_defaults(func=cmd_search)

    cmp = sub.add_parser(
        "compare", formatter_class=_Formatter, help="PPO against CMA-ES at equal budgets",
        description="Run the PPO design policy and CMA-ES on the same target clips with the "
                    "same budget, seeds 0..K-1 each, every (method, seed) in DIR/METHOD_seedK "
                    "(a search folder: --resume goes on after a kill). Prints the table (best "
                    "return, success rate and MPJPE of the best design, wall-clock; mean ± std "
                    "over seeds) and writes DIR/compare.json, DIR/compare.md and "
                    "DIR/compare.png (best return so far vs control steps, mean and min-max "
                    "band over seeds).")
    _target_options(cmp, paths=False)
    cmp.add_argument("--budget", type=int, required=True, metavar="STEPS",
                     help="simulated control steps per run")
    cmp.add_argument("--seeds", type=int, default=3, metavar="K", help="seeds 0..K-1 per method")
    cmp.add_argument("--out", default="out/compare", metavar="DIR")
    cmp.add_argument("--resume", action="store_true", help="go on with the runs saved in DIR")
    cmp.add_argument("--sigma0", type=float, default=0.3,
                     help="CMA-ES initial step size and PPO's initial std")
    cmp.add_argument("--popsize", type=int, default=None,
                     help="CMA-ES candidates per generation / PPO designs per update")
    cmp.add_argument("--symmetric", action="store_true", help="search the symmetric half")
    cmp.add_argument("--objective", choices=tuple(OBJECTIVES), default="episode",
                     help="a clip's score: episode, clip or close (as search --objective)")
    cmp.add_argument("--keep-weight", type=float, default=0.0, metavar="W",
                     help="add W x the return on general motion (--keep-clips clips of the "
                          "training split) to the objective (0: the targets only)")
    cmp.add_argument("--keep-clips", type=int, default=6, metavar="N",
                     help="with --keep-weight: N training clips, the shortest of each "
                          "category in turn, most common first")
    cmp.add_argument("--no-progress", action="store_true", help="no progress bars")
    _compute_options(cmp)
    cmp.set_defaults(func=cmd_compare, clips=None)

    evaluate = sub.add_parser(
        "evaluate", formatter_class=_Formatter, help="score a CSV of designs on clips",
        description="Evaluate every design of a CSV (one per row; columns are the KEYs "
                    "`body --set` takes; missing columns and empty cells take the base value) "
                    "on the clips with the frozen controller. A bad row gets its error in the "
                    "output and the rest go on. The last stdout line is a JSON object.")
    evaluate.add_argument("designs", metavar="designs.csv")
    evaluate.add_argument("--clips", nargs="+", metavar="NAME|PATH",
                          help="clip names, motion files or folders (default: the checkpoint's "
                               "test split)")
    evaluate.add_argument("--out", default=None, metavar="results.csv",
                          help="one row per (design, clip); bad rows with their error")
    _compute_options(evaluate)
    evaluate.set_defaults(func=cmd_evaluate)

    categories = sub.add_parser(
        "categories", formatter_class=_Formatter, help="list categories with their clips",
        description="The categories of the library `search --category` looks in, with their "
                    "clips; the last stdout line is a JSON object {category: [clips]}.")
    categories.add_argument("--library", default=None, metavar="DIR",
                            help="a motion folder (default: the checkpoint's training library)")
    categories.add_argument("--checkpoint", default=str(SHIPPED), metavar="FILE")
    categories.add_argument("--mirrored", action="store_true", help="include mirrored copies")
    categories.set_defaults(func=cmd_categories)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    errors: tuple = (DesignError, BodyBuildError)
    if args.command == "motion":
        errors += _motion_errors()
    elif args.command in ("controller", "search", "compare", "evaluate", "categories"):
        errors += _controller_errors()
    try:
        return args.func(args)
    except errors as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"evo-design {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
