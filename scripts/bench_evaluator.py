"""Evaluator throughput: simulated control steps per second with 2 loky workers beside 1 (in
this process), on the same random designs near the base body, every design new to every
worker (a search never repeats one, so each pair pays for building its humanoid).

    python scripts/bench_evaluator.py [--clip humanoid3d_walk] [--designs 24] [--rounds 3] [--dask]

Rounds alternate 2 workers and 1 (and, with ``--dask``, a 2-worker Dask ``LocalCluster``) so
a background load hits them alike; the medians are compared. The bar (issue 5): 2 workers
>= 1.7x one. On a machine whose cores are busy with something else the wall-clock ratio says
little, so the script also counts the CPU seconds this process and its workers used (psutil):
steps per CPU second, and the cores each mode obtained.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from bodies import Design
from controller.checkpoint import SHIPPED
from controller.motion.library import MotionLibrary
from evo_design.evaluator import Evaluator, EvaluatorConfig


def _designs(rng: np.random.Generator, n: int) -> list[Design]:
    x0 = Design.default().normalized()
    return [Design.from_normalized(x0 + rng.normal(0.0, 0.3, x0.size), clip=True) for _ in range(n)]


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process and its (loky worker) children so far."""
    import psutil
    me = psutil.Process()
    total = 0.0
    for p in [me] + me.children(recursive=True):
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


def measure_evaluator(*, clips: list, designs: int = 24, rounds: int = 3,
                      checkpoint: str = str(SHIPPED), seed: int = 0,
                      dask: bool = False) -> dict:
    """Steps/s (median over ``rounds``) of the evaluator with 1 worker (this process), 2 loky
    workers and, with ``dask``, a 2-worker Dask ``LocalCluster``, on the same new random
    designs; steps per CPU second and cores used from psutil (loky modes; a Dask cluster's
    workers are not this process's children)."""
    rng = np.random.default_rng(seed)
    steps_per_design = sum(c.n_frames - 1 for c in clips)
    modes: dict[str, Evaluator] = {
        "loky-2": Evaluator(EvaluatorConfig(checkpoint=checkpoint, jobs=2)),
        "loky-1": Evaluator(EvaluatorConfig(checkpoint=checkpoint, jobs=1))}
    cluster = None
    if dask:
        from distributed import LocalCluster
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        modes["dask-2"] = Evaluator(EvaluatorConfig(checkpoint=checkpoint,
                                                    scheduler=cluster.scheduler_address))
    try:
        for name, ev in modes.items():             # start the workers, load the controller
            ev.evaluate(_designs(rng, 4 if name != "loky-1" else 2), clips)
        rates: dict[str, list[float]] = {k: [] for k in modes}
        per_cpu: dict[str, list[float]] = {k: [] for k in modes}
        cores: dict[str, list[float]] = {k: [] for k in modes}
        for _ in range(rounds):
            batch = _designs(rng, designs)         # new to every process
            for name, ev in modes.items():
                c0, t0 = _cpu_seconds(), time.perf_counter()
                ev.evaluate(batch, clips)
                wall, cpu = time.perf_counter() - t0, _cpu_seconds() - c0
                steps = len(batch) * steps_per_design
                rates[name].append(steps / wall)
                if not name.startswith("dask"):
                    per_cpu[name].append(steps / cpu)
                    cores[name].append(cpu / wall)
    finally:
        for ev in modes.values():
            ev.close()
        if cluster is not None:
            cluster.close()
    med = lambda v: statistics.median(v) if v else float("nan")
    return {"clips": [c.name for c in clips], "steps_per_design": steps_per_design,
            "designs": designs, "rounds": rounds,
            "steps_per_s": {k: med(v) for k, v in rates.items()},
            "rounds_steps_per_s": rates,
            "steps_per_cpu_s": {k: med(v) for k, v in per_cpu.items() if v},
            "cores_used": {k: med(v) for k, v in cores.items() if v},
            "load_average": os.getloadavg()[0]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clip", action="append", default=None, help="built-in clip(s) (repeatable)")
    ap.add_argument("--designs", type=int, default=24, help="designs per measurement")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--checkpoint", default=str(SHIPPED))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dask", action="store_true", help="also a 2-worker Dask LocalCluster")
    args = ap.parse_args()
    lib, _ = MotionLibrary.load(None)
    clips = [lib[n] for n in (args.clip or ["humanoid3d_walk"])]
    m = measure_evaluator(clips=clips, designs=args.designs, rounds=args.rounds,
                          checkpoint=args.checkpoint, seed=args.seed, dask=args.dask)
    steps_per_design = m["steps_per_design"]
    one, two = m["steps_per_s"]["loky-1"], m["steps_per_s"]["loky-2"]
    cpu1, cpu2 = m["steps_per_cpu_s"]["loky-1"], m["steps_per_cpu_s"]["loky-2"]
    print(f"clips {', '.join(c.name for c in clips)} ({steps_per_design} control steps per design), "
          f"{args.designs} designs x {args.rounds} rounds, load average {m['load_average']:.2f} on "
          f"{os.cpu_count()} CPUs")
    print(f"{'workers':>8s} {'steps/s (median)':>17s} {'designs/s':>10s} {'steps/CPU-s':>12s} "
          f"{'cores used':>11s}   steps/s per round")
    for name, rate in m["steps_per_s"].items():
        eff = m["steps_per_cpu_s"].get(name, float("nan"))
        used = m["cores_used"].get(name, float("nan"))
        print(f"{name:>8s} {rate:17.0f} {rate / steps_per_design:10.2f} {eff:12.0f} "
              f"{used:11.2f}   " + " ".join(f"{r:.0f}" for r in m["rounds_steps_per_s"][name]))
    print(f"speed-up 2 vs 1, wall-clock: {two / one:.2f}x (bar: >= 1.7x)")
    print(f"speed-up with two free cores, from CPU time (2 x steps/CPU-s ratio): "
          f"{2 * cpu2 / cpu1:.2f}x")
    print(json.dumps({"steps_per_s_1": one, "steps_per_s_2": two, "speedup": two / one,
                      "steps_per_cpu_s_1": cpu1, "steps_per_cpu_s_2": cpu2,
                      "speedup_from_cpu": 2 * cpu2 / cpu1, "rounds_1": m["rounds_steps_per_s"]["loky-1"],
                      "rounds_2": m["rounds_steps_per_s"]["loky-2"],
                      "dask_2": m["steps_per_s"].get("dask-2"), "load_average": m["load_average"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
