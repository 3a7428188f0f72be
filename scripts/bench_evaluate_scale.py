"""``evo-design evaluate`` at scale: a CSV of many random designs on two short clips, with the
resident memory of the command and its worker processes sampled as the output grows.

    python scripts/bench_evaluate_scale.py [--rows 10000] [--clips humanoid3d_walk humanoid3d_run]
                                           [--out out/evaluate_scale] [--jobs 2]

Writes ``OUT/designs.csv`` (seeded random designs near the base body), runs the command on it
with ``--out OUT/results.csv``, and every 2 s records (seconds, finished rows, RSS in MB of the
command plus its children, via psutil). It prints the RSS after the first 500 rows beside the
RSS at the end (the last sample before the output holds every row: the workers' teardown left
out) and their ratio (the issue's bar: within 10%), the largest sample, rows/s, and writes
``OUT/memory.json``. Never part of the tests.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodies import Design, write_designs_csv  # noqa: E402


def _rss_mb(pid: int) -> float:
    """Resident memory (MB) of ``pid`` and all its descendants."""
    import psutil
    try:
        me = psutil.Process(pid)
        procs = [me] + me.children(recursive=True)
    except psutil.NoSuchProcess:
        return float("nan")
    total = 0
    for p in procs:
        try:
            total += p.memory_info().rss
        except psutil.NoSuchProcess:
            pass
    return total / 2**20


def _finished_rows(results: Path, n_clips: int) -> int:
    """Rows whose pairs are all out (pair lines / clips; the header left out)."""
    if not results.exists():
        return 0
    with open(results, "rb") as fh:
        return max(sum(1 for _ in fh) - 1, 0) // n_clips


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rows", type=int, default=10_000)
    p.add_argument("--clips", nargs="+", default=["humanoid3d_walk", "humanoid3d_run"])
    p.add_argument("--out", default=str(ROOT / "out" / "evaluate_scale"))
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    x0 = Design.default().normalized()
    designs = out / "designs.csv"
    write_designs_csv(designs, (Design.from_normalized(x0 + rng.normal(0.0, 0.3, x0.size), clip=True)
                                for _ in range(args.rows)))
    results = out / "results.csv"
    results.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "evo_design.cli", "evaluate", str(designs), "--clips", *args.clips,
           "--out", str(results), "--jobs", str(args.jobs), "--no-progress"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    samples = []
    while proc.poll() is None:
        samples.append((time.perf_counter() - t0, _finished_rows(results, len(args.clips)),
                        _rss_mb(proc.pid)))
        time.sleep(2.0)
    wall = time.perf_counter() - t0
    err = proc.stderr.read().decode(errors="replace")
    if proc.returncode != 0:
        print(err[-2000:], file=sys.stderr)
        return proc.returncode
    live = [s for s in samples if s[2] == s[2]]
    at_500 = next((s for s in live if s[1] >= 500), live[-1])
    running = [s for s in live if s[1] < args.rows] or live  # the end: before its teardown
    end = running[-1]
    doc = {"command": " ".join(cmd), "rows": args.rows, "clips": args.clips, "seconds": wall,
           "rows_per_s": args.rows / wall, "rss_mb_after_500_rows": at_500[2],
           "rss_mb_at_end": end[2], "end_over_500": end[2] / at_500[2],
           "rss_mb_max": max(s[2] for s in live), "samples": samples}
    (out / "memory.json").write_text(json.dumps(doc, indent=1))
    print(f"{args.rows} rows x {len(args.clips)} clips in {wall:.0f} s ({args.rows / wall:.1f} rows/s); "
          f"RSS after 500 rows {at_500[2]:.0f} MB (at {at_500[0]:.0f} s), at the end {end[2]:.0f} MB "
          f"(ratio {end[2] / at_500[2]:.3f}), max {doc['rss_mb_max']:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
