"""The policy's forward pass as ``Controller.act`` runs it (products of a fixed 8 rows,
``controller.checkpoint.actor_blocks``) beside one product of all the rows (``actor(z)``, which
rounds a row by the batch's shape) and one-row products (``torch.baddbmm``, the way before),
for the batch sizes a lockstep rollout plays.

    python scripts/bench_act.py [--rows 1 2 4 8 16 32] [--rounds 7] [--calls 200]

One torch thread, as in the evaluator's and the sampler's workers. Rounds alternate the two
ways so a background load hits both alike; medians (microseconds per call) and their ratio are
printed, and whether each row of ``actor_blocks`` equals the row played alone (bitwise).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch

from controller.checkpoint import SHIPPED, Controller, actor_blocks


def _per_call(fn, z: torch.Tensor, calls: int) -> float:
    fn(z)
    t = time.perf_counter()
    for _ in range(calls):
        fn(z)
    return (time.perf_counter() - t) / calls * 1e6


def _one_row_products(actor: torch.nn.Sequential, z: torch.Tensor) -> torch.Tensor:
    """Each row its own product (``torch.baddbmm`` over N 1 x n matrices)."""
    h = z[:, None, :]
    for layer in actor:
        if isinstance(layer, torch.nn.Linear):
            n = len(h)
            h = torch.baddbmm(layer.bias.expand(n, 1, -1), h, layer.weight.t().expand(n, -1, -1))
        else:
            h = layer(h)
    return h[:, 0]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--checkpoint", default=str(SHIPPED))
    args = ap.parse_args(argv)
    if min(args.rows) < 1 or args.rounds < 1 or args.calls < 1:
        raise ValueError("--rows, --rounds and --calls must be >= 1")
    torch.set_num_threads(1)
    actor = Controller.load(args.checkpoint).net.actor
    gen = torch.Generator().manual_seed(0)
    print(f"{'rows':>5} {'one product':>12} {'8-row blocks':>14} {'one-row products':>17}"
          f" {'blocks/one':>11}  rows as alone (us per call)")
    with torch.no_grad():
        for n in args.rows:
            z = torch.randn(n, actor[0].in_features, generator=gen)
            alone = torch.cat([actor_blocks(actor, z[i:i + 1]) for i in range(n)])
            same = bool(torch.equal(actor_blocks(actor, z), alone))
            batched = z if n > 1 else z.expand(2, -1)     # torch: one row is rounded apart
            plain, blocks, rows = [], [], []
            for _ in range(args.rounds):
                plain.append(_per_call(actor, batched, args.calls))
                blocks.append(_per_call(lambda x: actor_blocks(actor, x), z, args.calls))
                rows.append(_per_call(lambda x: _one_row_products(actor, x), z, args.calls))
            p, b, r = (statistics.median(x) for x in (plain, blocks, rows))
            print(f"{n:>5} {p:>12.0f} {b:>14.0f} {r:>17.0f} {b / p:>11.2f}  {same}")


if __name__ == "__main__":
    main()
