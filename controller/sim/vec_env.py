"""Many imitation environments stepped together: the servos' meta-PD gains and targets and
the foot (or relay) residual forces of all of them in one batch, physics one by one (each body
is its own MuJoCo model), then features, rewards and termination for all of them in one batch
of numpy operations, which costs a fraction of doing it per environment (numpy's per-call
cost, not the arithmetic, dominates on arrays of a few dozen numbers). ``ImitationEnv.step``
is the reference this is tested against (same observations, rewards and flags).
"""
from __future__ import annotations

from typing import Sequence

import mujoco
import numpy as np

from controller.motion.clip import CONTROL_FPS
from controller.sim.env import BASE_ACTION_DIM, N_HINGES, ImitationEnv, joint_distance
from controller.sim.features import observation
from controller.sim.pd import set_gains_from_actions
from controller.sim.reference import heading_frames
from controller.sim.rfc import foot_wrenches, relay_wrenches


def _set_servos(envs: Sequence[ImitationEnv], actions: np.ndarray) -> None:
    """Meta-PD gains and servo targets (``ImitationEnv.physics_step``'s) of every environment
    from the first ``BASE_ACTION_DIM`` numbers of their actions, in one batch."""
    a = np.minimum(np.maximum(actions, -1.0), 1.0)
    kv_over_kp = set_gains_from_actions([e.body.pd for e in envs], a[:, N_HINGES:])
    q = np.stack([e.ref.qpos[e.t + 1, e.body.pd.qpos_adr] for e in envs]) + a[:, :N_HINGES]
    feedforward = [e.config.velocity_feedforward for e in envs]
    if any(feedforward):
        qd = np.stack([e.ref.qvel[e.t + 1, e.body.pd.dof_adr] for e in envs])
        q += np.where(np.array(feedforward)[:, None], kv_over_kp * qd, 0.0)
    for e, qe in zip(envs, q):
        e.body.data.ctrl[:] = qe


def step_all(envs: Sequence[ImitationEnv], actions: np.ndarray) -> list[tuple]:
    """``env.step(action)`` for every environment (all of one RFC mode and reward); returns
    their (obs, reward, terminated, truncated, info) in order."""
    if len(envs) != len(actions):
        raise ValueError(f"{len(envs)} environments but {len(actions)} actions")
    actions = np.asarray(actions, dtype=np.float64)
    ready = [i for i, env in enumerate(envs) if env.body is not None and env.ref is not None]
    foot = [i for i in ready if envs[i].body.rfc.mode == "foot"]
    relay = [i for i in ready if envs[i].body.rfc.mode == "relay"]
    batched = set()
    servos = ready if actions.ndim == 2 and ready and actions.shape[1] == envs[ready[0]].action_dim else []
    if servos:
        _set_servos([envs[i] for i in servos], actions[servos, :BASE_ACTION_DIM])
    if actions.ndim == 2:
        if foot and actions.shape[1] == envs[foot[0]].action_dim:
            rfcs = [envs[i].body.rfc for i in foot]
            a = np.minimum(np.maximum(actions[foot, BASE_ACTION_DIM:], -1.0), 1.0)
            wrench, magnitude = foot_wrenches(rfcs, a, [envs[i].body.data for i in foot])
            for rfc, w, mag in zip(rfcs, wrench, magnitude):
                rfc.set_foot_wrench(w, mag)
            batched.update(foot)
        if relay and actions.shape[1] == envs[relay[0]].action_dim:
            a = np.minimum(np.maximum(actions[relay, BASE_ACTION_DIM:], -1.0), 1.0)
            relay_wrenches([envs[i].body.rfc for i in relay], a, [envs[i].body.data for i in relay],
                           np.stack([envs[i].heading for i in relay]))
            batched.update(relay)
    servos = set(servos)
    residuals = [env.physics_step(a, servos_set=i in servos, residuals_set=i in batched)
                 for i, (env, a) in enumerate(zip(envs, actions))]
    out: list = [None] * len(envs)
    live = []
    for i, (env, r) in enumerate(zip(envs, residuals)):
        if r is None:
            out[i] = env.diverged_result()
        else:
            mujoco.mj_kinematics(env.body.model, env.body.data)
            live.append(i)
    if not live:
        return out
    E = [envs[i] for i in live]
    D = [e.body.data for e in E]
    X = np.stack([d.xpos[e.body.body_ids] for d, e in zip(D, E)])
    R = np.stack([d.xmat[e.body.body_ids] for d, e in zip(D, E)]).reshape(len(E), -1, 3, 3)
    V = (X - np.stack([e._prev_xpos for e in E])) * CONTROL_FPS
    qvel = np.stack([d.qvel for d in D])
    hinges = np.stack([d.qpos[e.body.pd.qpos_adr] for d, e in zip(D, E)])
    hinge_vel = np.stack([d.qvel[e.body.pd.dof_adr] for d, e in zip(D, E)])
    H = heading_frames(R[:, 0])
    t = [e.t for e in E]
    nxt = [min(e.t + 1, e.ref.n_frames - 1) for e in E]
    ref_x = np.stack([e.ref.xpos[k] for e, k in zip(E, t)])
    scale = np.array([e.body.length_scale for e in E])[:, None, None]
    reward, terms = E[0].reward_fn(
        xmat=R, xmat_ref=np.stack([e.ref.xmat[k] for e, k in zip(E, t)]), qvel=qvel,
        qvel_ref=np.stack([e.ref.qvel[k] for e, k in zip(E, t)]), xpos=scale * X,
        xpos_ref=scale * ref_x, residual=np.stack([residuals[i] for i in live]),
        weights=E[0].config.weights)
    dx = X - ref_x
    distance = scale[:, 0, 0] * joint_distance(dx)
    obs = observation(
        heading=H, xpos=X, xmat=R, xvel=V, root_ang_vel=qvel[:, 3:6], hinges=hinges,
        hinge_vel=hinge_vel, ref_xpos=np.stack([e.ref.xpos[k] for e, k in zip(E, nxt)]),
        ref_xmat=np.stack([e.ref.xmat[k] for e, k in zip(E, nxt)]),
        ref_xvel=np.stack([e.ref.xvel[k] for e, k in zip(E, nxt)]),
        ref_hinges=np.stack([e.ref.qpos[k, e.body.pd.qpos_adr] for e, k in zip(E, nxt)]),
        design=np.stack([e.body.design_vec for e in E]))
    for k, (i, e) in enumerate(zip(live, E)):
        e.xpos, e.xmat, e.xvel, e.heading = X[k], R[k], V[k], H[k]
        e.hinges, e.hinge_vel = hinges[k], hinge_vel[k]
        e._prev_xpos = X[k].copy()
        out[i] = e._outcome(float(reward[k]), {n: float(v[k]) for n, v in terms.items()},
                            float(distance[k]), obs[k])
    return out
