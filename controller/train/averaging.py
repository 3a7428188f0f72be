"""Checkpoint averaging: one controller whose actor weights are the mean of several checkpoints
of one training lineage (stochastic weight averaging over snapshots, a "model soup").

PPO's last iterate wanders from checkpoint to checkpoint (clips succeed in one and fail in the
next); the mean of nearby checkpoints sits nearer the centre of that basin. The members
normalise observations with their own running statistics, so before averaging each member's
first layer is re-expressed in the last member's statistics (exactly, up to the +-5 std
clip): with x_i = (x - m_i) / s_i and x = m + s * z,  W_i x_i + b_i = (W_i diag(s / s_i)) z +
(W_i (m - m_i) / s_i + b_i).
"""
from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import asdict

import torch

from controller.checkpoint import Controller
from controller.policy import ObsNormalizer


def refold_actor(ctrl: Controller, norm: ObsNormalizer) -> dict[str, torch.Tensor]:
    """``ctrl``'s actor weights (float64) rewritten to read observations normalised by
    ``norm`` instead of ``ctrl.norm``: the same actions for every observation whose
    normalised value stays inside the clip under both."""
    sd = {k: v.detach().clone().double() for k, v in ctrl.net.actor.state_dict().items()}
    w, b = "0.weight", "0.bias"
    if w not in sd or sd[w].shape[1] != norm.mean.size:
        raise ValueError(f"actor's first layer: expected '0.weight' of {norm.mean.size} inputs, "
                         f"got {[(k, tuple(v.shape)) for k, v in sd.items()][:1]}")
    s_i = ctrl.norm.std
    scale = torch.as_tensor(norm.std / s_i)
    shift = torch.as_tensor((norm.mean - ctrl.norm.mean) / s_i)
    sd[b] = sd[b] + sd[w] @ shift
    sd[w] = sd[w] * scale[None, :]
    return sd


def average_controllers(ctrls: Sequence[Controller], *, sources: Sequence[str],
                        samples_total: int | None = None,
                        hours_total: float | None = None) -> Controller:
    """The controller whose actor is the mean of ``ctrls``' actors, all read through the
    last member's observation statistics; the last member also gives the environment
    config and the rest of ``info``.

    ``samples_total``/``hours_total``: what the members cost together from scratch. Members
    that branch from one run (continuations of one checkpoint) share their common past, which
    their own records cannot tell apart, so pass the union when they branch; the default is
    the largest member's record (exact only when every member lies on one path)."""
    if len(ctrls) < 1 or len(ctrls) != len(sources):
        raise ValueError(f"expected one source name per controller, got {len(ctrls)} controllers "
                         f"and {len(sources)} sources")
    last = ctrls[-1]
    for c, src in zip(ctrls, sources):
        if c.net.describe() != last.net.describe():
            raise ValueError(f"{src}: network {c.net.describe()} differs from {sources[-1]}'s "
                             f"{last.net.describe()}; only one architecture can be averaged")
        if asdict(c.env) != asdict(last.env):
            raise ValueError(f"{src}: environment config differs from {sources[-1]}'s "
                             f"(rfc {c.env.rfc} vs {last.env.rfc}); average checkpoints of one run")
    folded = [refold_actor(c, last.norm) for c in ctrls]
    mean = {k: (sum(sd[k] for sd in folded) / len(folded)).float() for k in folded[0]}
    net = copy.deepcopy(last.net)
    net.actor.load_state_dict(mean)
    norm = copy.deepcopy(last.norm)
    members = [{"source": src, "samples_total": int(c.info.get("samples_total", c.info.get("samples", 0))),
                "hours_total": float(c.info.get("hours_total", c.info.get("hours", 0.0)))}
               for c, src in zip(ctrls, sources)]
    info = dict(last.info)
    info["averaged_from"] = members
    info["samples_total"] = int(samples_total if samples_total is not None
                                else max(m["samples_total"] for m in members))
    info["hours_total"] = float(hours_total if hours_total is not None
                                else max(m["hours_total"] for m in members))
    return Controller(net=net, norm=norm, env=last.env, info=info)
