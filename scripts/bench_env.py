"""How much the imitation environment costs beyond its physics, measured side by side.

For each RFC mode: step the environment (random policy-like actions, resetting on failure) and
record every control step's physics input (state, controls, applied forces, servo gains); then
replay exactly those inputs with bare ``mj_step`` calls (``substeps`` each) and time only them.
Both are timed in alternating blocks (this machine is noisy) and the ratio

    env control steps/s  /  raw control steps/s (same simulated time, same model, same states)

is printed; the issue's bar is >= 0.75. The training sampler steps its environments with
``controller.sim.vec_env.step_all`` (features and rewards batched), also timed here per environment.

    python scripts/bench_env.py [--steps 600] [--repeats 3] [--clip humanoid3d_walk] [--clock wall|cpu]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from controller.sim.env import EnvConfig, ImitationEnv  # noqa: E402
from controller.motion.library import MotionLibrary  # noqa: E402
from controller.sim.rfc import RFC_MODES  # noqa: E402
from controller.sim.vec_env import step_all  # noqa: E402

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}
"""``cpu``: this thread's CPU time, which leaves out the time other processes take the core
(a busy machine: training in the background); ``wall``: elapsed time."""
clock = CLOCKS["wall"]


def run_env(env: ImitationEnv, steps: int, rng: np.random.Generator) -> float:
    """Seconds spent in ``env.step`` over ``steps`` steps (resets not counted)."""
    spent = 0.0
    env.reset(seed=int(rng.integers(2**31)), options={"start": 0})
    for _ in range(steps):
        a = rng.normal(0.0, 0.1, env.action_dim)
        t0 = clock()
        _, _, term, trunc, _ = env.step(a)
        spent += clock() - t0
        if term or trunc:
            env.reset(seed=int(rng.integers(2**31)), options={"start": 0})
    return spent


def run_vec(envs: list[ImitationEnv], steps: int, rng: np.random.Generator) -> tuple[float, list]:
    """Seconds per environment in ``vec_env.step_all`` over ``steps`` steps of every env, and
    the physics inputs of every environment's steps (for the raw replay)."""
    spent = 0.0
    inputs = []
    for e in envs:
        e.reset(seed=int(rng.integers(2**31)), options={"start": 0})
    size = mujoco.mj_stateSize(envs[0].body.model, _STATE)
    for _ in range(steps):
        states = []
        for e in envs:
            st = np.empty(size)
            mujoco.mj_getState(e.body.model, e.body.data, st, _STATE)
            states.append(st)
        acts = rng.normal(0.0, 0.1, (len(envs), envs[0].action_dim))
        t0 = clock()
        results = step_all(envs, acts)
        spent += clock() - t0
        for e, st, (_, _, term, trunc, _) in zip(envs, states, results):
            m, d = e.body.model, e.body.data
            inputs.append((e, st, d.ctrl.copy(), m.actuator_gainprm[:, 0].copy(),
                           m.actuator_biasprm[:, 1:3].copy(), d.xfrc_applied.copy()))
            if term or trunc:
                e.reset(seed=int(rng.integers(2**31)), options={"start": 0})
    return spent / len(envs), inputs


def record_inputs(env: ImitationEnv, steps: int, rng: np.random.Generator) -> list:
    """Each control step's starting state and inputs (ctrl, servo gains, and the applied
    forces of its last substep: foot forces are gated per substep, which costs the replay
    nothing extra)."""
    m, d = env.body.model, env.body.data
    size = mujoco.mj_stateSize(m, _STATE)
    out = []
    env.reset(seed=int(rng.integers(2**31)), options={"start": 0})
    for _ in range(steps):
        state = np.empty(size)
        mujoco.mj_getState(m, d, state, _STATE)
        a = rng.normal(0.0, 0.1, env.action_dim)
        _, _, term, trunc, _ = env.step(a)
        out.append((state, d.ctrl.copy(), m.actuator_gainprm[:, 0].copy(),
                    m.actuator_biasprm[:, 1:3].copy(), d.xfrc_applied.copy()))
        if term or trunc:
            env.reset(seed=int(rng.integers(2**31)), options={"start": 0})
    return out


def replay(env: ImitationEnv, inputs: list) -> float:
    """Seconds of bare ``mj_step`` (``substeps`` per control step) over the recorded inputs
    (each may name its own environment first)."""
    spent = 0.0
    datas: dict = {}
    for item in inputs:
        if isinstance(item[0], ImitationEnv):
            env, item = item[0], item[1:]
        state, ctrl, gain, bias, xfrc = item
        m, n = env.body.model, env.config.substeps
        d = datas.setdefault(id(m), mujoco.MjData(m))
        mujoco.mj_setState(m, d, state, _STATE)
        d.ctrl[:] = ctrl
        m.actuator_gainprm[:, 0] = gain
        m.actuator_biasprm[:, 1:3] = bias
        d.xfrc_applied[:] = xfrc
        t0 = clock()
        mujoco.mj_step(m, d, n)
        spent += clock() - t0
    return spent


def measure_env(*, clip: str = "humanoid3d_walk", steps: int = 600, repeats: int = 3,
                substeps: int = EnvConfig.substeps, batch: int = 16,
                modes: tuple[str, ...] = ("none", "root", "foot", "all", "relay")) -> list[dict]:
    """Per RFC mode: control steps/s of one environment and of batched ones (per
    environment), each beside bare ``mj_step`` replaying the same inputs (same simulated
    time), timed in alternating blocks."""
    lib, _ = MotionLibrary.load()
    out = []
    for mode in modes:
        env = ImitationEnv([lib[clip]], config=EnvConfig(rfc=mode, substeps=substeps))
        env.reset(seed=0)
        envs = [ImitationEnv([lib[clip]], config=EnvConfig(rfc=mode, substeps=substeps))
                for _ in range(batch)]
        env_s = raw_s = vec_s = raw_vec_s = 0.0
        for r in range(repeats):
            rng = np.random.default_rng(r)
            inputs = record_inputs(env, steps, np.random.default_rng(r))
            env_s += run_env(env, steps, rng)
            raw_s += replay(env, inputs)
            t_vec, vec_inputs = run_vec(envs, steps // batch * 4, np.random.default_rng(r))
            vec_s += t_vec
            raw_vec_s += replay(envs[0], vec_inputs) / len(envs)
        n = steps * repeats
        n_vec = (steps // batch * 4) * repeats
        out.append({"rfc": mode, "clip": clip, "substeps": substeps, "steps": n,
                    "env_steps_per_s": n / env_s, "raw_steps_per_s": n / raw_s,
                    "batched_steps_per_s": n_vec / vec_s, "raw_batched_steps_per_s": n_vec / raw_vec_s,
                    "batch": batch})
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--clip", default="humanoid3d_walk")
    p.add_argument("--substeps", type=int, default=EnvConfig.substeps)
    p.add_argument("--batch", type=int, default=16, help="environments per batched step")
    p.add_argument("--modes", nargs="+", default=["none", "root", "foot", "all", "relay"],
                   choices=RFC_MODES, help="RFC modes to measure")
    p.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                   help="time spent as elapsed time, or as this thread's CPU time (a busy machine)")
    args = p.parse_args()
    global clock
    clock = CLOCKS[args.clock]
    print(f"one environment ({args.steps} steps x {args.repeats}) | batched: {args.batch} "
          f"environments stepped together (per environment); clip {args.clip}, "
          f"{args.substeps} substeps; {args.clock} clock")
    print(f"{'rfc':8s} {'env steps/s':>12s} {'raw steps/s':>12s} {'ratio':>6s} "
          f"{'batched/s':>12s} {'raw steps/s':>12s} {'ratio':>6s}")
    for m in measure_env(clip=args.clip, steps=args.steps, repeats=args.repeats,
                         substeps=args.substeps, batch=args.batch, modes=tuple(args.modes)):
        env_rate, raw_rate = m["env_steps_per_s"], m["raw_steps_per_s"]
        vec_rate, raw_vec_rate = m["batched_steps_per_s"], m["raw_batched_steps_per_s"]
        print(f"{m['rfc']:8s} {env_rate:12.0f} {raw_rate:12.0f} {env_rate / raw_rate:6.2f} "
              f"{vec_rate:12.0f} {raw_vec_rate:12.0f} {vec_rate / raw_vec_rate:6.2f}")


if __name__ == "__main__":
    main()
