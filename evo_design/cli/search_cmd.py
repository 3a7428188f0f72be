"""``evo-design search``: find a body for target clips; and the pieces ``compare`` shares with it
(the evaluator's and a method's settings from the options, the resumable state's place, one
search run with its progress bar)."""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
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
    ``--backend``/``--scheduler``, ``--absolute-positions``, ``--references``)."""
    from evo_design.evaluator import EvaluatorConfig
    if args.backend == "dask" and not args.scheduler:
        raise OptionError("--backend dask needs --scheduler ADDRESS (a Dask scheduler)")
    if args.scheduler and args.backend != "dask":
        raise OptionError("--scheduler is for --backend dask")
    if args.jobs < 1:
        raise OptionError(f"--jobs must be >= 1, got {args.jobs}")
    return EvaluatorConfig(checkpoint=str(args.checkpoint), jobs=args.jobs,
                           scheduler=args.scheduler if args.backend == "dask" else None,
                           relative_positions=not args.absolute_positions,
                           references=getattr(args, "references", None))


def method_config(args: argparse.Namespace, method: str, seed: int):
    """The settings of ``method`` (a key of ``METHODS``) from the shared options: ``--popsize``
    is CMA-ES's population and PPO's designs per update, ``--sigma0`` the initial step / std
    of both."""
    from bodies.design import parse_assignments
    from evo_design.constraints import parse_constraints
    fixed = tuple(parse_assignments(args.fix, option="--fix").items())
    init = init_design(args.init, preset=args.preset) if getattr(args, "init", None) else None
    return METHODS[method].config(budget=args.budget, popsize=args.popsize, sigma0=args.sigma0,
                                  symmetric=args.symmetric, seed=seed,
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


REPORT_TIMEOUT_S = 1200.0
"""``search --report-timeout``'s default: the most seconds the report page may take. A page
costs its clip's frames (two rollouts, the glTF, the video of both bodies). Measured: 46-60 s
for humanoid3d_jump (53 frames) with the shipped controller on 2 cores shared with other work
(load ~16), of which ~5 s is the process starting; at that rate 20 minutes covers a clip of
~1,300 frames, and a search's own default budget takes hours, so a hung report costs little
beside it."""


@dataclass
class ReportOutcome:
    """How ``search --report``'s page went: ``result.json`` is kept whatever this says."""

    status: str                # "written", "failed" (the command exited non-zero) or "timed out"
    seconds: float             # wall-clock of the report's process
    path: str | None = None    # the page, when written
    detail: str = ""           # what went wrong, for the warning

    def entry(self) -> dict:
        """The search's JSON line's fields: ``report`` (the page's path, or None),
        ``report_status``, ``report_seconds``."""
        return {"report": self.path, "report_status": self.status,
                "report_seconds": round(self.seconds, 3)}


def run_limited(cmd: Sequence[str], *, timeout: float) -> tuple[int | None, str, float]:
    """Run ``cmd`` in a process group of its own with its stdout captured and its stderr
    passed through: (exit status, or None when it ran past ``timeout`` seconds; its stdout; its
    wall-clock). A process that runs past the limit, or is left running when this one is
    interrupted, is killed with its whole group (its own children, ffmpeg's say), so nothing it
    started outlives it or holds this process's pipes."""
    if not timeout > 0:
        raise OptionError(f"--report-timeout must be > 0 seconds, got {timeout}")
    t0 = time.perf_counter()
    proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        stdout, _ = proc.communicate(timeout=timeout)
        return proc.returncode, stdout, time.perf_counter() - t0
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        return None, "", time.perf_counter() - t0
    except BaseException:
        _kill_group(proc)
        raise
    finally:
        _kill_group(proc, only_left=True)


def _kill_group(proc: subprocess.Popen, *, only_left: bool = False) -> None:
    """SIGKILL ``proc``'s process group (``start_new_session``: its id is ``proc.pid``) and
    reap ``proc``; ``only_left``: what is left of the group once ``proc`` has exited."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass                                   # the group is gone already
    if not only_left:
        proc.communicate()


def write_report_apart(out: Path, *, library: str | None, timeout: float) -> ReportOutcome:
    """``evo-design report OUT`` in a process of its own (the search's controller, recorded in
    its result), under a limit of ``timeout`` seconds (``run_limited``): a page that fails or
    runs out of time is a warning naming how to build it later, never an error, since the
    search it shows is finished and saved. The search's workers are shut down first, so the
    report has the cores and the memory to itself (loky hands back joblib's pool, or, asked
    with other arguments than joblib's, shuts it down and makes a new one: either is shut
    down here). In CI the page once hung inside MuJoCo's renderer when it was rendered in the
    search's own process; never reproduced here (a render in a process with two live loky
    workers finished), the limit is what keeps a search from hanging on it."""
    from joblib.externals.loky import get_reusable_executor
    get_reusable_executor().shutdown(wait=True)          # the search's workers are done
    cmd = [sys.executable, "-m", "evo_design.cli", "report", str(out)]
    if library:
        cmd += ["--library", str(library)]
    code, stdout, seconds = run_limited(cmd, timeout=timeout)
    later = f"`evo-design report {out}` builds it later"
    if code is None:
        outcome = ReportOutcome("timed out", seconds,
                                detail=f"not written within --report-timeout {timeout:g} s "
                                       f"(its process was killed); {later}")
    elif code != 0:
        outcome = ReportOutcome("failed", seconds,
                                detail=f"`evo-design report {out}` exited {code}; {later}")
    else:
        try:
            return ReportOutcome("written", seconds,
                                 path=json.loads(stdout.strip().splitlines()[-1])["report"])
        except (IndexError, ValueError, KeyError, TypeError):
            outcome = ReportOutcome("failed", seconds, detail=f"`evo-design report {out}` "
                                    f"printed no page's path; {later}")
    print(f"warning: the search is finished and saved, but its report page is not: "
          f"{outcome.detail}", file=sys.stderr)
    return outcome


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
                          "with it, --rescore to start over (it is kept aside), or choose "
                          "another --out")
    if resume and not path.exists() and not quiet:
        print(f"nothing saved in {out} yet: starting a new search", file=sys.stderr)
    return path


def start_over(path: Path, rescore: bool) -> None:
    """With ``--rescore``: set the folder or file ``path`` aside (renamed
    ``NAME.rescored-<UTC time>`` beside it: ``evo_design.judge.set_aside``; an empty folder is
    left), saying so on stderr, so that nothing stored there is reused and nothing is lost."""
    from evo_design.judge import set_aside
    if not rescore or (path.is_dir() and not any(path.iterdir())):
        return
    moved = set_aside(path)
    if moved is not None:
        print(f"--rescore: set the old {path} aside as {moved}; scoring afresh", file=sys.stderr)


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
    if args.report and not args.report_timeout > 0:
        raise OptionError(f"--report-timeout must be > 0 seconds, got {args.report_timeout:g}")
    method = args.method
    title = METHODS[method].title
    config = method_config(args, method, args.seed)
    out = Path(args.out)
    start_over(out, args.rescore)
    resume = args.resume and not args.rescore
    state = state_path(out, method, resume)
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
                            resume=resume, history_csv=out / "history.csv",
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
    document["judge"] = ev.judge.record()     # the judge that gave every score in it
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
        outcome = write_report_apart(out, library=args.library, timeout=args.report_timeout)
        pictures.update(outcome.entry())
        if outcome.path:
            print(f"report: {outcome.path}")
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
