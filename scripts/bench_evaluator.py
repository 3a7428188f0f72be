"""Evaluator throughput: simulated control steps per second with 2 loky workers beside 1 (in
this process), on the same random designs near the base body, every design new to every
worker (a search never repeats one, so each pair pays for building its humanoid).

    python scripts/bench_evaluator.py [--clip humanoid3d_walk] [--designs 24] [--rounds 3]

Rounds alternate 2 workers and 1 so a background load hits both alike; the medians are
compared. The bar (issue 5): 2 workers >= 1.7x one. On a machine whose cores are busy with
something else the wall-clock ratio says little, so the script also counts the CPU seconds this
process and its workers used (psutil): steps per CPU second, and the cores each mode obtained.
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
from controller.library import MotionLibrary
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clip", action="append", default=None, help="built-in clip(s) (repeatable)")
    ap.add_argument("--designs", type=int, default=24, help="designs per measurement")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--checkpoint", default=str(SHIPPED))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    lib, _ = MotionLibrary.load(None)
    clips = [lib[n] for n in (args.clip or ["humanoid3d_walk"])]
    rng = np.random.default_rng(args.seed)
    steps_per_design = sum(c.n_frames - 1 for c in clips)
    evaluators = {jobs: Evaluator(EvaluatorConfig(checkpoint=args.checkpoint, jobs=jobs))
                  for jobs in (2, 1)}
    for jobs, ev in evaluators.items():            # start the workers, load the controller
        ev.evaluate(_designs(rng, 2 * jobs), clips)
    rates: dict[int, list[float]] = {2: [], 1: []}
    per_cpu: dict[int, list[float]] = {2: [], 1: []}
    cores: dict[int, list[float]] = {2: [], 1: []}
    for _ in range(args.rounds):
        designs = _designs(rng, args.designs)      # new to every process
        for jobs in (2, 1):
            c0, t0 = _cpu_seconds(), time.perf_counter()
            evaluators[jobs].evaluate(designs, clips)
            wall, cpu = time.perf_counter() - t0, _cpu_seconds() - c0
            steps = len(designs) * steps_per_design
            rates[jobs].append(steps / wall)
            per_cpu[jobs].append(steps / cpu)
            cores[jobs].append(cpu / wall)
    one, two = statistics.median(rates[1]), statistics.median(rates[2])
    cpu1, cpu2 = statistics.median(per_cpu[1]), statistics.median(per_cpu[2])
    load = os.getloadavg()[0]
    print(f"clips {', '.join(c.name for c in clips)} ({steps_per_design} control steps per design), "
          f"{args.designs} designs x {args.rounds} rounds, load average {load:.2f} on "
          f"{os.cpu_count()} CPUs")
    print(f"{'workers':>8s} {'steps/s (median)':>17s} {'designs/s':>10s} {'steps/CPU-s':>12s} "
          f"{'cores used':>11s}   steps/s per round")
    for jobs, rate, eff in ((1, one, cpu1), (2, two, cpu2)):
        print(f"{jobs:8d} {rate:17.0f} {rate / steps_per_design:10.2f} {eff:12.0f} "
              f"{statistics.median(cores[jobs]):11.2f}   " + " ".join(f"{r:.0f}" for r in rates[jobs]))
    print(f"speed-up 2 vs 1, wall-clock: {two / one:.2f}x (bar: >= 1.7x)")
    print(f"speed-up with two free cores, from CPU time (2 x steps/CPU-s ratio): "
          f"{2 * cpu2 / cpu1:.2f}x")
    print(json.dumps({"steps_per_s_1": one, "steps_per_s_2": two, "speedup": two / one,
                      "steps_per_cpu_s_1": cpu1, "steps_per_cpu_s_2": cpu2,
                      "speedup_from_cpu": 2 * cpu2 / cpu1, "rounds_1": rates[1],
                      "rounds_2": rates[2], "load_average": load}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
