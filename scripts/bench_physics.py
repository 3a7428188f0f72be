"""The design search's evaluation against the physics it pays for, measured side by side.

* ``measure_search_vs_physics``: control steps/s of the evaluator on 2 loky workers scoring new
  designs (every one new, as in a search: each pays for its humanoid) against bare ``mj_step``
  of the same models on 2 cores (2 loky workers) for the same simulated time: each design's
  compiled model stepped ``substeps`` times per control step from its reference's states (the
  clip's poses on that body, so contacts are those a rollout meets). Rounds alternate the two
  so a background load hits both alike; medians are compared. The issue's bar: >= 0.5.
* ``profile_pair``: one worker's time per stage over a batch of new designs on the clip, from
  cProfile's cumulative times: building the humanoid, the environment and its reference, the
  policy, the physics (``mj_step``), the observation features and the reward, and the rest.

    python scripts/bench_physics.py [--clip humanoid3d_walk] [--designs 16] [--rounds 3]
"""
from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from bench_evaluator import _designs  # noqa: E402
from bodies import Design  # noqa: E402
from controller.checkpoint import SHIPPED, Controller  # noqa: E402
from controller.motion.clip import Clip  # noqa: E402


def _bare_steps(designs: list[Design], clip: Clip, checkpoint: str) -> float:
    """Seconds of bare ``mj_step`` for ``clip.n_frames - 1`` control steps on each design's
    model, from its reference states (one process; the humanoids are built before the clock)."""
    import mujoco
    from controller.rollouts import rollout_env
    controller = Controller.load(checkpoint)
    substeps = controller.env.substeps
    runs = []
    for d in designs:
        env = rollout_env(controller, clip, d)
        env.reset(options={"start": 0})
        model, data = env.body.model, env.body.data
        runs.append((model, data, env.ref.qpos.copy(), env.ref.qvel.copy()))
    t0 = time.perf_counter()
    for model, data, qpos, qvel in runs:
        for t in range(len(qpos) - 1):
            data.qpos[:] = qpos[t]
            data.qvel[:] = qvel[t]
            for _ in range(substeps):
                mujoco.mj_step(model, data)
    return time.perf_counter() - t0


def measure_search_vs_physics(*, clip: Clip, designs: int = 16, rounds: int = 3,
                              checkpoint: str = str(SHIPPED), seed: int = 0) -> dict:
    """Median control steps/s of the 2-worker evaluator on new designs and of bare
    ``mj_step`` on 2 cores for the same designs' models and simulated time."""
    import joblib
    from evo_design.evaluator import Evaluator, EvaluatorConfig
    rng = np.random.default_rng(seed)
    steps = designs * (clip.n_frames - 1)
    search, bare = [], []
    with Evaluator(EvaluatorConfig(checkpoint=checkpoint, jobs=2)) as ev:
        ev.evaluate(_designs(rng, 2), [clip])                   # workers up, controller loaded
        pool = joblib.Parallel(n_jobs=2, backend="loky")
        for _ in range(rounds):
            batch = _designs(rng, designs)
            t0 = time.perf_counter()
            ev.evaluate(batch, [clip])
            search.append(steps / (time.perf_counter() - t0))
            halves = [batch[0::2], batch[1::2]]
            seconds = pool(joblib.delayed(_bare_steps)(h, clip, checkpoint) for h in halves)
            bare.append(steps / max(seconds))                  # the 2 cores side by side
    s, b = statistics.median(search), statistics.median(bare)
    return {"clip": clip.name, "designs": designs, "rounds": rounds, "steps": steps,
            "search_steps_per_s": s, "bare_steps_per_s": b, "ratio": s / b,
            "search_rounds": search, "bare_rounds": bare}


STAGES = {
    "build": ("bodies/humanoid.py", "build_humanoid"),
    "policy": ("controller/checkpoint.py", "act"),
    "physics": ("~", "<built-in method mujoco._functions.mj_step>"),
    "features": ("controller/sim/features.py", "observation"),
    "reward": ("controller/sim/rewards.py", "imitation_reward"),
    "env and reference": ("controller/sim/env.py", "reset"),
}
"""Stage -> (file suffix, function) whose cumulative time cProfile reports for it; the
environment's ``reset`` includes the build, which is taken out of it."""


def profile_pair(*, clip: Clip, designs: int = 16, checkpoint: str = str(SHIPPED),
                 seed: int = 1) -> dict:
    """Milliseconds per design-clip pair in each stage over ``designs`` new designs played in
    lockstep in this process (one thread), and the total."""
    import torch
    from evo_design.evaluator import design_key, evaluate_pairs
    torch.set_num_threads(1)
    controller = Controller.load(checkpoint)
    controller.net.eval()
    controller.net.requires_grad_(False)
    rng = np.random.default_rng(seed)
    evaluate_pairs(controller, [(design_key(d), d, clip) for d in _designs(rng, 2)])   # warm
    pairs = [(design_key(d), d, clip) for d in _designs(rng, designs)]
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    evaluate_pairs(controller, pairs)
    prof.disable()
    total = time.perf_counter() - t0
    stats = pstats.Stats(prof).stats
    cum = {}
    for stage, (suffix, name) in STAGES.items():
        cum[stage] = sum(v[3] for (path, _line, fn), v in stats.items()
                         if fn == name and (path.endswith(suffix) or suffix == "~"))
    cum["env and reference"] -= cum["build"]
    ms = {k: 1000 * v / designs for k, v in cum.items()}
    ms["other"] = 1000 * total / designs - sum(ms.values())
    return {"clip": clip.name, "designs": designs, "frames": clip.n_frames,
            "ms_per_pair": ms, "total_ms_per_pair": 1000 * total / designs,
            "note": "cProfile adds its own overhead to every Python call (not to mj_step)"}


def main(argv: list[str] | None = None) -> int:
    from controller.motion.library import MotionLibrary, builtin_motion_files
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clip", default="humanoid3d_walk")
    p.add_argument("--designs", type=int, default=16)
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args(argv)
    files = [str(f) for f in builtin_motion_files() if f.stem == args.clip]
    library, _ = MotionLibrary.load(files)
    clip = library[args.clip]
    m = measure_search_vs_physics(clip=clip, designs=args.designs, rounds=args.rounds)
    print(f"search {m['search_steps_per_s']:.0f} steps/s on 2 workers, bare mj_step "
          f"{m['bare_steps_per_s']:.0f} steps/s on 2 cores: ratio {m['ratio']:.3f}")
    prof = profile_pair(clip=clip, designs=args.designs)
    print("per pair (ms): " + ", ".join(f"{k} {v:.1f}" for k, v in prof["ms_per_pair"].items())
          + f"; total {prof['total_ms_per_pair']:.1f}")
    print(json.dumps({"search_vs_physics": m, "profile": prof}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
