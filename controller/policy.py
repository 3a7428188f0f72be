"""The controller's networks: a Gaussian MLP policy with a fixed covariance (its mean is the
action at test time) and a value function, both on normalised observations.

``ObsNormalizer`` keeps running mean and variance (Chan et al.'s parallel update) in float64;
it travels with the weights, so a checkpoint is everything needed to act.
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn

from controller.sim.env import BASE_ACTION_DIM, action_dim
from controller.sim.rfc import rfc_blocks


class ObsNormalizer:
    """Running mean/std of observations; ``normalize`` clips to +-``clip`` standard deviations."""

    def __init__(self, dim: int, *, clip: float = 5.0) -> None:
        self.mean = np.zeros(dim)
        self.var = np.ones(dim)
        self.count = 1e-4
        self.clip = clip

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).reshape(-1, self.mean.size)
        n = x.shape[0]
        if n == 0:
            return
        mean, var = x.mean(axis=0), x.var(axis=0)
        delta = mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + var * n + delta ** 2 * self.count * n / total) / total
        self.count = total

    @property
    def std(self) -> np.ndarray:
        """The scale ``normalize`` divides by (the running std, kept off zero)."""
        return np.sqrt(self.var + 1e-8)

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return np.clip((x - self.mean) / self.std, -self.clip, self.clip)

    def state_dict(self) -> dict:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count, "clip": self.clip}

    def load_state_dict(self, state: dict) -> None:
        self.mean = np.asarray(state["mean"], dtype=np.float64).copy()
        self.var = np.asarray(state["var"], dtype=np.float64).copy()
        self.count = float(state["count"])
        self.clip = float(state["clip"])


@dataclass
class NetConfig:
    hidden: list[int] = field(default_factory=lambda: [1024, 512])  # MLP widths (policy and value)
    log_std: float = -2.3                                           # fixed action log-std (UHC)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """pi(a | s) = N(mu(s), exp(log_std)^2 I) with log_std fixed, and V(s)."""

    def __init__(self, obs_dim: int, act_dim: int, config: NetConfig | None = None) -> None:
        super().__init__()
        self.config = config or NetConfig()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.actor = _mlp([obs_dim, *self.config.hidden, act_dim])
        self.critic = _mlp([obs_dim, *self.config.hidden, 1])
        with torch.no_grad():   # start from the reference pose with unit gains, no residual force
            self.actor[-1].weight.mul_(0.01)
            self.actor[-1].bias.zero_()
        self.register_buffer("log_std", torch.full((act_dim,), float(self.config.log_std)))

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.actor(obs), self.log_std.exp())

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(obs).squeeze(-1)

    def describe(self) -> dict:
        return {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "net": asdict(self.config)}

    @classmethod
    def from_description(cls, desc: dict) -> "ActorCritic":
        return cls(desc["obs_dim"], desc["act_dim"], NetConfig(**desc["net"]))


def swap_rfc_head(net: ActorCritic, new_rfc: str, *, old_rfc: str | None = None) -> ActorCritic:
    """A copy of ``net`` whose actor acts for rfc ``new_rfc``: the first ``BASE_ACTION_DIM``
    rows (PD targets and gains) keep their weights, and so does every residual-force block
    the two modes share (``rfc.rfc_blocks``: RFC-Root's wrench as ``relay``'s 6 numbers); the
    other rows start small as at initialisation. ``old_rfc`` None: no block is shared."""
    new = ActorCritic(net.obs_dim, action_dim(new_rfc), copy.deepcopy(net.config))
    rows = [(slice(0, BASE_ACTION_DIM), slice(0, BASE_ACTION_DIM))]
    if old_rfc is not None:
        if net.act_dim != action_dim(old_rfc):
            raise ValueError(f"the net acts with {net.act_dim} numbers, rfc {old_rfc!r} has {action_dim(old_rfc)}")
        def starts(mode):
            out, at = {}, BASE_ACTION_DIM
            for name, n in rfc_blocks(mode):
                out[name] = slice(at, at + n)
                at += n
            return out
        old, fresh_blocks = starts(old_rfc), starts(new_rfc)
        rows += [(old[k], fresh_blocks[k]) for k in old if k in fresh_blocks]
    last = len(net.actor) - 1
    state = net.state_dict()
    fresh = new.state_dict()
    for k, v in state.items():
        if k in (f"actor.{last}.weight", f"actor.{last}.bias"):
            for src, dst in rows:
                fresh[k][dst] = v[src]
        elif k != "log_std":
            fresh[k] = v
    new.load_state_dict(fresh)
    return new
