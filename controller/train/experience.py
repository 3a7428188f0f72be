"""Experience collection for PPO: each worker steps a batch of environments with one copy of
the policy (inference batched across them), computes GAE, and returns flat arrays.

A task (``CollectTask``) is self-contained: the motion library to load, the environment
config, the weights and observation statistics, the clip sampling probabilities, and a seed.
Workers keep their library and environments in a per-process cache between tasks, so the
same function runs in joblib's loky processes on one machine and on a Dask cluster through
joblib's dask backend (``collect_parallel(..., scheduler=ADDRESS)``).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from controller.train.design_distribution import DesignDistribution
from controller.sim.env import EnvConfig, ImitationEnv
from controller.sim.vec_env import step_all


@dataclass(frozen=True)
class LibrarySpec:
    """Which clips to train on: motion paths (files, folders, index files; ``()`` = the
    built-in clips), with mirrored copies, and the clip names to use (a split)."""

    paths: tuple[str, ...] = ()
    mirrored: bool = True
    names: tuple[str, ...] = ()          # empty: every clip of the library
    clean_contacts: bool = False         # the references as the import's cleaning leaves them


@dataclass
class CollectTask:
    library: LibrarySpec
    env: EnvConfig
    policy: dict                         # ActorCritic.describe()
    weights: dict                        # state_dict as numpy arrays
    obs_norm: dict                       # ObsNormalizer.state_dict()
    clip_probs: np.ndarray               # sampling probability per clip of library.names
    designs: DesignDistribution = field(default_factory=DesignDistribution)
    n_envs: int = 16
    n_steps: int = 256                   # steps per environment
    gamma: float = 0.95
    lam: float = 0.95
    seed: int = 0
    new_design_prob: float = 0.25        # an episode builds a new body, else reuses a recent one
    assist: float = 0.0                  # strength of the training guide forces (controller.sim.assist)
    recent_designs: list = field(default_factory=list)  # the worker's design pool to start from


@dataclass
class Batch:
    obs: np.ndarray          # (N, obs_dim) float32, raw (not normalised)
    actions: np.ndarray      # (N, act_dim) float32
    logp: np.ndarray         # (N,)
    values: np.ndarray       # (N,)
    advantages: np.ndarray   # (N,)
    returns: np.ndarray      # (N,)
    rewards: np.ndarray      # (N,)
    terms: dict[str, np.ndarray]        # per reward term, (N,)
    episodes: list[dict]     # finished episodes: clip, category, length, return, success
    seconds: float = 0.0     # wall time the worker spent
    recent_designs: list = field(default_factory=list)  # the design pool at the end (per task)

    @staticmethod
    def concat(batches: Sequence["Batch"]) -> "Batch":
        cat = lambda k: np.concatenate([getattr(b, k) for b in batches])
        return Batch(obs=cat("obs"), actions=cat("actions"), logp=cat("logp"), values=cat("values"),
                     advantages=cat("advantages"), returns=cat("returns"), rewards=cat("rewards"),
                     terms={k: np.concatenate([b.terms[k] for b in batches]) for k in batches[0].terms},
                     episodes=[e for b in batches for e in b.episodes],
                     seconds=max(b.seconds for b in batches))


class DesignPool:
    """Designs for episodes: with probability ``p_new`` a fresh draw from the distribution
    (building a body is slow, and each environment copies its model), else one of the
    ``size`` most recent draws. The trainer carries each worker's pool from one batch to the
    next (``recent``; a fresh pool per batch would draw new bodies for every environment at
    each batch's start) and checkpoints it, so a resumed run draws what an uninterrupted one would."""

    def __init__(self, dist: DesignDistribution, *, p_new: float, size: int,
                 recent: Sequence = ()) -> None:
        self.dist, self.p_new, self.size = dist, p_new, size
        self.recent: list = list(recent)[-size:] if size > 0 else []

    def __call__(self, rng: np.random.Generator):
        if not self.recent or rng.random() < self.p_new:
            self.recent.append(self.dist.sample(rng))
            self.recent = self.recent[-self.size:]
            return self.recent[-1]
        return self.recent[int(rng.integers(len(self.recent)))]


_CACHE: dict = {}


def _library_clips(spec: LibrarySpec):
    from controller.motion.library import MotionLibrary
    key = ("lib", spec)
    if key not in _CACHE:
        from controller.motion.importing import ImportOptions
        lib, report = MotionLibrary.load(list(spec.paths) or None, mirrored=spec.mirrored,
                                         options=ImportOptions(clean_contacts=spec.clean_contacts))
        names = list(spec.names) or lib.names()
        missing = [n for n in names if n not in lib.clips]
        if missing:
            raise ValueError(f"clips not in the library: {missing[:5]}")
        _CACHE.clear()
        _CACHE[key] = [lib.clips[n] for n in names]
    return _CACHE[key]


WORKER_MEMORY_GROWTH_BYTES = 8 << 30
"""How much a loky worker may grow past its size after its first task before loky replaces
it (loky's own default, 300 MB, is meant to catch leaks)."""


def keep_loky_worker() -> None:
    """Keep this loky worker process for the next tasks. loky replaces a worker whose memory
    grew by 300 MB since its first task; ours grow by design (the motion library, compiled
    bodies kept warm, both bounded by their caches), and a replaced worker reloads all of it,
    seconds of a core each time. loky reads the
    threshold from its module at every check, in the worker, so the worker raises its own.
    (No effect outside loky workers; the Dask backend keeps its workers anyway.)"""
    try:
        from joblib.externals.loky import process_executor
    except ImportError:          # a joblib without its vendored loky
        return
    if getattr(process_executor, "_MAX_MEMORY_LEAK_SIZE", 0) < WORKER_MEMORY_GROWTH_BYTES:
        process_executor._MAX_MEMORY_LEAK_SIZE = WORKER_MEMORY_GROWTH_BYTES


def _envs(task: CollectTask) -> list[ImitationEnv]:
    clips = _library_clips(task.library)
    key = ("envs", task.library, repr(task.env), task.n_envs)
    if key not in _CACHE:
        for k in [k for k in _CACHE if k[0] == "envs"]:
            del _CACHE[k]
        _CACHE[key] = [ImitationEnv(clips, config=task.env) for _ in range(task.n_envs)]
    return _CACHE[key]


def _policy(task: CollectTask):
    import torch
    from controller.policy import ActorCritic
    torch.set_num_threads(1)
    key = ("policy", repr(task.policy))
    if key not in _CACHE:
        _CACHE[key] = ActorCritic.from_description(task.policy)
    net = _CACHE[key]
    net.load_state_dict({k: torch.tensor(v) for k, v in task.weights.items()})
    return net


def gae(rewards: np.ndarray, values: np.ndarray, next_values: np.ndarray, ends: np.ndarray,
        terminated: np.ndarray, *, gamma: float, lam: float) -> np.ndarray:
    """Generalised advantage estimates for one environment's (T,) sequence: ``next_values[t]``
    is V of the state after step t (the bootstrap value where an episode was truncated),
    ``ends[t]`` marks the last step of an episode, ``terminated[t]`` a failure (no bootstrap)."""
    adv = np.zeros_like(rewards)
    last = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        nv = 0.0 if terminated[t] else next_values[t]
        delta = rewards[t] + gamma * nv - values[t]
        last = delta + gamma * lam * (0.0 if ends[t] else last)
        adv[t] = last
    return adv


def collect(task: CollectTask) -> Batch:
    """Run ``task.n_steps`` steps in each of ``task.n_envs`` environments with the policy's
    stochastic actions; see ``Batch``."""
    import time
    import torch
    from controller.policy import ObsNormalizer
    import mujoco
    t0 = time.perf_counter()
    keep_loky_worker()
    # the environment reports divergence in ``info``; MuJoCo's own warning would print and
    # write MUJOCO_LOG.TXT from every worker
    mujoco.set_mju_user_warning(lambda message: None)
    envs = _envs(task)
    net = _policy(task)
    norm = ObsNormalizer(net.obs_dim)
    norm.load_state_dict(task.obs_norm)
    rng = np.random.default_rng(task.seed)
    probs = np.asarray(task.clip_probs, dtype=float)
    probs = probs / probs.sum()
    pool = DesignPool(task.designs, p_new=task.new_design_prob, size=envs[0].config.body_cache,
                      recent=task.recent_designs)
    clip_sampler = lambda r: int(r.choice(len(probs), p=probs))
    for env in envs:
        env.design_sampler = pool
        env.clip_sampler = clip_sampler
        env.assist = task.assist
    E, T, D, A = len(envs), task.n_steps, net.obs_dim, net.act_dim
    log_std = net.log_std.numpy().astype(np.float64)     # the weights' (a stage may lower it)
    std = np.exp(log_std)
    obs_buf = np.zeros((T, E, D), np.float32)
    act_buf = np.zeros((T, E, A), np.float32)
    logp_buf, val_buf, rew_buf = (np.zeros((T, E)) for _ in range(3))
    next_val = np.zeros((T, E))
    ends = np.zeros((T, E), bool)
    term = np.zeros((T, E), bool)
    term_names = ("pose", "vel", "pos", "rfc")
    terms = {k: np.zeros((T, E)) for k in term_names}
    episodes: list[dict] = []
    ep_ret = np.zeros(E)
    ep_len = np.zeros(E, int)
    obs = np.stack([env.reset(seed=int(rng.integers(2**31)))[0] for env in envs])

    def forward(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            o = torch.as_tensor(norm.normalize(x), dtype=torch.float32)
            return net.actor(o).numpy().astype(np.float64), net.value(o).numpy().astype(np.float64)

    mu, value = forward(obs)
    for t in range(T):
        noise = rng.standard_normal((E, A))
        action = mu + std * noise
        obs_buf[t], act_buf[t] = obs, action
        logp_buf[t] = -0.5 * (noise ** 2).sum(axis=1) - (log_std.sum() + 0.5 * A * np.log(2 * np.pi))
        val_buf[t] = value
        finals = {}
        for i, (env, (o, r, failed, truncated, info)) in enumerate(zip(envs, step_all(envs, action))):
            rew_buf[t, i] = r
            for k in term_names:
                terms[k][t, i] = info["reward_terms"].get(k, 0.0)
            ep_ret[i] += r
            ep_len[i] += 1
            if failed or truncated:
                ends[t, i], term[t, i] = True, failed
                at_clip_end = env.start + env.t >= env.clips[env.clip_id].n_frames - 1
                episodes.append({"clip": info["clip"], "category": env.clips[env.clip_id].category,
                                 "clip_id": env.clip_id, "length": int(ep_len[i]),
                                 "return": float(ep_ret[i]), "success": not failed,
                                 "diverged": bool(info.get("diverged")), "clip_end": at_clip_end})
                if truncated:
                    finals[i] = o
                ep_ret[i], ep_len[i] = 0.0, 0
                o, _ = env.reset()
            obs[i] = o
        mu, value = forward(obs)
        next_val[t] = value
        if finals:
            _, v_final = forward(np.stack(list(finals.values())))
            for i, v in zip(finals, v_final):
                next_val[t, i] = v
    adv = np.stack([gae(rew_buf[:, i], val_buf[:, i], next_val[:, i], ends[:, i], term[:, i],
                        gamma=task.gamma, lam=task.lam) for i in range(E)], axis=1)
    flat = lambda x: x.transpose(1, 0, *range(2, x.ndim)).reshape(E * T, *x.shape[2:])
    return Batch(obs=flat(obs_buf), actions=flat(act_buf), logp=flat(logp_buf), values=flat(val_buf),
                 advantages=flat(adv), returns=flat(adv + val_buf), rewards=flat(rew_buf),
                 terms={k: flat(v) for k, v in terms.items()}, episodes=episodes,
                 seconds=time.perf_counter() - t0, recent_designs=list(pool.recent))


def collect_parallel(tasks: Sequence[CollectTask], *, n_jobs: int | None = None,
                     scheduler: str | None = None) -> list[Batch]:
    """Run ``tasks`` in parallel: joblib's loky processes (``n_jobs``, default the CPU count),
    or the workers of the Dask cluster at ``scheduler`` through joblib's dask backend."""
    import joblib
    if scheduler:
        from distributed import Client
        key = ("client", scheduler)
        if key not in _CLIENTS:
            _CLIENTS[key] = Client(scheduler)
        with joblib.parallel_backend("dask"):
            return joblib.Parallel()(joblib.delayed(collect)(t) for t in tasks)
    n = n_jobs or os.cpu_count() or 1
    if n == 1:
        return [collect(t) for t in tasks]
    return joblib.Parallel(n_jobs=n, backend="loky")(joblib.delayed(collect)(t) for t in tasks)


_CLIENTS: dict = {}


def close_clients(scheduler: str | None = None) -> None:
    """Disconnect from the Dask scheduler at ``scheduler`` (None: from every one) that
    ``collect_parallel`` connected to; a later call connects afresh."""
    for key in [k for k in _CLIENTS if scheduler is None or k == ("client", scheduler)]:
        _CLIENTS.pop(key).close()
