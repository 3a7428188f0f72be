"""Benchmark: design -> MjModel build time on one core (median after warm-up).

Prints, measured side by side in one run: a full build of random designs (new Anny phenotype
each time), of random designs that keep the base phenotype (hulls cached), and the bare MuJoCo
compile of the same XML as the reference, with their ratios and the 100 ms budget.

    python scripts/bench_build.py [--n 60] [--seed 0]
"""
from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import statistics  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from bodies import Design, build_humanoid  # noqa: E402

BUDGET_MS = 100.0


def _timed(fn, *args):
    """(result, milliseconds) of one call."""
    start = time.perf_counter()
    out = fn(*args)
    return out, 1e3 * (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=60, help="designs per case")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    rng = np.random.default_rng(args.seed)
    base_beta = Design.default().fields("beta")
    for _ in range(3):  # warm-up: Anny, torch, MuJoCo
        build_humanoid(Design.random(rng))

    full, same_beta, compile_only = [], [], []
    for _ in range(args.n):
        d = Design.random(rng)
        full.append(_timed(build_humanoid, d)[1])
        keep = Design({**d.as_flat(), **{f"beta.{k}": v for k, v in base_beta.items()}})
        h, ms = _timed(build_humanoid, keep)
        same_beta.append(ms)
        compile_only.append(_timed(mujoco.MjModel.from_xml_string, h.xml, h.assets)[1])

    ref = statistics.median(compile_only)
    rows = [("random design, new phenotype", statistics.median(full)),
            ("random design, base phenotype (hulls cached)", statistics.median(same_beta)),
            ("reference: MuJoCo compile of the same XML", ref)]
    print(f"design -> MjModel on one core, median of {args.n} (mujoco {mujoco.__version__})")
    print(f"{'case':48s} {'ms':>8s} {'x compile':>10s} {'/ budget':>9s}")
    for name, ms in rows:
        print(f"{name:48s} {ms:8.1f} {ms / ref:10.2f} {ms / BUDGET_MS:9.2f}")
    worst = max(ms for _, ms in rows[:2])
    print(f"budget {BUDGET_MS:.0f} ms: {'met' if worst <= BUDGET_MS else 'NOT met'}")


if __name__ == "__main__":
    main()
