"""Roll a frozen controller over whole clips and score it with the paper's metrics.

Each clip is played from its first frame to its last with the policy's mean action. When the
body strays past the termination distance (or the simulation diverges) the clip counts as
failed, the body is put back on the reference at that frame, and the rollout goes on, so
MPJPE covers the whole clip as in UHC's evaluation. Clips run in parallel (joblib), and the
clips of one worker in lockstep (``rollouts``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Callable, Sequence

import numpy as np

from bodies.design import Design
from controller.checkpoint import Controller
from controller.motion.clip import Clip
from controller.sim.env import ImitationEnv
from controller.sim.metrics import FAIL_DISTANCE_M, imitation_metrics, success_rate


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
    residual_bw: float    # mean over control steps of the residual external force's
                          # magnitude (the net force the residual forces add), body weights
    ret: float = 0.0      # imitation return: the sum of the per-step rewards over the clip
    error: str = ""       # why the clip could not be run at all (then success is False)
    success_max: bool = False        # UHC's rule: no frame's largest joint distance past the
                                     # failure distance, and no reset
    residual_action_bw: float = float("nan")  # mean over steps of the residual action's
                                              # magnitudes summed (what the reward penalises)
    residual_steps: float = float("nan")      # fraction of control steps with any residual force

    def row(self) -> dict:
        return asdict(self)


@dataclass
class Rollout:
    pred: np.ndarray      # (T, 24, 3) simulated joint positions, m
    ref: np.ndarray       # (T, 24, 3) reference joint positions, m
    qpos: np.ndarray      # (T, nq) simulated MuJoCo positions
    ref_qpos: np.ndarray  # (T, nq)
    resets: list[int]     # frames where the body was put back on the reference
    residual: np.ndarray  # (T-1,) the residual action's magnitudes summed per step, body weights
    rewards: np.ndarray   # (T-1,) the environment's reward per step (0 on a diverged step)
    force: np.ndarray | None = None  # (T-1,) the residual external force per step, body
                                     # weights (``ResidualForces.force_bw``)
    threshold_m: float = FAIL_DISTANCE_M  # the failure distance on this body, m
    length_scale: float = 1.0  # errors x this = in base-body heights (1 without relative positions)


PLAY_ERRORS = (ValueError, RuntimeError, FloatingPointError)
"""What a clip that cannot be played raises (a body that does not build is a RuntimeError,
``bodies.BodyBuildError``); anything else is a bug and propagates."""


def rollout_env(controller: Controller, clip: Clip, design: Design | None = None, rfc: str | None = None,
                relative_positions: bool | None = None) -> ImitationEnv:
    """The environment an evaluation plays ``clip`` in: from its first frame to its end, the
    controller's settings (failure judged on the mean joint distance, as in training). ``rfc``
    may name another mode with the same action layout, or ``none`` for any controller: its
    residual-force numbers are then dropped (``acts_for``), the body gets no help at all."""
    config = replace(controller.env, random_start=False, window=max(clip.n_frames, 2),
                     rfc=rfc or controller.env.rfc)
    if relative_positions is not None:
        config = replace(config, relative_positions=relative_positions)
    env = ImitationEnv([clip], design=design or Design.default(), config=config)
    if not fits_controller(controller.net.act_dim, config.rfc):
        raise ValueError(f"the controller acts for rfc {controller.rfc!r} ({controller.net.act_dim} "
                         f"numbers); rfc {config.rfc!r} needs {env.action_dim}")
    return env


def fits_controller(act_dim: int, rfc: str) -> bool:
    """Whether a controller of ``act_dim`` action numbers can act under ``rfc``: the mode's
    own layout, or ``none`` (the residual-force numbers dropped) for any controller."""
    from controller.sim.env import BASE_ACTION_DIM, action_dim
    return act_dim == action_dim(rfc) or (rfc == "none" and act_dim >= BASE_ACTION_DIM)


def acts_for(actions: np.ndarray, env: ImitationEnv) -> np.ndarray:
    """The controller's actions as ``env`` takes them: the first ``env.action_dim`` numbers
    (all of them, unless ``rfc`` none drops the residual forces)."""
    return actions[..., :env.action_dim]


def rollouts(controller: Controller, clips: Sequence[Clip], *,
             design: Design | Sequence[Design] | None = None, rfc: str | None = None,
             relative_positions: bool | None = None,
             on_step: Callable[[ImitationEnv], None] | None = None) -> list["Rollout | Exception"]:
    """``rollout`` for several clips on one design (or ``design[i]`` for ``clips[i]``: a
    batch of pairs), played in lockstep: each frame, one policy
    call for every clip still playing and one batched environment step
    (``controller.sim.vec_env.step_all``), which costs a fraction of as many single calls (the
    policy's forward pass for one observation takes about as long as the physics of its
    step). A clip that cannot be played (too short, an action layout that does not fit, a body
    that does not build) is the exception in its place of the list, and the others go on; if
    a step fails part-way, the clips are played again one by one, so that only the one at
    fault fails."""
    from controller.sim.vec_env import step_all

    designs = list(design) if isinstance(design, Sequence) else [design] * len(clips)
    if len(designs) != len(clips):
        raise ValueError(f"{len(clips)} clips but {len(designs)} designs")
    envs: dict[int, ImitationEnv] = {}
    out: list[Rollout | Exception | None] = [None] * len(clips)
    obs: dict[int, np.ndarray] = {}
    for i, clip in enumerate(clips):
        try:
            env = rollout_env(controller, clip, designs[i], rfc, relative_positions)
            obs[i], _ = env.reset(options={"start": 0})
            envs[i] = env
        except PLAY_ERRORS as err:     # the caller names the reason per clip
            out[i] = err
    T = {i: env.ref.n_frames for i, env in envs.items()}
    pred = {i: np.zeros((T[i], 24, 3)) for i in envs}
    qpos = {i: np.zeros((T[i], env.body.model.nq)) for i, env in envs.items()}
    resets: dict[int, list[int]] = {i: [] for i in envs}
    residual = {i: np.zeros(T[i] - 1) for i in envs}
    force = {i: np.zeros(T[i] - 1) for i in envs}
    rewards = {i: np.zeros(T[i] - 1) for i in envs}
    try:
        for i, env in envs.items():
            pred[i][0], qpos[i][0] = env.xpos, env.body.data.qpos
        for t in range(1, max(T.values(), default=0)):
            live = [i for i in envs if t < T[i]]
            actions = acts_for(controller.act(np.stack([obs[i] for i in live])), envs[live[0]])
            for i, (o, r, failed, _trunc, _info) in zip(live, step_all([envs[i] for i in live], actions)):
                env = envs[i]
                rewards[i][t - 1] = r
                residual[i][t - 1] = float(np.abs(env.body.rfc.magnitudes).sum())
                force[i][t - 1] = env.body.rfc.force_bw
                if on_step is not None:
                    on_step(env)
                if failed:
                    resets[i].append(t)
                    o = env.set_state_to_reference(t)
                obs[i] = o
                pred[i][t], qpos[i][t] = env.xpos, env.body.data.qpos
    except PLAY_ERRORS:                # find the clip at fault, one by one
        for i in envs:
            try:
                out[i] = rollout_reference(controller, clips[i], design=designs[i], rfc=rfc,
                                           relative_positions=relative_positions, on_step=on_step)
            except PLAY_ERRORS as err:
                out[i] = err
        return out
    for i, env in envs.items():
        out[i] = _finished(env, pred[i], qpos[i], resets[i], residual[i], rewards[i], force[i])
    return out


def _finished(env: ImitationEnv, pred: np.ndarray, qpos: np.ndarray, resets: list[int],
              residual: np.ndarray, rewards: np.ndarray, force: np.ndarray) -> Rollout:
    return Rollout(pred=pred, ref=env.ref.xpos.copy(), qpos=qpos, ref_qpos=env.ref.qpos.copy(),
                   resets=resets, residual=residual, rewards=rewards, force=force,
                   threshold_m=env.config.fail_distance_m / env.body.length_scale,
                   length_scale=env.body.length_scale)


def rollout(controller: Controller, clip: Clip, *, design: Design | None = None,
            rfc: str | None = None, relative_positions: bool | None = None,
            on_step: Callable[[ImitationEnv], None] | None = None) -> Rollout:
    """Play ``clip`` on ``design`` (default: the base body) with ``controller``'s mean action;
    ``rfc`` overrides the residual-force mode only when the action layout allows (same size);
    ``relative_positions`` (default: the controller's setting) measures the position reward and
    the failure distance in base-body heights (``EnvConfig.relative_positions``); ``on_step``
    sees the environment after each control step (before a failure resets it), for diagnostics.
    (``rollouts`` of one clip; ``rollout_reference`` is the same played with ``env.step``.)"""
    r = rollouts(controller, [clip], design=design, rfc=rfc, relative_positions=relative_positions,
                 on_step=on_step)[0]
    if isinstance(r, Exception):
        raise r
    return r


def rollout_reference(controller: Controller, clip: Clip, *, design: Design | None = None,
                      rfc: str | None = None, relative_positions: bool | None = None,
                      on_step: Callable[[ImitationEnv], None] | None = None) -> Rollout:
    """``rollout`` the slow way, one ``ImitationEnv.step`` and one policy call per frame: the
    reference the lockstep ``rollouts`` are tested against."""
    env = rollout_env(controller, clip, design, rfc, relative_positions)
    obs, _ = env.reset(options={"start": 0})
    T = env.ref.n_frames
    pred = np.zeros((T, 24, 3))
    qpos = np.zeros((T, env.body.model.nq))
    pred[0], qpos[0] = env.xpos, env.body.data.qpos
    resets, residual, rewards, force = [], np.zeros(T - 1), np.zeros(T - 1), np.zeros(T - 1)
    for t in range(1, T):
        obs, rewards[t - 1], failed, _trunc, _info = env.step(acts_for(controller.act(obs), env))
        residual[t - 1] = float(np.abs(env.body.rfc.magnitudes).sum())
        force[t - 1] = env.body.rfc.force_bw
        if on_step is not None:
            on_step(env)
        if failed:
            resets.append(t)
            obs = env.set_state_to_reference(t)
        pred[t], qpos[t] = env.xpos, env.body.data.qpos
    return _finished(env, pred, qpos, resets, residual, rewards, force)


def evaluate_clip(controller: Controller, clip: Clip, *, design: Design | None = None,
                  rfc: str | None = None, relative_positions: bool | None = None) -> ClipResult:
    """One clip's metrics; a clip that cannot be run is a failed result naming the reason."""
    return evaluate_clips(controller, [clip], design=design, rfc=rfc,
                          relative_positions=relative_positions)[0]


def evaluate_clips(controller: Controller, clips: Sequence[Clip], *, design: Design | None = None,
                   rfc: str | None = None, relative_positions: bool | None = None) -> list[ClipResult]:
    """Each clip's metrics, the clips played in lockstep (``rollouts``); a clip that cannot be
    run is a failed result naming the reason."""
    out = []
    for clip, r in zip(clips, rollouts(controller, clips, design=design, rfc=rfc,
                                       relative_positions=relative_positions)):
        if isinstance(r, Exception):
            out.append(ClipResult(clip=clip.name, category=clip.category, frames=clip.n_frames,
                                  success=False, mpjpe=float("nan"), mpjpe_g=float("nan"),
                                  accel=float("nan"), resets=0, first_failure=0,
                                  residual_bw=float("nan"), error=str(r)))
            continue
        m = imitation_metrics(r.pred, r.ref, fell=bool(r.resets), threshold_m=r.threshold_m)
        out.append(ClipResult(clip=clip.name, category=clip.category, frames=clip.n_frames,
                              success=bool(m["success"]), mpjpe=m["mpjpe"], mpjpe_g=m["mpjpe_g"],
                              accel=m["accel"], resets=len(r.resets),
                              first_failure=r.resets[0] if r.resets else -1,
                              ret=float(r.rewards.sum()), success_max=bool(m["success_max"]),
                              **residual_figures(r)))
    return out


def residual_figures(r: Rollout) -> dict[str, float]:
    """A rollout's residual help: ``residual_bw`` (mean over control steps of the residual
    external force's magnitude), ``residual_action_bw`` (mean of the residual action's summed
    magnitudes) and ``residual_steps`` (fraction of steps with any residual force), body
    weights; 0 for a rollout of no steps."""
    if not r.residual.size:
        return {"residual_bw": 0.0, "residual_action_bw": 0.0, "residual_steps": 0.0}
    return {"residual_bw": float(r.force.mean()), "residual_action_bw": float(r.residual.mean()),
            "residual_steps": float((r.force > 0.0).mean())}


def _evaluate_many(controller_path: str, clips: list[Clip], design: Design | None,
                   rfc: str | None, relative_positions: bool | None = None) -> list[ClipResult]:
    import torch
    torch.set_num_threads(1)
    controller = Controller.load(controller_path)
    return evaluate_clips(controller, clips, design=design, rfc=rfc, relative_positions=relative_positions)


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
    """Aggregate success rate (mean-distance rule; ``success_rate_max``: UHC's largest-distance
    rule) and mean metrics (mm; residual figures in body weights, ``residual_figures``) over
    clips that ran, per category the success rate and ``residual_bw``, plus per clip rows."""
    ran = [r for r in results if not r.error]
    mean = lambda k, rows=ran: float(np.mean([getattr(r, k) for r in rows])) if rows else float("nan")
    categories: dict[str, list[ClipResult]] = {}
    for r in results:
        categories.setdefault(r.category, []).append(r)
    return {"clips": len(results), "success_rate": success_rate(r.success for r in results),
            "success_rate_max": success_rate(r.success_max for r in results),
            "mpjpe": mean("mpjpe"), "mpjpe_g": mean("mpjpe_g"), "accel": mean("accel"),
            "residual_bw": mean("residual_bw"), "residual_action_bw": mean("residual_action_bw"),
            "residual_steps": mean("residual_steps"), "errors": len(results) - len(ran),
            "per_category": {
                cat: {"clips": len(rows), "success_rate": success_rate(r.success for r in rows),
                      "residual_bw": mean("residual_bw", [r for r in rows if not r.error])}
                for cat, rows in sorted(categories.items())},
            "per_clip": [r.row() for r in results]}
