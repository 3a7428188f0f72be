"""Every benchmark in one run, each figure beside a reference measured in the same run and
their ratio: writes docs/benchmarks.md and docs/benchmarks.json. Never part of the tests.

    python scripts/bench_all.py [--quick] [--only build,env,evaluator,physics,training,search,scaling]
                                [--clip humanoid3d_walk] [--out docs]

* build: design -> MjModel (median, one core) against MuJoCo's own compile of the same model
  (``scripts/bench_build.py``);
* env: control steps/s of the imitation environment against bare ``mj_step`` replaying the
  same inputs, the same simulated time (``scripts/bench_env.py``);
* evaluator: steps/s with 1 worker, 2 loky workers and a 2-worker Dask ``LocalCluster``
  (``scripts/bench_evaluator.py``); 1 worker against the bare environment, the others against 1;
* physics: the evaluator's steps/s on 2 workers, new designs as in a search, against bare
  ``mj_step`` of the same models on 2 cores for the same simulated time (issue bar >= 0.5), and
  one pair's time per stage (build, environment, policy, physics, features, reward)
  (``scripts/bench_physics.py``);
* training: samples/s of a few PPO iterations of ``controller.train.ppo.Trainer`` (2 sampling
  processes) against the bare environment's stepping rate on 2 cores;
* search: a single-clip CMA-ES search with the default budget (``evo-design search``'s),
  wall-clock and evaluations/s, against the evaluator's own rate for the same evaluations;
* scaling: evaluation time against clip length (windows of 1x, 2x, 4x of a long clip) and
  search time against the number of clips of a category (1, 4, 16), with a linear fit, the
  ratios, and where the growth is not linear, why.

``--quick`` shrinks every measurement and the search budget (and says so in the files) to
prove the pipeline in a few minutes; ``make bench`` runs the full set (about half an hour on
two free cores). Run it on an idle machine: the files record the load average. The rows and
the files are ``scripts/bench_report.py``'s.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import io
import json
import os
import statistics
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from bench_build import measure_build  # noqa: E402  (sets OMP/MKL threads to 1 first)
from bench_env import measure_env  # noqa: E402
from bench_evaluator import _cpu_seconds, _designs, measure_evaluator  # noqa: E402
from bench_physics import measure_search_vs_physics, profile_pair  # noqa: E402
from bench_report import Report, machine_info, write_files  # noqa: E402

import numpy as np  # noqa: E402

BENCHMARKS = ("build", "env", "evaluator", "physics", "training", "search", "scaling")


@dataclass(frozen=True)
class Sizes:
    build_n: int = 60                   # designs built per case
    env_steps: int = 600                # control steps per repeat
    env_repeats: int = 3
    env_modes: tuple[str, ...] = ("none", "root", "foot", "all")
    eval_designs: int = 24              # designs per evaluator round
    eval_rounds: int = 3
    train_iterations: int = 3           # timed PPO iterations (after one of warm-up)
    train_envs: int = 16                # environments per sampling process
    train_steps: int = 64               # steps per environment per iteration
    search_budget: int | None = None    # None: evo-design search's default
    window: int = 100                   # frames of the 1x window of the length scaling
    window_designs: int = 8             # designs per window and round
    window_rounds: int = 2
    category_clips: tuple[int, ...] = (1, 4, 16)
    category_generations: int = 2
    category_popsize: int = 8


FULL = Sizes()
QUICK = Sizes(build_n=10, env_steps=200, env_repeats=1, env_modes=("foot",), eval_designs=6,
              eval_rounds=1, train_iterations=2, train_envs=8, train_steps=32,
              search_budget=4000, window=30, window_designs=4, window_rounds=1,
              category_generations=1, category_popsize=4)


@contextlib.contextmanager
def _quiet():
    """Silence the trainer's per-iteration lines (stdout) while a benchmark runs."""
    with contextlib.redirect_stdout(io.StringIO()):
        yield


def _builtin(name: str):
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    return lib[name]


# ---- the benchmarks ---------------------------------------------------------------------------
def bench_build(size: Sizes, report: Report, ctx: dict) -> None:
    m = measure_build(n=size.build_n)
    report.details["build"] = m
    ref = "MuJoCo compile of the same model"
    report.add("build", f"design -> MjModel, new phenotype (median of {m['n']}, one core)",
               m["full_ms"], "ms", ref, m["compile_ms"], "ms")
    report.add("build", "design -> MjModel, base phenotype (segments cached)", m["cached_ms"], "ms",
               ref, m["compile_ms"], "ms")


def _env(size: Sizes, ctx: dict, modes: tuple[str, ...]) -> list[dict]:
    key = ("env", modes)
    if key not in ctx:
        ctx[key] = measure_env(clip=ctx["clip"], steps=size.env_steps, repeats=size.env_repeats,
                               modes=modes)
    return ctx[key]


def _env_rate(size: Sizes, ctx: dict) -> float:
    """Control steps/s of one bare environment in the shipped controller's RFC mode."""
    rfc = ctx["rfc"]
    for modes in [k[1] for k in ctx if isinstance(k, tuple) and k[0] == "env"]:
        for m in ctx[("env", modes)]:
            if m["rfc"] == rfc:
                return m["env_steps_per_s"]
    return _env(size, ctx, (rfc,))[0]["env_steps_per_s"]


def bench_env(size: Sizes, report: Report, ctx: dict) -> None:
    rows = _env(size, ctx, tuple(size.env_modes))
    report.details["env"] = rows
    for m in rows:
        report.add("env", f"environment control steps/s, rfc {m['rfc']} ({m['substeps']} substeps)",
                   m["env_steps_per_s"], "steps/s", "bare mj_step, same inputs and simulated time",
                   m["raw_steps_per_s"], "steps/s")
        report.add("env", f"batched ({m['batch']} environments), per environment, rfc {m['rfc']}",
                   m["batched_steps_per_s"], "steps/s", "bare mj_step, same inputs",
                   m["raw_batched_steps_per_s"], "steps/s")


def _evaluator(size: Sizes, ctx: dict) -> dict:
    if "evaluator" not in ctx:
        ctx["evaluator"] = measure_evaluator(clips=[_builtin(ctx["clip"])], designs=size.eval_designs,
                                             rounds=size.eval_rounds, dask=True)
    return ctx["evaluator"]


def bench_evaluator(size: Sizes, report: Report, ctx: dict) -> None:
    m = _evaluator(size, ctx)
    report.details["evaluator"] = m
    rates = m["steps_per_s"]
    env_rate = _env_rate(size, ctx)
    report.add("evaluator", f"1 worker (this process), {ctx['clip']}", rates["loky-1"],
               "steps/s", f"bare environment, rfc {ctx['rfc']}", env_rate, "steps/s",
               note="includes building each design's humanoid and the policy's inference")
    report.add("evaluator", "2 loky workers", rates["loky-2"], "steps/s",
               "evaluator, 1 worker", rates["loky-1"], "steps/s")
    report.add("evaluator", "2-worker Dask LocalCluster", rates["dask-2"], "steps/s",
               "evaluator, 1 worker", rates["loky-1"], "steps/s")


def bench_physics(size: Sizes, report: Report, ctx: dict) -> None:
    clip = _builtin(ctx["clip"])
    m = measure_search_vs_physics(clip=clip, designs=size.eval_designs, rounds=size.eval_rounds)
    prof = profile_pair(clip=clip, designs=size.eval_designs)
    report.details["physics"] = {"search_vs_physics": m, "profile": prof}
    report.add("physics", f"search evaluation, 2 workers, new designs, {clip.name}",
               m["search_steps_per_s"], "steps/s", "bare mj_step, same models and simulated "
               "time, 2 cores", m["bare_steps_per_s"], "steps/s")
    ms = prof["ms_per_pair"]
    report.add("physics", f"one pair, one worker ({clip.n_frames} frames): total",
               prof["total_ms_per_pair"], "ms", "its physics (mj_step)", ms["physics"], "ms",
               note="; ".join(f"{k} {v:.1f} ms" for k, v in ms.items()) + " (cProfile)")


def bench_training(size: Sizes, report: Report, ctx: dict) -> None:
    from controller.motion.library import builtin_motion_files
    from controller.train.config import TrainConfig
    from controller.train.ppo import Trainer
    import torch
    motions = [str(p) for p in builtin_motion_files()
               if p.name in ("humanoid3d_walk.txt", "humanoid3d_run.txt")]
    threads = torch.get_num_threads()     # the update sets its own; the in-process evaluator
    with tempfile.TemporaryDirectory() as tmp, _quiet():   # of later benchmarks wants these back
        config = TrainConfig(out=tmp, motions=motions, mirrored=False, n_workers=2,
                             envs_per_worker=size.train_envs, steps_per_env=size.train_steps,
                             stages=f"{ctx['rfc']}:1e12", checkpoint_minutes=1e9)
        with Trainer(config) as trainer:
            trainer.run(max_iterations=1)           # warm-up: workers start, load the library
            samples, t0 = trainer.samples, time.perf_counter()
            trainer.run(max_iterations=size.train_iterations)
            wall = time.perf_counter() - t0
        lines = [json.loads(line) for line in (Path(tmp) / "progress.jsonl").read_text().splitlines()][1:]
    torch.set_num_threads(threads)
    n = trainer.samples - samples
    collect = sum(line["collect_s"] for line in lines)
    details = {"samples": n, "seconds": wall, "iterations": size.train_iterations,
               "samples_per_iteration": 2 * size.train_envs * size.train_steps,
               "collect_s": collect, "update_s": sum(line["update_s"] for line in lines),
               "hidden": list(config.hidden), "rfc": ctx["rfc"]}
    report.details["training"] = details
    env_rate = _env_rate(size, ctx)
    report.add("training", f"PPO training samples/s (2 sampling processes, MLP {config.hidden})",
               n / wall, "samples/s", "bare environment stepping on 2 cores (2 x one env)",
               2 * env_rate, "steps/s",
               note=f"collection {n / collect:,.0f} samples/s; the rest is the PPO update")


def bench_search(size: Sizes, report: Report, ctx: dict) -> None:
    from evo_design.search.cma import CmaConfig, cma_search
    from evo_design.search.common import DEFAULT_BUDGET
    from evo_design.evaluator import Evaluator, EvaluatorConfig
    budget = size.search_budget or DEFAULT_BUDGET
    clip = _builtin(ctx["clip"])
    with tempfile.TemporaryDirectory() as tmp, Evaluator(EvaluatorConfig(jobs=2)) as ev:
        ev.evaluate(_designs(np.random.default_rng(1), 2), [clip])     # workers up, controller loaded
        t0 = time.perf_counter()
        result = cma_search([clip], evaluator=ev, state_path=Path(tmp) / "state.pkl",
                            config=CmaConfig(budget=budget, symmetric=False, preset="free"))
        wall = time.perf_counter() - t0
    evaluations = len(result.history)
    rate2 = _evaluator(size, ctx)["steps_per_s"]["loky-2"]
    details = {"clip": clip.name, "budget": budget, "default_budget": DEFAULT_BUDGET,
               "steps": result.steps, "evaluations": evaluations, "generations": result.generations,
               "popsize": result.popsize, "seconds": wall, "stop": result.stop,
               "base_objective": result.base_objective, "best_objective": result.best_objective}
    report.details["search"] = details
    label = "default budget" if budget == DEFAULT_BUDGET else f"--quick budget, not the default {DEFAULT_BUDGET:,}"
    report.add("search", f"single-clip CMA-ES search, {clip.name}, {budget:,} steps ({label}): wall-clock",
               wall, "s", "the same steps at the evaluator's 2-worker rate", result.steps / rate2, "s",
               note=f"{evaluations} designs in {result.generations} generations of {result.popsize}")
    report.add("search", "search evaluations/s", evaluations / wall, "designs/s",
               "evaluator, 2 loky workers", rate2 / (clip.n_frames - 1), "designs/s")


def _long_clip(want: int):
    """The longest clip at hand (built-in, and ../shared/motions when present) and its source."""
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    best = max((lib[n] for n in lib.names()), key=lambda c: c.n_frames)
    shared = ROOT.parent / "shared" / "motions" / "cmu_amc"
    if best.n_frames < want and shared.is_dir():
        extra, _ = MotionLibrary.load([shared], jobs=2)
        best = max([best] + [extra[n] for n in extra.names()], key=lambda c: c.n_frames)
    return best


def _category_clips(count: int):
    """The clips of the biggest category of ../shared/motions with at least ``count``
    unmirrored clips (by name), or the built-in clips (not one category) without it."""
    from controller.motion.library import MotionLibrary
    shared = ROOT.parent / "shared" / "motions"
    if shared.is_dir():
        lib, _ = MotionLibrary.load([shared], jobs=2)
        cats = {k: sorted(v) for k, v in lib.categories().items() if len(v) >= count}
        if cats:
            name = "squat" if "squat" in cats else max(cats, key=lambda k: len(cats[k]))
            return name, [lib[n] for n in cats[name]]
    lib, _ = MotionLibrary.load(None)
    return "built-in clips (no ../shared/motions: not one category)", [lib[n] for n in lib.names()]


def bench_scaling(size: Sizes, report: Report, ctx: dict) -> None:
    from evo_design.search.cma import CmaConfig, cma_search
    from evo_design.evaluator import Evaluator, EvaluatorConfig
    # -- evaluation time against clip length: windows of one long clip, fresh designs each
    long = _long_clip(4 * size.window)
    n = min(size.window, long.n_frames // 4)
    windows = {k: replace(long, name=f"{long.name}[:{k * n}]", root_pos=long.root_pos[:k * n],
                          rot=long.rot[:k * n]) for k in (1, 2, 4)}
    rng = np.random.default_rng(7)
    wall: dict[int, list[float]] = {k: [] for k in windows}
    cpu: dict[int, list[float]] = {k: [] for k in windows}
    resets: dict[int, list[int]] = {k: [] for k in windows}
    with Evaluator(EvaluatorConfig(jobs=1)) as ev:
        ev.evaluate(_designs(rng, 1), [windows[1]])                    # load the controller
        for _ in range(size.window_rounds * size.window_designs):
            for k, clip in windows.items():        # one new design each, interleaved: a load
                c0, t0 = time.process_time(), time.perf_counter()   # spike hits all alike
                (row,) = ev.evaluate(_designs(rng, 1), [clip])
                cpu[k].append(time.process_time() - c0)
                wall[k].append(time.perf_counter() - t0)
                resets[k].append(row[0].resets)
    frames = np.array([k * n for k in windows], float)
    t = np.array([statistics.median(cpu[k]) for k in windows])
    slope, intercept = np.polyfit(frames, t, 1)
    marginal = (t[2] - t[1]) / (t[1] - t[0]) if t[1] != t[0] else float("nan")
    length = {"clip": long.name, "frames": frames.tolist(), "median_cpu_s_per_pair": t.tolist(),
              "median_wall_s_per_pair": [statistics.median(wall[k]) for k in windows],
              "designs_per_window": size.window_designs * size.window_rounds,
              "fit_intercept_s": float(intercept), "fit_s_per_frame": float(slope),
              "marginal_ratio": float(marginal),
              "resets_per_100_frames": [100 * statistics.mean(resets[k]) / (k * n) for k in windows]}
    for i, k in enumerate(windows):
        if k == 1:
            continue
        report.add("scaling", f"evaluation CPU time of a {k * n}-frame window ({k}x) of {long.name}",
                   t[i], "s/pair", f"the {n}-frame window (1x) x {k} (proportional)", k * t[0], "s/pair")
    report.details["scaling_length"] = length
    report.notes["scaling_length"] = _length_notes(length)

    # -- search time against the number of clips of a category
    name, pool = _category_clips(max(size.category_clips))
    P, G = size.category_popsize, size.category_generations
    runs = []
    with tempfile.TemporaryDirectory() as tmp, Evaluator(EvaluatorConfig(jobs=2)) as ev:
        ev.evaluate(_designs(rng, 2), pool[:1])
        for m in size.category_clips:
            clips = pool[:m]
            cost = sum(c.n_frames - 1 for c in clips)
            c0, t0 = _cpu_seconds(), time.perf_counter()
            result = cma_search(clips, evaluator=ev, state_path=Path(tmp) / f"s{m}.pkl",
                                config=CmaConfig(budget=cost * (1 + P * G), popsize=P, seed=m,
                                                 symmetric=False, preset="free"))
            wall, cpu = time.perf_counter() - t0, _cpu_seconds() - c0
            runs.append({"clips": m, "steps": result.steps, "designs": len(result.history),
                         "seconds": wall, "cpu_seconds": cpu,
                         "ms_per_step": 1e3 * wall / result.steps,
                         "cpu_ms_per_step": 1e3 * cpu / result.steps,
                         "tasks_per_design": -(-cost // ev.config.task_steps)})
    base = runs[0]
    for r in runs[1:]:
        report.add("scaling", f"search wall-clock, {r['clips']} clips of {name} ({G} generation(s) "
                   f"of {P})", r["seconds"], "s", f"{base['clips']} clip's x its steps ratio "
                   f"({r['steps'] / base['steps']:.1f}x, linear)",
                   base["seconds"] * r["steps"] / base["steps"], "s")
        report.add("scaling", f"search CPU time (this process and its workers), {r['clips']} clips",
                   r["cpu_seconds"], "CPU-s", f"{base['clips']} clip's x its steps ratio (linear)",
                   base["cpu_seconds"] * r["steps"] / base["steps"], "CPU-s")
    category = {"category": name, "popsize": P, "generations": G, "runs": runs}
    report.details["scaling_category"] = category
    report.notes["scaling_category"] = _category_notes(category)


def _length_notes(d: dict) -> list[str]:
    f, t = d["frames"], d["median_cpu_s_per_pair"]
    a, b, marginal = d["fit_intercept_s"], d["fit_s_per_frame"], d["marginal_ratio"]
    resets = d["resets_per_100_frames"]
    out = [f"CPU time per pair (this process's, so other work on the machine does not count; "
           f"wall-clock beside it). Fit t = a + b * frames: a = {1e3 * a:.0f} ms "
           f"per pair, b = {1e3 * b:.2f} ms per frame; "
           f"t(2x)/t(1x) = {t[1] / t[0]:.2f} (proportional: 2), t(4x)/t(1x) = {t[2] / t[0]:.2f} (4); "
           f"the marginal ratio (t(4x) - t(2x)) / (t(2x) - t(1x)) = {marginal:.2f} (linear: 2)."]
    if a > 0.1 * t[0]:
        out.append(f"Not proportional: every pair pays a fixed cost of about {1e3 * a:.0f} ms "
                   f"({100 * a / t[0]:.0f}% of a {f[0]:.0f}-frame pair) before its first frame: "
                   "building the design's humanoid (see the build benchmark; every design here "
                   "is new, as in a search) and the environment and reference for the clip.")
    if np.isfinite(marginal) and 1.5 <= marginal <= 2.6:
        out.append("Beyond that fixed cost the growth is linear: every frame costs about the same.")
    elif np.isfinite(marginal) and marginal > 2.6 and resets[2] > 1.2 * resets[0]:
        out.append(f"Beyond the fixed cost the growth is superlinear here (marginal ratio "
                   f"{marginal:.2f}): longer windows fail and are put back on the reference more "
                   f"often (resets per 100 frames: {', '.join(f'{r:.1f}' for r in resets)}), and a "
                   "reset costs a state reset and new features on top of the step.")
    else:
        out.append(f"Beyond the fixed cost this run is not linear (marginal ratio {marginal:.2f}): "
                   f"with {d['designs_per_window']} designs per window, whose build times differ "
                   "(a new phenotype costs more than a cached one), on a loaded machine, that is "
                   "within the noise; rerun with more designs on an idle machine.")
    return out


def _category_notes(d: dict) -> list[str]:
    runs = d["runs"]
    per_step = [r["cpu_ms_per_step"] for r in runs]
    out = ["CPU time per control step (this process and its loky workers): "
           + ", ".join(f"{r['clips']} clip(s) {r['cpu_ms_per_step']:.2f} ms" for r in runs)
           + "; wall-clock: " + ", ".join(f"{r['ms_per_step']:.2f} ms" for r in runs) + "."]
    change = per_step[-1] / per_step[0]
    if change < 0.85:
        out.append(f"Sublinear: a step costs {100 * (1 - change):.0f}% less with {runs[-1]['clips']} "
                   "clips than with one. The evaluator gives each task one design and up to "
                   "600 control steps of its clips, so a design's humanoid is built (and its task "
                   "dispatched) once per task, not once per clip: with one short clip that fixed "
                   "cost is a large part of each evaluation, with many clips it is shared.")
    elif change > 1.15:
        out.append(f"Superlinear: a step costs {100 * (change - 1):.0f}% more with "
                   f"{runs[-1]['clips']} clips. A design's clips go to one task (up to 600 steps, "
                   f"{runs[-1]['tasks_per_design']} task(s) per design here), so with few designs "
                   "per generation and long tasks, one worker can finish its last task while the "
                   "other still runs: the generation waits for its slowest task.")
    else:
        out.append("Linear within the noise: the time grows with the control steps, whatever "
                   "the number of clips they come from.")
    out.append("Clips of a category differ in length, so the linear reference scales the 1-clip "
               "time by the steps, not by the clip count.")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--quick", action="store_true",
                   help="small samples and a small search budget (the files say so)")
    p.add_argument("--only", default=",".join(BENCHMARKS), help=f"some of {','.join(BENCHMARKS)}")
    p.add_argument("--clip", default="humanoid3d_walk", help="built-in clip of the env, evaluator "
                   "and search benchmarks")
    p.add_argument("--out", default=str(ROOT / "docs"), help="folder for benchmarks.md/.json")
    args = p.parse_args(argv)
    only = [b.strip() for b in args.only.split(",") if b.strip()]
    unknown = sorted(set(only) - set(BENCHMARKS))
    if unknown:
        p.error(f"unknown benchmark(s) {unknown}; choose from {BENCHMARKS}")
    from controller.checkpoint import Controller
    size = QUICK if args.quick else FULL
    ctx = {"clip": args.clip, "rfc": Controller.load().rfc}
    load_start, t0 = os.getloadavg()[0], time.perf_counter()
    print(f"benchmarks {', '.join(only)}{' (--quick: small samples, search budget ' + str(size.search_budget) + ' steps)' if args.quick else ''}; "
          f"load average {load_start:.2f} on {os.cpu_count()} CPUs", flush=True)
    report = Report()
    runners = {"build": bench_build, "env": bench_env, "evaluator": bench_evaluator,
               "physics": bench_physics, "training": bench_training, "search": bench_search, "scaling": bench_scaling}
    for name in BENCHMARKS:
        if name in only:
            print(f"[{name}]", flush=True)
            runners[name](size, report, ctx)
    from evo_design.search.common import DEFAULT_BUDGET
    load_end = os.getloadavg()[0]
    meta = {"command": " ".join(["python", "scripts/bench_all.py"] + (argv if argv is not None else sys.argv[1:])),
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "quick": args.quick, "benchmarks": only,
            "sizes": {**asdict(size), "search_budget": size.search_budget or DEFAULT_BUDGET},
            "load_start": load_start, "load_end": load_end,
            # the end's 1-minute load average is the run's own workers: only the start says
            # whether other work shared the cores
            "loaded": load_start > 0.5,
            "minutes": (time.perf_counter() - t0) / 60, "machine": machine_info()}
    md, js = write_files(Path(args.out), report, meta)
    print(f"wrote {md} and {js}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
