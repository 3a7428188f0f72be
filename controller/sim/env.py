"""The imitation environment (Gymnasium API): a ``bodies`` humanoid tracks a reference clip.

30 Hz control; ``substeps`` physics steps per control step (default 6, dt = 1/180 s). Each
control step the action, clipped to [-1, 1], sets

  [0:69)     PD targets as residuals on the reference pose's hinge angles (rad)
  [69:92)    meta-PD kp scales - 1 per actuated joint (scale = 1 + a, see ``pd.META_PD_RANGE``)
  [92:115)   meta-PD kd scales - 1
  [115:...)  residual forces of the RFC mode (``controller.sim.rfc``)

and the servos (``controller.sim.pd``: stable PD, implicit in MuJoCo) drive the body. Episodes
start on the reference (reference state initialisation, at a random frame when training, or
with ``takeoff_start`` shortly before one of the clip's take-offs: ``phases.py``) and
end when the mean joint distance to the reference passes ``fail_distance_m`` (terminated,
``info["failed"]``), when the simulation diverges (terminated, ``info["diverged"]``), or at the
end of the window (truncated).
"""
from __future__ import annotations

import copy
import functools
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import gymnasium as gym
import mujoco
import numpy as np

from bodies import Humanoid, build_humanoid
from bodies.design import Design
from controller.sim.assist import guide_wrench
from controller.motion.clip import CONTROL_FPS, Clip
from controller.sim.features import N_HINGES, OBS_DIM, observation
from controller.sim.metrics import FAIL_DISTANCE_M
from controller.sim.per_clip import PerClip
from controller.sim.phases import takeoff_start
from controller.sim.pd import ACTUATED, PDServos
from controller.sim.reference import Reference, fitted_root, heading_frames, make_reference
from controller.sim.rewards import RewardWeights, get_reward
from controller.sim.rfc import ResidualForces, check_mode, rfc_action_dim

N_JOINTS_PD = len(ACTUATED)
_DIVERGED = np.array([mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                      mujoco.mjtWarning.mjWARN_BADQPOS], dtype=int)
"""MuJoCo resets the data itself when these fire, so finite numbers do not prove stability."""
BASE_ACTION_DIM = N_HINGES + 2 * N_JOINTS_PD


def action_dim(rfc: str) -> int:
    return BASE_ACTION_DIM + rfc_action_dim(rfc)


def joint_distance(dx: np.ndarray) -> np.ndarray:
    """The distance (m) that ends an episode, from joint offsets (..., 24, 3) to the
    reference: their norms' mean over the joints."""
    joint = np.sqrt((dx * dx).sum(axis=-1))
    return joint.mean(axis=-1)


@dataclass
class EnvConfig:
    rfc: str = "foot"                    # residual forces: none, root, foot, all, relay
    substeps: int = 6                    # physics steps per 30 Hz control step
    window: int = 300                    # most frames per episode
    random_start: bool = True            # reference state initialisation at a random frame
    fail_distance_m: float = FAIL_DISTANCE_M  # mean joint distance that ends an episode
    reward: str = "imitation"            # a name in controller.sim.rewards.REWARDS
    weights: RewardWeights = field(default_factory=RewardWeights)
    body_cache: int = 8                  # compiled bodies kept per environment
    velocity_feedforward: bool = False   # servos damp towards the reference's joint velocity
    relative_positions: bool = False     # position errors in base-body heights (see _Body)
    takeoff_start: float = 0.0           # with random_start: episodes started before a take-off
    takeoff_lead: int = 15               # ... at most this many frames before it (phases.py)

    def __post_init__(self) -> None:
        check_mode(self.rfc)
        if self.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {self.substeps}")
        if self.window < 2:
            raise ValueError(f"window must be >= 2 frames, got {self.window}")
        if not 0.0 <= self.takeoff_start <= 1.0:
            raise ValueError(f"takeoff_start must be a probability in [0, 1], got {self.takeoff_start}")
        if self.takeoff_lead < 0:
            raise ValueError(f"takeoff_lead must be >= 0 frames, got {self.takeoff_lead}")


class BodyCache:
    """Compiled humanoids by design, the ``size`` most recently used (building one costs far
    more than copying its model; environments share a cache and each copies the model it steps)."""

    def __init__(self, size: int = 16) -> None:
        self.size = size
        self._bodies: OrderedDict[Design, Humanoid] = OrderedDict()

    def get(self, design: Design) -> Humanoid:
        if design in self._bodies:
            self._bodies.move_to_end(design)
        else:
            self._bodies[design] = build_humanoid(design)
            while len(self._bodies) > self.size:
                self._bodies.popitem(last=False)
        return self._bodies[design]


_ROOTS = PerClip(maxsize=4096)
"""Fitted root paths by (clip object, design), for every environment of the process."""

SHARED_BODIES = BodyCache()
"""The process's body cache, used by environments not given their own."""


@functools.cache
def base_height() -> float:
    """The base design's standing height, m (built once per process)."""
    return SHARED_BODIES.get(Design.default()).height_m


class _Body:
    """A design's humanoid with its own model copy, servos, residual forces and data."""

    def __init__(self, humanoid: Humanoid, config: EnvConfig) -> None:
        self.humanoid = humanoid
        m = copy.copy(humanoid.model)
        m.opt.timestep = 1.0 / (CONTROL_FPS * config.substeps)
        self.model = m
        self.data = mujoco.MjData(m)
        self.pd = PDServos(m)
        self.rfc = ResidualForces(m, config.rfc)
        self.body_ids = humanoid.body_ids
        self.segment_mass = m.body_mass[self.body_ids].copy()
        self.design_vec = humanoid.design.normalized()
        self.length_scale = base_height() / humanoid.height_m if config.relative_positions else 1.0
        """Factor on position errors (the reward's position term and the failure distance):
        1, or with ``relative_positions`` the base body's height over this one's, so that a
        0.9 m body is held to the same error per body height as the 1.84 m base body (in metres
        its references are half as far apart, and a search would favour small bodies)."""


DesignSampler = Callable[[np.random.Generator], Design]
ClipSampler = Callable[[np.random.Generator], int]


class ImitationEnv(gym.Env):
    """Track clips with a humanoid. ``reset(options=...)`` takes ``clip`` (name or index),
    ``start`` (frame), ``design`` (a Design); otherwise they come from ``clip_sampler``
    (default uniform), a random start frame (if ``random_start``) and ``design_sampler``
    (default: the fixed ``design``)."""

    metadata = {"render_modes": []}

    def __init__(self, clips: Sequence[Clip], *, design: Design | None = None,
                 config: EnvConfig | None = None, design_sampler: DesignSampler | None = None,
                 clip_sampler: ClipSampler | None = None, bodies: BodyCache | None = None) -> None:
        if not clips:
            raise ValueError("ImitationEnv needs at least one clip")
        short = [c.name for c in clips if c.n_frames < 2]
        if short:
            raise ValueError(f"clips need >= 2 frames; too short: {short}")
        self.config = config or EnvConfig()
        self.clips = list(clips)
        self.clip_index = {c.name: i for i, c in enumerate(self.clips)}
        self.design = design or Design.default()
        self.design_sampler = design_sampler
        self.clip_sampler = clip_sampler
        self.body_cache = bodies or SHARED_BODIES
        self.reward_fn = get_reward(self.config.reward)
        self.action_dim = action_dim(self.config.rfc)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.action_dim,), np.float64)
        self._bodies: OrderedDict[Design, _Body] = OrderedDict()
        self.assist = 0.0
        """Strength in [0, 1] of the training guide forces (``controller.sim.assist``); 0 = none."""
        self.body: _Body | None = None
        self.ref: Reference | None = None
        self.t = 0
        self.start = 0
        self.end = 0

    # ---- bodies and references ----------------------------------------------------------
    def _body_for(self, design: Design) -> _Body:
        if design in self._bodies:
            self._bodies.move_to_end(design)
            return self._bodies[design]
        body = _Body(self.body_cache.get(design), self.config)
        self._bodies[design] = body
        while len(self._bodies) > self.config.body_cache:
            self._bodies.popitem(last=False)
        return body

    def _root_path(self, clip: int, design: Design) -> np.ndarray:
        """The whole clip's fitted root path on the design's body (cached for the process, as
        environments share clips and designs: grounding looks at every frame)."""
        c = self.clips[clip]
        return _ROOTS.get(c, design, lambda: fitted_root(c, self._bodies[design].humanoid))

    # ---- Gymnasium API --------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        if "design" in options:
            design = options["design"]
        elif self.design_sampler is not None:
            design = self.design_sampler(rng)
        else:
            design = self.design
        clip = options.get("clip")
        if clip is None:
            clip = self.clip_sampler(rng) if self.clip_sampler else int(rng.integers(len(self.clips)))
        elif isinstance(clip, str):
            if clip not in self.clip_index:
                raise ValueError(f"no clip named {clip!r} in this environment")
            clip = self.clip_index[clip]
        clip = int(clip)
        self.body = self._body_for(design)
        T = self.clips[clip].n_frames
        if "start" in options:
            start = int(options["start"])
            if not 0 <= start < T - 1:
                raise ValueError(f"start frame must be in [0, {T - 2}] for "
                                 f"{self.clips[clip].name!r}, got {start}")
        elif self.config.random_start:
            start = None
            if self.config.takeoff_start > 0.0 and rng.random() < self.config.takeoff_start:
                start = takeoff_start(self.clips[clip], rng, lead=self.config.takeoff_lead)
            if start is None:                  # uniform, as always when takeoff_start is 0
                start = int(rng.integers(T - 1))
        else:
            start = 0
        stop = min(T, start + self.config.window)
        self.ref = make_reference(self.clips[clip], self.body.humanoid, start=start, stop=stop,
                                  root_pos=self._root_path(clip, design))
        self.clip_id = clip
        self.start = start
        self.end = self.ref.n_frames - 1
        return self.set_state_to_reference(0), self._info()

    def set_state_to_reference(self, frame: int) -> np.ndarray:
        """Put the body on the reference at ``frame`` (positions and velocities); returns the
        observation there."""
        b, ref = self.body, self.ref
        d = b.data
        mujoco.mj_resetData(b.model, d)
        d.qpos[:] = ref.qpos[frame]
        d.qvel[:] = ref.qvel[frame]
        mujoco.mj_forward(b.model, d)     # contacts too: foot forces are gated by them
        self.t = frame
        self._prev_xpos = ref.xpos[frame] - ref.xvel[frame] / CONTROL_FPS
        self._read_state()
        return self._obs()

    def _read_state(self) -> None:
        b = self.body
        d = b.data
        ids = b.body_ids
        self.xpos = d.xpos[ids]
        self.xmat = d.xmat[ids].reshape(-1, 3, 3)
        self.xvel = (self.xpos - self._prev_xpos) * CONTROL_FPS
        self._prev_xpos = self.xpos.copy()
        self.heading = heading_frames(self.xmat[0])
        self.hinges = d.qpos[b.pd.qpos_adr]
        self.hinge_vel = d.qvel[b.pd.dof_adr]

    def _obs(self) -> np.ndarray:
        ref, t, b = self.ref, min(self.t + 1, self.ref.n_frames - 1), self.body
        return observation(heading=self.heading, xpos=self.xpos, xmat=self.xmat, xvel=self.xvel,
                           root_ang_vel=b.data.qvel[3:6], hinges=self.hinges,
                           hinge_vel=self.hinge_vel, ref_xpos=ref.xpos[t], ref_xmat=ref.xmat[t],
                           ref_xvel=ref.xvel[t], ref_hinges=ref.qpos[t, b.pd.qpos_adr],
                           design=b.design_vec)

    def _info(self, **extra) -> dict[str, Any]:
        """``frame`` counts in the whole clip (the reference holds only the episode's window)."""
        return {"clip": self.ref.name, "frame": self.start + self.t,
                "design": self.body.humanoid.design, **extra}

    def step(self, action: np.ndarray):
        residual = self.physics_step(action)
        if residual is None:
            return self.diverged_result()
        mujoco.mj_kinematics(self.body.model, self.body.data)
        self._read_state()
        ref, t, k = self.ref, self.t, self.body.length_scale
        reward, terms = self.reward_fn(xmat=self.xmat, xmat_ref=ref.xmat[t], qvel=self.body.data.qvel,
                                       qvel_ref=ref.qvel[t], xpos=k * self.xpos, xpos_ref=k * ref.xpos[t],
                                       residual=residual, weights=self.config.weights)
        dx = self.xpos - ref.xpos[t]
        distance = k * float(joint_distance(dx))
        return self._outcome(float(reward), {k: float(v) for k, v in terms.items()}, distance,
                             self._obs())

    def physics_step(self, action: np.ndarray, *, servos_set: bool = False,
                     residuals_set: bool = False) -> np.ndarray | None:
        """Apply ``action`` and advance one control step; the residual force magnitudes
        (body weights), or ``None`` when the simulation diverged. (``step`` is this plus the
        features and reward; ``controller.sim.vec_env`` does those for many environments at once,
        and the servos' gains and targets and the foot or relay forces too: ``servos_set`` and
        ``residuals_set`` say they are already in ``body.pd``/``data.ctrl`` and ``body.rfc``.)"""
        if self.ref is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.action_dim,):
            raise ValueError(f"action must have shape ({self.action_dim},) for rfc "
                             f"{self.config.rfc!r}, got {a.shape}")
        a = np.minimum(np.maximum(a, -1.0), 1.0)
        b, ref = self.body, self.ref
        m, d = b.model, b.data
        target = self.t + 1
        h = N_HINGES
        if not servos_set:
            b.pd.set_gains_from_action(a[h:BASE_ACTION_DIM])
            d.ctrl[:] = b.pd.targets(ref.qpos[target, b.pd.qpos_adr] + a[:h],
                                     ref.qvel[target, b.pd.dof_adr] if self.config.velocity_feedforward
                                     else None)
        if self.assist > 0.0:
            b.rfc.base[b.body_ids] = guide_wrench(
                strength=self.assist, mass=b.segment_mass, xpos=self.xpos, xvel=self.xvel,
                xpos_target=ref.xpos[target], xvel_target=ref.xvel[target],
                xipos=d.xipos[b.body_ids], gravity=m.opt.gravity)
        elif b.rfc.base.any():
            b.rfc.base[:] = 0.0
        if not residuals_set:
            b.rfc.set_action(a[BASE_ACTION_DIM:], d, self.heading)
        residual = b.rfc.magnitudes
        b.rfc.step(d, self.config.substeps)     # foot and relay forces: gated at every substep
        self.t = target
        if d.warning.number[_DIVERGED].any():   # NaN/huge qpos, qvel or qacc: MuJoCo reset it
            return None
        return residual

    def diverged_result(self):
        """The step result of a diverged simulation: terminated, zero reward."""
        return (np.zeros(OBS_DIM), 0.0, True, False,
                self._info(failed=True, diverged=True, reward_terms={}))

    def _outcome(self, reward: float, terms: dict, distance: float, obs: np.ndarray):
        failed = distance > self.config.fail_distance_m
        truncated = (not failed) and self.t >= self.end
        info = self._info(failed=failed, diverged=False, reward_terms=terms, distance_m=distance)
        return obs, reward, failed, truncated, info
