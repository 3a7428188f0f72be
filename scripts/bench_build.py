"""Benchmark: design -> MjModel build time on one core (median after warm-up).

Prints, measured side by side in one run: a full build of random designs (new Anny phenotype
each time), of random designs that keep the base phenotype (its segments cached), and MuJoCo's
own compile of the same model (``bodies.humanoid.humanoid_spec(...).compile()``: the hulls,
masses and the rest, which every build pays) as the reference, with their ratios and the
100 ms budget.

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
from bodies.humanoid import candidate_pairs, humanoid_spec  # noqa: E402

BUDGET_MS = 100.0


def _timed(fn, *args):
    """(result, milliseconds) of one call."""
    start = time.perf_counter()
    out = fn(*args)
    return out, 1e3 * (time.perf_counter() - start)


def measure_build(*, n: int = 60, seed: int = 0, one_core: bool = True) -> dict:
    """Medians (ms) of ``n`` builds of random designs (new phenotype; base phenotype, its
    segments cached) and of MuJoCo's compile of the same model's spec, on one core
    (``one_core`` pins this process to its first CPU for the measurement and restores its
    affinity after)."""
    pinned = one_core and hasattr(os, "sched_setaffinity")
    if pinned:
        before = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {sorted(before)[0]})
    try:
        rng = np.random.default_rng(seed)
        base_beta = Design.default().fields("beta")
        for _ in range(3):  # warm-up: Anny, torch, MuJoCo
            build_humanoid(Design.random(rng))
        full, same_beta, compile_only = [], [], []
        for _ in range(n):
            d = Design.random(rng)
            full.append(_timed(build_humanoid, d)[1])
            keep = Design({**d.as_flat(), **{f"beta.{k}": v for k, v in base_beta.items()}})
            h, ms = _timed(build_humanoid, keep)
            same_beta.append(ms)
            spec = humanoid_spec(keep, h.geometry, candidate_pairs())
            compile_only.append(_timed(spec.compile)[1])
    finally:
        if pinned:
            os.sched_setaffinity(0, before)
    return {"n": n, "full_ms": statistics.median(full), "cached_ms": statistics.median(same_beta),
            "compile_ms": statistics.median(compile_only), "budget_ms": BUDGET_MS,
            "mujoco": mujoco.__version__}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=60, help="designs per case")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    m = measure_build(n=args.n, seed=args.seed)
    ref = m["compile_ms"]
    rows = [("random design, new phenotype", m["full_ms"]),
            ("random design, base phenotype (segments cached)", m["cached_ms"]),
            ("reference: MuJoCo compile of the same model", ref)]
    print(f"design -> MjModel on one core, median of {args.n} (mujoco {mujoco.__version__})")
    print(f"{'case':48s} {'ms':>8s} {'x compile':>10s} {'/ budget':>9s}")
    for name, ms in rows:
        print(f"{name:48s} {ms:8.1f} {ms / ref:10.2f} {ms / BUDGET_MS:9.2f}")
    worst = max(ms for _, ms in rows[:2])
    print(f"budget {BUDGET_MS:.0f} ms: {'met' if worst <= BUDGET_MS else 'NOT met'}")


if __name__ == "__main__":
    main()
