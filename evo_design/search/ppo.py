"""The paper's design-and-control PPO (Sec. 3.3, Algorithm 1): a design policy
pi^D(D | s_0, q^_0) trained with PPO against the frozen controller.

An episode has two stages. The design stage (t = 0) samples a design D from the policy, a
Gaussian over the normalised design vector (the symmetric half with ``symmetric``, as in
CMA-ES); it gets reward r_0 = 0. The control stage rolls the frozen controller over the target
clips with that body (``evo_design.evaluator``: parallel, resumable, failures scored as
failures) and earns the imitation return, the same objective as CMA-ES (``objective``).

Conditioning: the policy sees (s_0, q^_0) as the controller's own observation at the clip's
first frame on the base body D_0 (reference state initialisation puts s_0 on the reference, so
this holds the initial state and the first reference frame), normalised with the controller's
frozen statistics, the design part dropped (it is D_0 for every clip). Each target clip's
features go through a small MLP encoder and are mean-pooled: one design for the whole set,
which is what the objective scores. These inputs are constant for a search; the MLP keeps the
policy the paper's (and lets one policy serve several clip sets), but in a single search it
acts as a learnt offset from the base design, where the mean starts (zero-initialised head).

Value function: V(s, D, stage), one MLP on (pooled clip features, design, stage flag). At the
design stage it is V(s_0, D_0), a baseline for the design action; at the control stage
V(s_1, D), the value of the first control state with the sampled body. The control stage is
one macro-step whose reward is the whole imitation return: the controller is frozen and acts
with its mean action, so the return is a deterministic function of D and the values of later
control states would only serve to train the controller, which never changes. GAE over the two
stages (gamma = 1, so the return is exactly the search objective):
A_0 = lambda * R + (1 - lambda) * V(s_1, D) - V(s_0, D_0). Values are in return per control
step (R / cost), so one learning rate suits short and long clips.

Exploration: the log-std is annealed log-linearly from ``sigma0`` (CMA-ES's initial step,
for equal footing) to ``sigma_final`` over the budget, or learnt (``learn_log_std``). The
schedule is a function of the control steps spent, kept in the state (``anneal``): a search
resumed with the same budget follows it exactly; one resumed with another budget goes on from
the log-std it had reached to ``sigma_final`` at the new budget (``resumed_anneal``), so a
finished search given more steps keeps exploring at ``sigma_final`` rather than starting its
anneal again. Raw
samples are kept for the likelihoods; the evaluated design is the sample clamped to [-1, 1].
After every update the policy's mean design (the D Algorithm 1 returns) is scored as well
(``eval_mean``; one evaluation per update, in the budget, not trained on): it is the
policy's own answer, and its return shows whether the policy itself improves (in d
dimensions a sample lies ~sqrt(d) sigma from the mean, so the samples alone say little about
it).

The update: PPO's clipped surrogate on the design action, ``update_epochs`` full-batch Adam
steps, with the value function regressed on both stages' GAE targets. In this many dimensions
an update that moves the mean usefully sends nearly every sample's likelihood ratio out of
[1 - clip, 1 + clip], so the ratio clip does not bound the step; the learning rate and the
epochs do (Adam moves each weight ~lr per step), and ``target_kl`` bounds it by the exact KL of
the old and new Gaussians (checked before every step); ``ppo_updates.csv`` records each
update's KL.

Budget, base design and outputs are those of ``evo_design.search.common``, as for CMA-ES: the
base design is evaluated first, every design costs the clips' frames - 1 control steps (keep
clips included, with ``keep_weight``), the search stops before a batch that would pass the
budget, and the result is a ``SearchResult`` whose ``best`` is the best design evaluated.
Resumable: after sampling a batch and after every update the networks, optimisers, the
sampling generator, the pending batch and the history are pickled to ``state_path``.
"""
from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
import torch
from torch import nn

from bodies import Design
from controller.motion.clip import Clip
from evo_design.errors import SettingError
from evo_design.evaluator import Evaluator, PairResult
from evo_design.search.common import (DEFAULT_BUDGET, DEFAULT_PRESET, DEFAULT_SYMMETRIC,
                                      Evaluation, SearchResult, SearchRun,
                                      SearchSpace, check_shared_settings)

STATE_FORMAT = "evo-design ppo state 1"
_DTYPE = torch.float64      # designs are keyed by their exact values: sample in double


@dataclass
class PpoConfig:
    budget: int = DEFAULT_BUDGET     # control steps (a pair costs the clip's frames - 1)
    batch_size: int = 16             # designs sampled per PPO update (CMA-ES's popsize)
    eval_mean: bool = True           # also score the updated policy's mean design (the D
                                     # Algorithm 1 returns) after each update; not trained on
    sigma0: float = 0.3              # initial std of the design Gaussian, normalised units
    sigma_final: float = 0.1         # std when the budget is spent (log-linear anneal)
    learn_log_std: bool = False      # learn a state-independent log-std instead of annealing
    symmetric: bool = DEFAULT_SYMMETRIC  # the symmetric half (R_ fields tied to L_; default)
    seed: int = 0                    # seeds the networks' initialisation and the sampling
    objective: str = "episode"       # a pair's score: objectives.OBJECTIVES
    keep_weight: float = 0.0         # weight of the keep clips' return beside the targets'
    fixed: tuple[tuple[str, float], ...] = ()  # (key, value) fields left out of the search
    constraints: tuple[tuple[str, float, float], ...] = ()  # (property, low, high) on the body
    preset: str = DEFAULT_PRESET   # the ranges a body may take: presets.PRESET_NAMES (human)
    init: tuple[tuple[str, float], ...] = ()  # the start's (key, value) fields (): the base body
    update_epochs: int = 10          # PPO epochs over each batch
    minibatches: int = 1             # minibatches per epoch (a batch is a handful of designs)
    clip_coef: float = 0.2           # PPO's ratio clip
    policy_lr: float = 3e-3          # Adam, design policy (Adam moves every coordinate ~lr
                                     # a step, even noisy ones)
    value_lr: float = 3e-3           # Adam, value function
    gae_lambda: float = 0.95         # weight of the design's own return against V(s_1, D)
    norm_adv: bool = True            # standardise advantages over the batch
    ent_coef: float = 0.0            # entropy bonus (only acts with learn_log_std)
    max_grad_norm: float = 0.5       # gradient clipping
    target_kl: float | None = None   # stop an update once KL(old || new) > 1.5 x this
    hidden: int = 64                 # width of the policy and value MLPs

    def __post_init__(self) -> None:
        check_shared_settings(self)
        if self.batch_size < 2:
            raise SettingError(f"batch_size must be >= 2 designs, got {self.batch_size}")
        if not (self.sigma0 > 0 and self.sigma_final > 0):
            raise SettingError(f"sigma0 and sigma_final must be > 0, got {self.sigma0}, "
                             f"{self.sigma_final}")
        if self.update_epochs < 1 or not 1 <= self.minibatches <= self.batch_size:
            raise SettingError(f"update_epochs must be >= 1 and minibatches in [1, batch_size], "
                             f"got {self.update_epochs}, {self.minibatches}")
        if not self.clip_coef > 0 or not 0.0 <= self.gae_lambda <= 1.0:
            raise SettingError(f"clip_coef must be > 0 and gae_lambda in [0, 1], got "
                             f"{self.clip_coef}, {self.gae_lambda}")
        if not (self.policy_lr > 0 and self.value_lr > 0 and self.max_grad_norm > 0):
            raise SettingError("policy_lr, value_lr and max_grad_norm must be > 0")
        if self.hidden < 1:
            raise SettingError(f"hidden must be >= 1, got {self.hidden}")

    @classmethod
    def from_options(cls, *, budget: int, popsize: int | None, sigma0: float, symmetric: bool,
                     seed: int, objective: str, keep_weight: float,
                     fixed: tuple[tuple[str, float], ...] = (),
                     constraints: tuple[tuple[str, float, float], ...] = (),
                     preset: str = DEFAULT_PRESET,
                     init: tuple[tuple[str, float], ...] = ()) -> "PpoConfig":
        """The settings from the options every search method shares (``search.METHODS``):
        ``popsize`` is the designs per update (``None``: the default batch size)."""
        return cls(budget=budget, batch_size=popsize or cls.batch_size, sigma0=sigma0,
                   symmetric=symmetric, seed=seed, objective=objective, keep_weight=keep_weight,
                   fixed=fixed, constraints=constraints, preset=preset, init=init)


# ---- networks -------------------------------------------------------------------------------
class DesignPolicy(nn.Module):
    """pi^D(D | s_0, q^_0) = N(x0 + mu(features), diag sigma^2) over the normalised design
    vector; ``features`` (clips, F) are mean-pooled after the encoder."""

    def __init__(self, feature_dim: int, x0: np.ndarray, *, hidden: int, sigma0: float,
                 learn_log_std: bool) -> None:
        super().__init__()
        dim = len(x0)
        self.encoder = nn.Sequential(nn.Linear(feature_dim, hidden), nn.Tanh())
        self.head = nn.Sequential(nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, dim))
        with torch.no_grad():        # start at the base design, like CMA-ES
            self.head[-1].weight.zero_()
            self.head[-1].bias.zero_()
        self.register_buffer("x0", torch.as_tensor(np.asarray(x0, float)))
        log_std = torch.full((dim,), math.log(sigma0))
        if learn_log_std:
            self.log_std = nn.Parameter(log_std)
        else:
            self.register_buffer("log_std", log_std)
        self.to(_DTYPE)

    def mean(self, features: torch.Tensor) -> torch.Tensor:
        """(dim,) the mean design of the clip set."""
        return self.x0 + self.head(self.encoder(features).mean(dim=0))

    def dist(self, features: torch.Tensor, log_std: torch.Tensor | None = None):
        """The design Gaussian; ``log_std`` (dim,) overrides the module's (the annealed one)."""
        ls = self.log_std if log_std is None else log_std
        return torch.distributions.Normal(self.mean(features), ls.exp())


class DesignValue(nn.Module):
    """V(s, D, stage) in return per control step: stage 0 is the design stage at (s_0, D_0),
    stage 1 the first control state with the sampled body D."""

    def __init__(self, feature_dim: int, dim: int, *, hidden: int) -> None:
        super().__init__()
        self.encoder = nn.Sequential(nn.Linear(feature_dim, hidden), nn.Tanh())
        self.body = nn.Sequential(nn.Linear(hidden + dim + 1, hidden), nn.Tanh(),
                                  nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, 1))
        self.to(_DTYPE)

    def forward(self, features: torch.Tensor, designs: torch.Tensor,
                stage: torch.Tensor) -> torch.Tensor:
        """(N,) values of designs (N, dim) at stages (N,) (0 or 1)."""
        h = self.encoder(features).mean(dim=0).expand(designs.shape[0], -1)
        return self.body(torch.cat([h, designs, stage[:, None].to(_DTYPE)], dim=-1)).squeeze(-1)


@dataclass
class DesignAgent:
    """The design policy, its value function and their optimisers."""

    policy: DesignPolicy
    value: DesignValue
    policy_opt: torch.optim.Optimizer
    value_opt: torch.optim.Optimizer

    @classmethod
    def create(cls, feature_dim: int, x0: np.ndarray, config: PpoConfig) -> "DesignAgent":
        with torch.random.fork_rng(devices=[]):       # seeded, and the global stream untouched
            torch.manual_seed(config.seed)
            policy = DesignPolicy(feature_dim, x0, hidden=config.hidden, sigma0=config.sigma0,
                                  learn_log_std=config.learn_log_std)
            value = DesignValue(feature_dim, len(x0), hidden=config.hidden)
        return cls(policy, value, torch.optim.Adam(policy.parameters(), lr=config.policy_lr),
                   torch.optim.Adam(value.parameters(), lr=config.value_lr))

    def state_dict(self) -> dict:
        return {"policy": self.policy.state_dict(), "value": self.value.state_dict(),
                "policy_opt": self.policy_opt.state_dict(), "value_opt": self.value_opt.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.policy.load_state_dict(state["policy"])
        self.value.load_state_dict(state["value"])
        self.policy_opt.load_state_dict(state["policy_opt"])
        self.value_opt.load_state_dict(state["value_opt"])


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    """Tiny networks: one thread is as fast and makes every run bit-for-bit repeatable."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


# ---- the design stage -----------------------------------------------------------------------
@dataclass
class DesignBatch:
    """One PPO batch's design stage: the samples and their likelihoods (the returns come
    from the control stage, the evaluator)."""

    raw: np.ndarray          # (N, dim) sampled normalised designs, before clamping to [-1, 1]
    log_prob: np.ndarray     # (N,) their log-likelihood under the sampling policy
    log_std: np.ndarray      # (dim,) the log-std they were sampled with

    @property
    def designs(self) -> np.ndarray:
        """(N, dim) the designs the control stage simulates: the samples clamped to [-1, 1]."""
        return np.clip(self.raw, -1.0, 1.0)


def log_std_at(config: PpoConfig, fraction: float) -> float:
    """The annealed log-std after ``fraction`` (0..1) of the budget: log-linear from
    ``sigma0`` to ``sigma_final``."""
    f = min(max(fraction, 0.0), 1.0)
    return (1.0 - f) * math.log(config.sigma0) + f * math.log(config.sigma_final)


def new_anneal(config: PpoConfig) -> dict:
    """A new search's exploration schedule, as its state keeps it: log-linear from
    ``sigma0`` at step 0 to ``sigma_final`` at the budget (``log_std_at``)."""
    return {"from_steps": 0, "from_log_std": math.log(config.sigma0), "to_steps": config.budget}


def anneal_log_std(anneal: dict, spent: int, *, sigma_final: float) -> float:
    """The log-std of a batch sampled after ``spent`` control steps under ``anneal``:
    log-linear from ``from_log_std`` at ``from_steps`` to log ``sigma_final`` at ``to_steps``,
    held there past it. A new schedule gives ``log_std_at(config, spent / budget)`` exactly."""
    start, end = anneal["from_steps"], anneal["to_steps"]
    fraction = (spent - start) / (end - start) if end > start else 1.0
    f = min(max(fraction, 0.0), 1.0)
    return (1.0 - f) * anneal["from_log_std"] + f * math.log(sigma_final)


def resumed_anneal(anneal: dict, spent: int, *, budget: int, sigma_final: float) -> dict:
    """The schedule of a search resumed after ``spent`` steps with ``budget``: the same one at
    the same budget (the resumed search repeats an uninterrupted one); under another budget
    it goes on from the log-std it had reached at ``spent`` to ``sigma_final`` at the new
    budget (so a finished search given more steps explores at ``sigma_final``, and one cut
    short spreads the rest of its anneal over the new budget)."""
    if anneal["to_steps"] == budget:
        return anneal
    return {"from_steps": spent,
            "from_log_std": anneal_log_std(anneal, spent, sigma_final=sigma_final),
            "to_steps": budget}


def sample_designs(agent: DesignAgent, features: np.ndarray, n: int, *,
                   generator: torch.Generator, log_std: float | None = None) -> DesignBatch:
    """The design stage of ``n`` episodes: D ~ pi^D(D | s_0, q^_0) (``log_std``: the annealed
    value; None: the policy's own, learnt one)."""
    if n < 1:
        raise ValueError(f"n must be >= 1 designs, got {n}")
    with _one_thread(), torch.no_grad():
        f = torch.as_tensor(features, dtype=_DTYPE)
        own = agent.policy.log_std.detach()
        ls = own if log_std is None else torch.full_like(own, log_std)
        dist = agent.policy.dist(f, ls)
        eps = torch.randn((n, len(ls)), generator=generator, dtype=_DTYPE)
        raw = dist.mean + eps * dist.stddev
        return DesignBatch(raw=raw.numpy().copy(), log_prob=dist.log_prob(raw).sum(-1).numpy().copy(),
                           log_std=ls.numpy().copy())


def stage_rewards(returns: np.ndarray) -> np.ndarray:
    """(N, 2) rewards of the two stages: r_0 = 0 at the design stage (changing the body earns
    nothing), then the control stage's imitation return."""
    returns = np.asarray(returns, dtype=float)
    return np.stack([np.zeros_like(returns), returns], axis=1)


def design_advantages(rewards: np.ndarray, v_design: np.ndarray, v_control: np.ndarray, *,
                      lam: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GAE (gamma = 1) over the two stages, the control stage ending the episode: the design
    action's advantage and the value targets of both stages, all per control step."""
    delta0 = rewards[:, 0] + v_control - v_design
    delta1 = rewards[:, 1] - v_control
    adv = delta0 + lam * delta1
    return adv, adv + v_design, delta1 + v_control


def ppo_update(agent: DesignAgent, features: np.ndarray, batch: DesignBatch, returns: np.ndarray,
               *, cost: int, config: PpoConfig, generator: torch.Generator) -> dict:
    """PPO's clipped update of the design policy (and its value function) from one batch;
    ``returns`` (N,) are the control stage's imitation returns, ``cost`` the control steps per
    design (values are per step). Returns the update's statistics."""
    returns = np.asarray(returns, dtype=float)
    n = len(returns)
    if batch.raw.shape[0] != n or cost < 1:
        raise ValueError(f"{batch.raw.shape[0]} designs, {n} returns, cost {cost}: expected as "
                         "many returns as designs and cost >= 1")
    params = [p for g in agent.policy_opt.param_groups + agent.value_opt.param_groups
              for p in g["params"]]
    owned = {id(p) for p in list(agent.policy.parameters()) + list(agent.value.parameters())}
    assert all(id(p) in owned for p in params), "only the design policy and its value train"
    with _one_thread():
        f = torch.as_tensor(features, dtype=_DTYPE)
        raw = torch.as_tensor(batch.raw, dtype=_DTYPE)
        designs = torch.as_tensor(batch.designs, dtype=_DTYPE)
        x0 = agent.policy.x0.expand(n, -1)
        stage0, stage1 = torch.zeros(n), torch.ones(n)
        with torch.no_grad():
            v0 = agent.value(f, x0, stage0).numpy()
            v1 = agent.value(f, designs, stage1).numpy()
        adv, target0, target1 = design_advantages(stage_rewards(returns / cost), v0, v1,
                                                  lam=config.gae_lambda)
        adv = torch.as_tensor(adv, dtype=_DTYPE)
        if config.norm_adv:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        target0, target1 = (torch.as_tensor(t, dtype=_DTYPE) for t in (target0, target1))
        old_lp = torch.as_tensor(batch.log_prob, dtype=_DTYPE)
        fixed_std = None if config.learn_log_std else torch.as_tensor(batch.log_std, dtype=_DTYPE)
        mean_before = agent.policy.mean(f).detach().clone()
        old = torch.distributions.Normal(mean_before,
                                         torch.as_tensor(batch.log_std, dtype=_DTYPE).exp())
        stats = {"epochs": 0, "steps": 0, "early_stop": False}
        for _ in range(config.update_epochs):
            order = torch.randperm(n, generator=generator)
            for mb in order.chunk(config.minibatches):
                dist = agent.policy.dist(f, fixed_std)
                # the exact KL of the two Gaussians (a sample estimate from one batch is
                # useless in this many dimensions); stop before a step once the policy has
                # moved far enough (SB3's rule)
                kl = torch.distributions.kl_divergence(old, dist).sum().detach()
                if config.target_kl is not None and float(kl) > 1.5 * config.target_kl:
                    stats["early_stop"] = True
                    break
                ratio = (dist.log_prob(raw[mb]).sum(-1) - old_lp[mb]).exp()
                pg = torch.max(-adv[mb] * ratio,
                               -adv[mb] * ratio.clamp(1 - config.clip_coef, 1 + config.clip_coef))
                loss = pg.mean() - config.ent_coef * dist.entropy().sum()
                agent.policy_opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.policy.parameters(), config.max_grad_norm)
                agent.policy_opt.step()
                v_loss = 0.5 * ((agent.value(f, x0[mb], stage0[mb]) - target0[mb]) ** 2
                                + (agent.value(f, designs[mb], stage1[mb]) - target1[mb]) ** 2).mean()
                agent.value_opt.zero_grad()
                v_loss.backward()
                nn.utils.clip_grad_norm_(agent.value.parameters(), config.max_grad_norm)
                agent.value_opt.step()
                stats.update(steps=stats["steps"] + 1, policy_loss=float(pg.mean().detach()),
                             value_loss=float(v_loss.detach()))
            if stats["early_stop"]:
                break
            stats["epochs"] += 1
        with torch.no_grad():
            dist = agent.policy.dist(f, fixed_std)
            ratio = (dist.log_prob(raw).sum(-1) - old_lp).exp()
            stats.update(kl=float(torch.distributions.kl_divergence(old, dist).sum()),
                         clipfrac=float(((ratio - 1).abs() > config.clip_coef).to(_DTYPE).mean()),
                         mean_shift=float((dist.mean - mean_before).norm()),
                         return_mean=float(returns.mean()), return_max=float(returns.max()),
                         sigma=float(np.exp(batch.log_std).mean()))
    return stats


# ---- (s_0, q^_0): the clips' first-frame features --------------------------------------------
def clip_features(clips: Sequence[Clip], checkpoint: str | Path) -> np.ndarray:
    """(clips, F) the controller's observation at each clip's first frame on the base body
    (s_0 on the reference by reference state initialisation, the next reference frame),
    normalised with the controller's frozen statistics; the design part, D_0 for every clip,
    dropped."""
    from dataclasses import replace
    from controller.checkpoint import Controller
    from controller.sim.env import ImitationEnv
    from controller.sim.features import obs_slices

    controller = Controller.load(checkpoint)
    keep = np.ones(controller.norm.mean.size, dtype=bool)
    keep[obs_slices()["design"]] = False
    config = replace(controller.env, random_start=False, window=2)
    rows = []
    for clip in clips:
        env = ImitationEnv([clip], design=Design.default(), config=config)
        obs, _ = env.reset(options={"start": 0})
        rows.append(controller.norm.normalize(obs)[keep])
    return np.asarray(rows, dtype=float)


# ---- the search -----------------------------------------------------------------------------
@dataclass
class PpoSearchResult(SearchResult):
    mean_design: Design | None = None                    # the policy's final mean (clamped)
    updates: list[dict] = field(default_factory=list)    # per PPO update: loss, KL, sigma, ...


def ppo_search(clips: Sequence[Clip], *, evaluator: Evaluator, config: PpoConfig | None = None,
               state_path: str | Path, resume: bool = False, keep_clips: Sequence[Clip] = (),
               on_start: Callable[[int], None] | None = None,
               on_result: Callable[[PairResult], None] | None = None,
               on_generation: Callable[[list[Evaluation]], None] | None = None) -> PpoSearchResult:
    """Run (or, with ``resume``, continue) a PPO design search for ``clips``. The callbacks are
    ``cma_search``'s: ``on_start`` gets the control steps a resumed search had spent,
    ``on_result`` every pair as it finishes, ``on_generation`` the history after an update;
    ``keep_clips`` as there (the design policy still sees only the targets' first frames)."""
    config = config or PpoConfig()
    run = SearchRun(clips, evaluator=evaluator, config=config, state_path=state_path,
                    keep_clips=keep_clips, on_result=on_result)
    n = config.batch_size
    per_batch = n + int(config.eval_mean)          # designs evaluated per update

    def new() -> dict:
        if not run.fits(1 + per_batch):
            raise SettingError(f"budget {config.budget} control steps is too small: the base "
                             f"design and one batch of {per_batch} designs cost "
                             f"{run.cost * (1 + per_batch)} on these clips")
        x0 = SearchSpace.of(config).x0()
        features = clip_features(run.clips, run.checkpoint)
        agent = DesignAgent.create(features.shape[1], x0, config)
        generator = torch.Generator().manual_seed(config.seed)
        return {"features": features, "x0": x0, "agent": agent.state_dict(),
                "generator": generator.get_state(), "pending": None, "mean_pending": False,
                "updates": [], "anneal": new_anneal(config)}

    state = run.open(resume=resume, fmt=STATE_FORMAT, kind="PPO", new=new)
    # a state saved before the schedule was kept annealed over its first run's budget
    anneal = state.get("anneal") or {**new_anneal(config),
                                     "to_steps": state["config"].get("budget", config.budget)}
    state["anneal"] = resumed_anneal(anneal, run.spent, budget=config.budget,
                                     sigma_final=config.sigma_final)
    x0, features = state["x0"], state["features"]
    agent = DesignAgent.create(features.shape[1], x0, config)
    agent.load_state_dict(state["agent"])
    generator = torch.Generator()
    generator.set_state(state["generator"])

    if on_start:
        on_start(run.spent)

    def save() -> None:
        run.save(agent=agent.state_dict(), generator=generator.get_state())

    if not run.history:                                  # the base design, evaluated first
        run.evaluate([x0], -1)
        save()

    def policy_mean() -> np.ndarray:
        with _one_thread(), torch.no_grad():
            mean = agent.policy.mean(torch.as_tensor(features, dtype=_DTYPE)).numpy()
        return np.clip(mean, -1.0, 1.0)

    while True:
        if state["pending"] is None and not state["mean_pending"]:
            if not run.fits(per_batch):
                break
            log_std = None if config.learn_log_std else anneal_log_std(
                state["anneal"], run.spent, sigma_final=config.sigma_final)
            state["pending"] = sample_designs(agent, features, n, generator=generator,
                                              log_std=log_std)
            save()
        generation = state["generation"]
        if state["pending"] is not None:                 # the control stage, then the update
            batch: DesignBatch = state["pending"]
            scored = run.evaluate(list(batch.designs), generation)
            # rounded to 1e-9: a rollout's last bits can differ between processes (~1e-15
            # relative); unrounded, PPO's update would carry that into the next designs'
            # exact values and the search would not repeat
            returns = np.round(np.array([e.objective for e in scored]), 9)
            stats = ppo_update(agent, features, batch, returns, cost=run.cost, config=config,
                               generator=generator)
            state["updates"].append({"generation": generation, "steps": run.spent, **stats})
            state.update(pending=None, mean_pending=config.eval_mean)
            save()
        if state["mean_pending"]:                        # the updated policy's own design
            run.evaluate([policy_mean()], generation)
            state["mean_pending"] = False
        state["generation"] = generation + 1
        save()
        if on_generation:
            on_generation(run.history)

    return run.result(PpoSearchResult, stop="budget", popsize=per_batch,
                      mean_design=SearchSpace.of(config).design(policy_mean()),
                      updates=list(state["updates"]))
