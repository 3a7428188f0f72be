"""Roll a frozen controller over whole clips and score it with the paper's metrics.

Each clip is played from its first frame to its last with the policy's mean action. When the
body strays past the termination distance (or the simulation diverges) the clip counts as
failed, the body is put back on the reference at that frame, and the rollout goes on, so
MPJPE covers the whole clip as in UHC's evaluation. Clips run in parallel (joblib).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Callable, Sequence

import numpy as np

from bodies.design import Design
from controller.checkpoint import Controller
from controller.clip import Clip
from controller.env import ImitationEnv
from controller.metrics import FAIL_DISTANCE_M, imitation_metrics, success_rate


@dataclass
class ClipResult:
    clip: str
    category: str
    frames: int
    success: bool
    mpjpe: float          # mm, root-relative
    mpjpe_g: float        # mm, global
    accel: float          # mm/frame^2
    resets: int           # times the body was put back on the reference
    first_failure: int    # frame of the first failure, -1 if none
    residual_bw: float    # mean total residual force magnitude per step, body weights
    ret: float = 0.0      # imitation return: the sum of the per-step rewards over the clip
    error: str = ""       # why the clip could not be run at all (then success is False)

    def row(self) -> dict:
        return asdict(self)


@dataclass
class Rollout:
    pred: np.ndarray      # (T, 24, 3) simulated joint positions, m
    ref: np.ndarray       # (T, 24, 3) reference joint positions, m
    qpos: np.ndarray      # (T, nq) simulated MuJoCo positions
    ref_qpos: np.ndarray  # (T, nq)
    resets: list[int]     # frames where the body was put back on the reference
    residual: np.ndarray  # (T-1,) total residual magnitude per step, body weights
    rewards: np.ndarray   # (T-1,) the environment's reward per step (0 on a diverged step)
    threshold_m: float = FAIL_DISTANCE_M  # the failure distance on this body, m


def rollout(controller: Controller, clip: Clip, *, design: Design | None = None,
            rfc: str | None = None, relative_positions: bool | None = None,
            on_step: Callable[[ImitationEnv], None] | None = None) -> Rollout:
    """Play ``clip`` on ``design`` (default: the base body) with ``controller``'s mean action;
    ``rfc`` overrides the residual-force mode only when the action layout allows (same size);
    ``relative_positions`` (default: the controller's setting) measures the position reward and
    the failure distance in base-body heights (``EnvConfig.relative_positions``); ``on_step``
    sees the environment after each control step (before a failure resets it), for diagnostics."""
    config = replace(controller.env, random_start=False, window=max(clip.n_frames, 2),
                     rfc=rfc or controller.env.rfc, fail_on="mean")   # one success rule for all
    if relative_positions is not None:
        config = replace(config, relative_positions=relative_positions)
    env = ImitationEnv([clip], design=design or Design.default(), config=config)
    if env.action_dim != controller.net.act_dim:
        raise ValueError(f"the controller acts for rfc {controller.rfc!r} ({controller.net.act_dim} "
                         f"numbers); rfc {config.rfc!r} needs {env.action_dim}")
    obs, _ = env.reset(options={"start": 0})
    T = env.ref.n_frames
    pred = np.zeros((T, 24, 3))
    qpos = np.zeros((T, env.body.model.nq))
    pred[0], qpos[0] = env.xpos, env.body.data.qpos
    resets, residual, rewards = [], np.zeros(T - 1), np.zeros(T - 1)
    for t in range(1, T):
        obs, rewards[t - 1], failed, _trunc, info = env.step(controller.act(obs))
        residual[t - 1] = float(np.abs(env.body.rfc.magnitudes).sum())
        if on_step is not None:
            on_step(env)
        if failed:
            resets.append(t)
            obs = env.set_state_to_reference(t)
        pred[t], qpos[t] = env.xpos, env.body.data.qpos
    return Rollout(pred=pred, ref=env.ref.xpos.copy(), qpos=qpos, ref_qpos=env.ref.qpos.copy(),
                   resets=resets, residual=residual, rewards=rewards,
                   threshold_m=config.fail_distance_m / env.body.length_scale)


def evaluate_clip(controller: Controller, clip: Clip, *, design: Design | None = None,
                  rfc: str | None = None, relative_positions: bool | None = None) -> ClipResult:
    """One clip's metrics; a clip that cannot be run is a failed result naming the reason."""
    try:
        r = rollout(controller, clip, design=design, rfc=rfc, relative_positions=relative_positions)
    except (ValueError, RuntimeError) as err:
        return ClipResult(clip=clip.name, category=clip.category, frames=clip.n_frames, success=False,
                          mpjpe=float("nan"), mpjpe_g=float("nan"), accel=float("nan"), resets=0,
                          first_failure=0, residual_bw=float("nan"), error=str(err))
    m = imitation_metrics(r.pred, r.ref, fell=bool(r.resets), threshold_m=r.threshold_m)
    return ClipResult(clip=clip.name, category=clip.category, frames=clip.n_frames,
                      success=bool(m["success"]), mpjpe=m["mpjpe"], mpjpe_g=m["mpjpe_g"],
                      accel=m["accel"], resets=len(r.resets),
                      first_failure=r.resets[0] if r.resets else -1,
                      residual_bw=float(r.residual.mean()) if r.residual.size else 0.0,
                      ret=float(r.rewards.sum()))


def _evaluate_many(controller_path: str, clips: list[Clip], design: Design | None,
                   rfc: str | None, relative_positions: bool | None = None) -> list[ClipResult]:
    import torch
    torch.set_num_threads(1)
    controller = Controller.load(controller_path)
    return [evaluate_clip(controller, c, design=design, rfc=rfc, relative_positions=relative_positions)
            for c in clips]


def evaluate(controller_path: str, clips: Sequence[Clip], *, design: Design | None = None,
             rfc: str | None = None, jobs: int = 2,
             relative_positions: bool | None = None) -> list[ClipResult]:
    """Results per clip, in ``clips`` order, computed in ``jobs`` processes."""
    import joblib
    clips = list(clips)
    if jobs <= 1 or len(clips) <= 1:
        return _evaluate_many(controller_path, clips, design, rfc, relative_positions)
    order = np.argsort([-c.n_frames for c in clips])            # long clips first, then deal
    shards = [[clips[i] for i in order[k::jobs]] for k in range(jobs)]
    parts = joblib.Parallel(n_jobs=jobs, backend="loky")(
        joblib.delayed(_evaluate_many)(controller_path, s, design, rfc, relative_positions)
        for s in shards if s)
    by_name = {r.clip: r for part in parts for r in part}
    return [by_name[c.name] for c in clips]


def summarize(results: Sequence[ClipResult]) -> dict:
    """Aggregate success rate and mean metrics (mm) over clips that ran, plus per clip rows."""
    ran = [r for r in results if not r.error]
    mean = lambda k: float(np.mean([getattr(r, k) for r in ran])) if ran else float("nan")
    return {"clips": len(results), "success_rate": success_rate(r.success for r in results),
            "mpjpe": mean("mpjpe"), "mpjpe_g": mean("mpjpe_g"), "accel": mean("accel"),
            "residual_bw": mean("residual_bw"), "errors": len(results) - len(ran),
            "per_clip": [r.row() for r in results]}
