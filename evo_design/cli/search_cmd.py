"""``evo-design search``: find a body for target clips; and the pieces ``compare`` shares with it
(the evaluator's and a method's settings from the options, the resumable state's place, one
search run with its progress bar)."""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from bodies import Design, build_humanoid
from evo_design import report as reports
from evo_design import targets as clip_choice
from evo_design.errors import OptionError
from evo_design.search import METHODS


def evaluator_config(args: argparse.Namespace):
    """The evaluator's settings from the compute options (``--checkpoint``, ``--jobs``,
    ``--backend``/``--scheduler``, ``--absolute-positions``)."""
    from evo_design.evaluator import EvaluatorConfig
    if args.backend == "dask" and not args.scheduler:
        raise OptionError("--backend dask needs --scheduler ADDRESS (a Dask scheduler)")
    if args.scheduler and args.backend != "dask":
        raise OptionError("--scheduler is for --backend dask")
    if args.jobs < 1:
        raise OptionError(f"--jobs must be >= 1, got {args.jobs}")
    return EvaluatorConfig(checkpoint=str(args.checkpoint), jobs=args.jobs,
                           scheduler=args.scheduler if args.backend == "dask" else None,
                           relative_positions=not args.absolute_positions)


def method_config(args: argparse.Namespace, method: str, seed: int):
    """The settings of ``method`` (a key of ``METHODS``) from the shared options: ``--popsize``
    is CMA-ES's population and PPO's designs per update, ``--sigma0`` the initial step / std
    of both."""
    from bodies.design import parse_assignments
    from evo_design.constraints import parse_constraints
    fixed = tuple(parse_assignments(args.fix, option="--fix").items())
    init = init_design(args.init, preset=args.preset) if getattr(args, "init", None) else None
    return METHODS[method].config(budget=args.budget, popsize=args.popsize, sigma0=args.sigma0,
                                  symmetric=not args.asymmetric, seed=seed,
                                  objective=args.objective, keep_weight=args.keep_weight,
                                  fixed=fixed, constraints=parse_constraints(args.constrain),
                                  preset=args.preset,
                                  init=tuple(init.as_flat().items()) if init else (),
                                  **own_options(args, method))


def own_options(args: argparse.Namespace, method: str) -> dict:
    """The settings of ``method``'s own (``SearchMethod.options``) that the options give
    (``--emitter``, ``--emitters``, ``--cells`` for map-elites); ``OptionError`` names an
    option given for another method."""
    own = {}
    for other in METHODS.values():
        for name in other.options:
            value = getattr(args, name, None)
            if value is None:
                continue
            if name not in METHODS[method].options:
                raise OptionError(f"--{name} is for --method {other.name}, not {method}")
            own[name] = tuple(value) if isinstance(value, list) else value
    return own


def init_design(path: str, *, preset: str) -> Design:
    """The design ``--init`` names: a design JSON, or a search folder's ``best_design.json``;
    ``OptionError`` names the file when there is none, and the fields outside ``preset``'s
    ranges when the design lies outside them (a search cannot start outside its space)."""
    from evo_design.presets import preset_named
    p = Path(path)
    if p.is_dir():
        p = p / "best_design.json"
    if not p.is_file():
        raise OptionError(f"--init {path}: no design file (expected a design JSON or a search "
                          f"folder with best_design.json){'; ' + str(p) + ' is missing' if p != Path(path) else ''}")
    design = Design.load(p)
    outside = [r for r in preset_named(preset).outside(design)
               if not r.startswith(("tissue", "strength"))]   # what a search keeps in range
    if outside:
        raise OptionError(f"--init {p}: outside the {preset} preset's ranges ({'; '.join(outside[:4])}"
                          f"{' ...' if len(outside) > 4 else ''}); start a search in --preset free")
    return design


def write_report_apart(out: Path, *, library: str | None) -> str:
    """``evo-design report OUT`` in a process of its own (the search's controller, recorded in
    its result): the path of the page. Rendered inside the search's process, MuJoCo's EGL
    render of the page's video hung in 2 of 3 CI runs, beside the evaluator's live loky worker
    pool; a fresh process never did. The child's stderr passes through; a failure exits with
    its message (the finished search is kept)."""
    from joblib.externals.loky import get_reusable_executor
    get_reusable_executor().shutdown(wait=True)          # the search's workers are done
    cmd = [sys.executable, "-m", "evo_design.cli", "report", str(out)]
    if library:
        cmd += ["--library", str(library)]
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
    if proc.returncode != 0:
        raise OptionError(f"{out}: the search is finished, but its report page was not "
                          f"written (`evo-design report {out}` exited {proc.returncode})")
    return json.loads(proc.stdout.strip().splitlines()[-1])["report"]


def state_path(out: Path, method: str, resume: bool, *, quiet: bool = False) -> Path:
    """Where ``method``'s search state lives in ``out``, checked against ``--resume`` and
    against a search of another method saved there."""
    for other in METHODS.values():
        if other.name != method and (out / other.state_file).exists():
            raise OptionError(f"{out} holds a {other.name} search ({other.state_file}); choose "
                              f"another --out for a {method} search")
    path = out / METHODS[method].state_file
    if path.exists() and not resume:
        raise OptionError(f"{out} holds a search already ({path.name}); pass --resume to go on "
                          "with it, or choose another --out")
    if resume and not path.exists() and not quiet:
        print(f"nothing saved in {out} yet: starting a new search", file=sys.stderr)
    return path


def run_search(method: str, targets: list, config, *, evaluator, state_path: Path, resume: bool,
               history_csv: Path, progress: bool, desc: str, keep: Sequence = ()):
    """One search of ``method`` with a progress bar over the budget (control steps);
    ``history_csv`` is written every 10 generations and at the end."""
    from tqdm import tqdm
    from evo_design.search.common import SearchSpace, write_history_csv

    bar = tqdm(total=config.budget, unit="step", file=sys.stderr, dynamic_ncols=True,
               disable=not progress, desc=desc)

    def on_result(r):
        bar.update(r.steps)

    def on_generation(history):
        bar.set_postfix(gen=history[-1].generation + 1,
                        best=f"{max(e.objective for e in history):.2f}")
        if (history[-1].generation + 1) % 10 == 0:
            write_history_csv(history_csv, history, space=SearchSpace.of(config))

    try:
        result = METHODS[method].run(targets, evaluator=evaluator, config=config,
                                     state_path=state_path, resume=resume, keep_clips=keep,
                                     on_start=bar.update, on_result=on_result,
                                     on_generation=on_generation)
    finally:
        bar.close()
    write_history_csv(history_csv, result.history, space=SearchSpace.of(config))
    return result


def make_parsimonious(args: argparse.Namespace, result, config, targets: list, *, evaluator,
                      keep: Sequence = (), label: str = "") -> dict | None:
    """The parsimony pass on a finished search's best design (``--parsimony-designs``, default
    ``parsimony.default_designs``; ``--parsimony-steps``, a cap on its control steps; either
    0: none): ``result.best`` becomes the pass's design; returns what the pass did (None when
    it had no room for a design)."""
    from evo_design.search.common import SearchSpace, best_evaluation, search_clips
    from evo_design.search.parsimony import default_designs, simplify
    designs = (default_designs(len(result.history)) if args.parsimony_designs is None
               else args.parsimony_designs)
    steps = args.parsimony_steps
    if designs < 0:
        raise OptionError(f"--parsimony-designs must be >= 0, got {designs}")
    if steps is not None and steps < 0:
        raise OptionError(f"--parsimony-steps must be >= 0, got {steps}")
    if not 0.0 < args.parsimony_keep <= 1.0:
        raise OptionError(f"--parsimony-keep must be in (0, 1], got {args.parsimony_keep}")
    cost = sum(c.n_frames - 1 for c in search_clips(targets, keep, config.keep_weight))
    if designs < 1 or (steps is not None and steps < cost):
        return None
    space = SearchSpace.of(config)
    best = best_evaluation(result.history)
    done = simplify(np.array(best.x), best, result.base_objective, space=space,
                    evaluator=evaluator, clips=targets, config=config, keep_clips=keep,
                    designs=designs, steps=steps, keep=args.parsimony_keep)
    result.best = space.design(done.x)
    print(f"{label}parsimony: {done.moved_before} -> {done.moved_after} coordinates "
          f"({done.fields_before} -> {done.fields_after} fields) moved from the start, "
          f"objective {best.objective:.3f} -> {done.objective:.3f}, "
          f"{len(done.evaluations)} designs, {done.steps} control steps", file=sys.stderr)
    return {"steps": done.steps, "evaluations": len(done.evaluations), "designs": designs,
            "keep": args.parsimony_keep, "moved_before": done.moved_before,
            "moved_after": done.moved_after, "fields_before": done.fields_before,
            "fields_after": done.fields_after, "objective_before": best.objective,
            "objective_after": done.objective}


ELITES_SHOWN = 8
"""Bodies ``elites.png`` shows side by side."""


def write_archive(out: Path, result, config, *, clip) -> dict:
    """A MAP-Elites search's own outputs: ``out/archive.csv`` (one row per elite),
    ``out/archive.png`` (the grid, each cell coloured by its elite's objective, succeeding
    elites marked) and ``out/elites.png`` (``ELITES_SHOWN`` distinct elites side by side at one
    scale, posed at ``clip``'s middle frame too: ``map_elites.shown_elites``). Returns
    ``result.json``'s ``archive`` entry: the grid, the elites' counts, the succeeding ones'
    height and mass spans, the pictures' paths."""
    from evo_design.plots import save_archive, save_bodies
    from evo_design.search.common import SearchSpace
    from evo_design.search.map_elites import DESCRIPTORS, shown_elites, write_archive_csv
    space = SearchSpace.of(config)
    write_archive_csv(out / "archive.csv", result, space=space)
    wins = [e for e in result.elites if e.succeeds]
    entry = {"descriptors": list(DESCRIPTORS), "cells": list(result.cells),
             "ranges": [list(r) for r in result.ranges], "emitter": result.emitter,
             "elites": len(result.elites), "succeeding": len(wins),
             "coverage": len(result.elites) / float(np.prod(result.cells)),
             "succeeding_height_m": [min(e.height_m for e in wins), max(e.height_m for e in wins)]
             if wins else None,
             "succeeding_mass_kg": [min(e.mass_kg for e in wins), max(e.mass_kg for e in wins)]
             if wins else None, "csv": str(out / "archive.csv")}
    save_archive(out / "archive.png", [(e.cell, e.evaluation.objective, e.succeeds)
                                       for e in result.elites],
                 cells=result.cells, ranges=result.ranges,
                 title=f"MAP-Elites ({result.emitter}): {len(result.elites)} elites, "
                       f"{len(wins)} succeed on {clip.name}",
                 value_label=_objective_name(config))
    entry["archive_png"] = str(out / "archive.png")
    shown = shown_elites(result.elites, ELITES_SHOWN)
    entry["shown"] = [e.evaluation.index for e in shown]
    try:
        save_bodies(out / "elites.png",
                    [(f"{'ok' if e.succeeds else 'fails'} {e.evaluation.mpjpe:.0f} mm",
                      build_humanoid(space.design(np.array(e.evaluation.x)))) for e in shown],
                    clip=clip)
        entry["elites_png"] = str(out / "elites.png")
    except Exception as err:  # noqa: BLE001 - no OpenGL must not lose a finished search
        print(f"warning: elites.png not rendered ({err})", file=sys.stderr)
    return entry


def write_updates(folder: Path, result) -> None:
    """``folder/ppo_updates.csv`` for a method that reports per-update statistics (PPO)."""
    updates = getattr(result, "updates", None)
    if updates is not None:
        reports.write_updates_csv(folder / "ppo_updates.csv", updates)


def _objective_name(config) -> str:
    """What a search's objective is called in its messages: the paper's is the return."""
    return "return" if config.objective == "episode" and not config.keep_weight else "objective"


def _names(clips: Sequence, n: int) -> str:
    return f"{', '.join(c.name for c in clips[:n])}{' ...' if len(clips) > n else ''}"


def choose_targets(args: argparse.Namespace, info: dict) -> list:
    """The target clips the options ``--clip``/``--clips``/``--category`` name
    (``OptionError`` when they name none)."""
    targets = clip_choice.target_clips(info, specs=args.clip or args.clips, category=args.category,
                                       library_dir=args.library, mirrored=args.mirrored,
                                       include_scene=args.include_scene)
    if not targets:
        raise OptionError("no target clips")
    return targets


def check_test_clips(args: argparse.Namespace) -> None:
    """``--test-clips`` is unset or >= 0."""
    if args.test_clips is not None and args.test_clips < 0:
        raise OptionError(f"--test-clips must be >= 0, got {args.test_clips}")


def targets_and_tests(args: argparse.Namespace, info: dict) -> tuple[list, list]:
    """(the target clips, the first ``--test-clips`` of the checkpoint's test split)."""
    return (choose_targets(args, info),
            clip_choice.test_split(info, args.test_clips, include_scene=args.include_scene))


def cmd_search(args: argparse.Namespace) -> int:
    from evo_design.evaluator import Evaluator, ResultStore

    check_test_clips(args)
    method = args.method
    title = METHODS[method].title
    config = method_config(args, method, args.seed)
    out = Path(args.out)
    state = state_path(out, method, args.resume)
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    with Evaluator(evaluator_config(args), store=ResultStore(out / "evaluations.jsonl")) as ev:
        info = ev.controller_info
        targets, tests = targets_and_tests(args, info)
        keep = clip_choice.keep_clips(info, keep_weight=args.keep_weight, count=args.keep_clips,
                                      targets=targets, include_scene=args.include_scene)
        print(f"searching ({title}) for a body for {len(targets)} clip(s): {_names(targets, 6)}; "
              f"budget {config.budget} control steps"
              + (f"; keeping {', '.join(c.name for c in keep)} (weight {config.keep_weight})"
                 if keep else ""), file=sys.stderr)
        result = run_search(method, targets, config, evaluator=ev, state_path=state,
                            resume=args.resume, history_csv=out / "history.csv",
                            progress=not args.no_progress, desc=method, keep=keep)
        if hasattr(result, "elites"):        # MAP-Elites: the archive is the answer
            parsimony = None
            print("parsimony: not run for map-elites (it would move the elites out of their "
                  "cells; the archive is the answer)", file=sys.stderr)
        else:
            parsimony = make_parsimonious(args, result, config, targets, evaluator=ev, keep=keep)
        print(f"search done: {result.stop}; {result.steps} control steps, {len(result.history)} "
              f"designs, {result.generations} generations; {_objective_name(config)} "
              f"{result.base_objective:.3f} "
              f"(base) -> {result.best_objective:.3f} (found)", file=sys.stderr)
        base = Design.default()
        report = reports.before_after(ev, base, result.best, targets, tests,
                                      objective=config.objective)
    result.best.save(out / "best_design.json")
    humanoid = build_humanoid(result.best)
    humanoid.export(out)
    base_body = build_humanoid(base)
    steps, best = result.best_curve()
    from evo_design.plots import save_bodies, save_curves
    title = f"{title}, {len(targets)} clip{'s' if len(targets) != 1 else ''}: {_names(targets, 3)}"
    save_curves(out / "curve.png", [(f"{method} (seed {config.seed})", steps, best)], title=title)
    pictures = {"curve": str(out / "curve.png")}
    try:
        save_bodies(out / "bodies.png", [("base", base_body), ("found", humanoid)],
                    clip=targets[0])
        pictures["bodies"] = str(out / "bodies.png")
    except Exception as err:  # noqa: BLE001 - no OpenGL must not lose a finished search
        print(f"warning: bodies.png not rendered ({err})", file=sys.stderr)
    document = reports.result_document(report, method=method, config=config, result=result,
                                       targets=targets, tests=tests, keep=keep,
                                       checkpoint=args.checkpoint, base_body=base_body,
                                       found_body=humanoid)
    document["parsimony"] = parsimony
    if hasattr(result, "elites"):
        document["archive"] = write_archive(out, result, config, clip=targets[0])
        pictures["archive"] = document["archive"]["archive_png"]
        if document["archive"].get("elites_png"):
            pictures["elites"] = document["archive"]["elites_png"]
    write_updates(out, result)
    reports.write_json(out / "result.json", document)
    checks = document["checks"]
    print(reports.before_after_table(report, document["bodies"]))
    for warning in checks["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    if args.report:
        pictures["report"] = write_report_apart(out, library=args.library)
        print(f"report: {pictures['report']}")
    seconds = time.perf_counter() - t0
    metrics = {label: {p: {k: report[label][p][k] for k in reports.METRICS}
                       for p in ("target", "test_split")} for label in ("base", "best")}
    print(json.dumps(reports.finite({"out": str(out), "method": method, "steps": result.steps,
                                     "evaluations": len(result.history),
                                     "base_objective": result.base_objective,
                                     "best_objective": result.best_objective,
                                     "seconds": seconds, **metrics,
                                     "warnings": checks["warnings"], **pictures})))
    return 0
