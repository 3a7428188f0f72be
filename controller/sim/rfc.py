"""Residual force control (RFC): external forces the policy may add to help the body, by mode.

- ``none``: no residual forces.
- ``root``: one wrench on the pelvis (force and torque, 6 numbers, heading frame).
- ``foot`` (the paper's): 5 forces on each foot geom (L/R ankle and toe), each = a contact
  point in the geom's frame (3, scaled to the geom's bounding box), a direction in the geom's
  frame (3, normalised) and a magnitude (1, body weights, negative = 0); applied only while
  that geom touches the ground, which is checked at every physics substep.
- ``relay``: RFC-Root's 6 numbers (a wrench on the pelvis, heading frame, body weights;
  torque x 1 m), relayed through the feet so that the only external forces are on foot
  geoms that touch the ground, as in RFC-Foot: each substep the wrench is split evenly
  over the feet on the floor (within a foot through its ankle geom when that touches, else
  its toe: ``relay_shares``), moved to their bodies (same force, the torque plus the lever
  between the pelvis's COM and the geom body's), and the motors of the chain from each of
  those bodies up to the pelvis get the torques ``-J^T w`` that pass it on (``J`` the geom
  body's COM Jacobian over the chain's joints, ``w`` its share). External wrench at the foot
  plus those torques is, as generalised forces, the pelvis wrench exactly, so with a foot on
  the ground the body moves as under RFC-Root while the torques stay within the motors'
  limits (they go through the servos' clamp); with no foot on the ground there is no
  residual force at all. The residual term penalises the 6 numbers, as RFC-Root's.
- ``all``: a wrench on every one of the 24 bodies (the paper's oracle, RFC-All), each scaled
  by its segment's weight (``ALL_FORCE_SCALE`` times m_i*g, torque arm ``ALL_TORQUE_ARM_M``):
  a hand must not get the pelvis's force.

Root and foot magnitudes are in units of the body's weight M*g (root torque: M*g times one
metre), so one action means the same help on a light body and a heavy one; the reward's
residual term ``exp(-||e||^2)`` takes every magnitude in body weights.
"""
from __future__ import annotations

import mujoco
import numpy as np

from bodies.skeleton import FOOT_CONTACT_GEOMS, JOINTS
from controller.motion.vecmath import cross

RFC_MODES = ("none", "root", "foot", "all", "relay")
GATED_MODES = ("foot", "relay")
"""Modes whose forces are gated by each substep's foot contacts."""
FOOT_GEOMS = FOOT_CONTACT_GEOMS
FORCES_PER_GEOM = 5
FOOT_FORCE_DIM = 7
ALL_FORCE_SCALE = 3.0
ALL_TORQUE_ARM_M = 0.3


FOOT_DIM = len(FOOT_GEOMS) * FORCES_PER_GEOM * FOOT_FORCE_DIM


def rfc_blocks(mode: str) -> list[tuple[str, int]]:
    """The RFC part of a mode's action, in order, as named blocks of numbers: a head can carry
    a block over between modes that share it (``controller.policy.swap_rfc_head``)."""
    check_mode(mode)
    return {"none": [], "root": [("root", 6)], "relay": [("root", 6)],
            "foot": [("foot", FOOT_DIM)],
            "all": [("all", 6 * len(JOINTS))]}[mode]


def rfc_action_dim(mode: str) -> int:
    """Action numbers the RFC mode adds."""
    return sum(n for _, n in rfc_blocks(mode))


def check_mode(mode: str) -> None:
    if mode not in RFC_MODES:
        raise ValueError(f"rfc mode must be one of {RFC_MODES}, got {mode!r}")


def foot_wrenches(rfcs: "list[ResidualForces]", actions: np.ndarray,
                  datas: list[mujoco.MjData]) -> tuple[np.ndarray, np.ndarray]:
    """The foot-mode forces of several environments at once (numpy's per-call cost, not
    the arithmetic, dominates on 140 numbers): ``actions`` (E, 140) in [-1, 1] -> per body
    the (E, 4, 6) world wrench on each foot geom's body at its COM and the (E, 20) force
    magnitudes (body weights). Each force's point, direction and magnitude are as in the
    module docstring; points and directions are placed with the geoms' current poses (a foot
    in contact hardly moves within one 1/30 s step)."""
    E = len(rfcs)
    f = np.asarray(actions, dtype=np.float64).reshape(E, len(FOOT_GEOMS), FORCES_PER_GEOM, FOOT_FORCE_DIM)
    magnitude = np.maximum(f[..., 6], 0.0)
    wrench = np.zeros((E, len(FOOT_GEOMS), 6))
    if not magnitude.any():
        return wrench, magnitude.reshape(E, -1)
    if E == 1:              # one environment (ImitationEnv.step): no stacking of lists
        r, dt = rfcs[0], datas[0]
        center, half = r.aabb_center[None, :, None], r.aabb_half[None, :, None]
        weight = r.weight_n
        R = dt.geom_xmat[r.foot_geoms].reshape(1, -1, 3, 3)
        offset = (dt.geom_xpos[r.foot_geoms] - dt.xipos[r.foot_bodies])[None]
    else:
        center = np.stack([r.aabb_center for r in rfcs])[:, :, None]
        half = np.stack([r.aabb_half for r in rfcs])[:, :, None]
        weight = np.array([r.weight_n for r in rfcs])[:, None, None]
        R = np.stack([dt.geom_xmat[r.foot_geoms] for r, dt in zip(rfcs, datas)]).reshape(E, -1, 3, 3)
        offset = np.stack([dt.geom_xpos[r.foot_geoms] - dt.xipos[r.foot_bodies]
                           for r, dt in zip(rfcs, datas)])
    point = center + f[..., :3] * half                  # geom frames, a in [-1, 1] of the box
    d = f[..., 3:6]
    scale = magnitude * weight / np.sqrt(np.maximum((d * d).sum(axis=-1), 1e-12))
    force = d * scale[..., None]                        # (E, 4, 5, 3) N, geom frames
    # sum in each geom's frame, then rotate once: R p x R f = R (p x f)
    local = np.empty((E, len(FOOT_GEOMS), 3, 2))
    local[..., 0] = force.sum(axis=2)
    local[..., 1] = cross(point, force).sum(axis=2)
    world = R @ local
    wrench[..., :3] = world[..., 0]
    wrench[..., 3:] = world[..., 1] + cross(offset, world[..., 0])
    return wrench, magnitude.reshape(E, -1)


def relay_shares(touching: tuple[bool, ...]) -> np.ndarray:
    """``relay``: the part of the wrench each foot geom (FOOT_GEOMS order: L ankle, L toe, R
    ankle, R toe) passes on, given which touch: even over the feet on the floor, and within a
    foot through its ankle geom when that touches, so that the toe's motor (the weakest of the
    leg, 60 N*m on the base body against the ankle's 200) carries it only when the toe alone
    is down. Zeros when no foot touches."""
    return _RELAY_SHARES[touching]


def _relay_share_table() -> dict[tuple[bool, ...], np.ndarray]:
    table = {}
    for bits in range(16):
        on = tuple(bool(bits >> k & 1) for k in range(4))
        use = np.zeros(4)
        for ankle, toe in ((0, 1), (2, 3)):
            if on[ankle]:
                use[ankle] = 1.0
            elif on[toe]:
                use[toe] = 1.0
        table[on] = use / use.sum() if use.any() else use
    return table


_RELAY_SHARES = _relay_share_table()


def relay_wrenches(rfcs: "list[ResidualForces]", actions: np.ndarray,
                   datas: list[mujoco.MjData], headings: np.ndarray) -> None:
    """``relay`` for several environments at once (numpy's per-call cost dominates on a few
    dozen numbers): ``actions`` (E, 6) pelvis wrenches (heading frames ``headings`` (E, 3, 3),
    body weights; torque x 1 m) become each environment's wrench on every foot geom's body
    (world frame, at the body's COM: the force, and the torque plus the lever between the
    pelvis's COM and that body's) and the motor torques ``-J^T w`` (N*m) that pass it up the
    chain. The Jacobians come from each ``data``'s last dynamics pass (at most one 1/180 s
    substep old, as the foot forces' placement); the step keeps them, as a foot in contact
    hardly moves. Bodies share the skeleton, so one einsum serves them all."""
    E = len(rfcs)
    r0 = rfcs[0]
    # one code path for any E, so that a body's numbers do not depend on the batch it is in
    ft = (headings[:, None] @ actions[:, :6].reshape(E, 2, 3, 1))[..., 0]    # (E, 2, 3) world
    ft *= np.array([r.weight_n for r in rfcs])[:, None, None]
    lever = np.stack([d.xipos[r.body_ids[0]] - d.xipos[r.foot_bodies] for r, d in zip(rfcs, datas)])
    w = np.empty((E, len(FOOT_GEOMS), 6))
    w[..., :3] = ft[:, None, 0]
    w[..., 3:] = ft[:, None, 1] + cross(lever, ft[:, None, 0])
    jac = np.empty((E, len(FOOT_GEOMS), 6, r0.model.nv))
    for e, (r, d) in enumerate(zip(rfcs, datas)):
        m = r.model
        for k, b in enumerate(r._foot_body_list):
            mujoco.mj_jacBodyCom(m, d, jac[e, k, :3], jac[e, k, 3:], b)
    # -J^T w on the chain's joints (J is zero off the chain)
    tau = (w[:, :, None, :] @ jac)[:, :, 0, r0._act_dof]
    np.negative(tau, out=tau)
    for e, r in enumerate(rfcs):
        r._relay_wrench[:] = w[e]
        r._relay_torque[:] = tau[e]
        r.magnitudes = actions[e, :6].copy()
        r._last_touching = None


class ResidualForces:
    """Turns the RFC part of an action into ``xfrc_applied`` on one model's data."""

    def __init__(self, model: mujoco.MjModel, mode: str) -> None:
        check_mode(mode)
        self.model, self.mode = model, mode
        self.weight_n = float(model.body_mass.sum() * -model.opt.gravity[2])
        self.body_ids = np.array([model.body(n).id for n in JOINTS])
        self.floor = model.geom("floor").id
        self.foot_geoms = np.array([model.geom(n).id for n in FOOT_GEOMS])
        self.foot_bodies = model.geom_bodyid[self.foot_geoms]
        aabb = model.geom_aabb[self.foot_geoms]          # (4, 6): center, half sizes, geom frame
        self.aabb_center, self.aabb_half = aabb[:, :3], aabb[:, 3:]
        self.dim = rfc_action_dim(mode)
        self._sensor_adr = self._contact_sensors(model)
        self._last_touching: tuple[bool, ...] | None = None
        self._foot_wrench = np.zeros((len(self.foot_geoms), 6))
        self._wrench = np.zeros((model.nbody, 6))
        self.base = np.zeros((model.nbody, 6))
        """Wrenches (world frame, at each body's COM) added under the residual forces every
        substep: the environment's training assist (``controller.sim.assist``); zero otherwise."""
        if mode == "relay":
            self._act_dof = model.jnt_dofadr[model.actuator_trnid[:, 0]]
            self._gear = model.actuator_gear[:, 0]
            self._ctrl_base = np.zeros(model.nu)      # this step's servo targets
            self._relay_wrench = np.zeros((len(self.foot_geoms), 6))   # world, at the bodies' COMs
            self._relay_torque = np.zeros((len(self.foot_geoms), model.nu))  # N*m per motor
            self._relay_ctrl = np.zeros((len(self.foot_geoms), model.nu))  # ... their offsets (rad)
        self._foot_body_list = self.foot_bodies.tolist()
        self._gainprm = model.actuator_gainprm
        self._bound: mujoco.MjData | None = None     # the data whose array views are kept
        self._sensors = self._xfrc = self._ctrl = None
        if mode == "all":
            seg = model.body_mass[self.body_ids] / model.body_mass.sum()
            self._scale = ALL_FORCE_SCALE * seg[:, None] * np.array([1.0, 1.0, 1.0] + [ALL_TORQUE_ARM_M] * 3)
        else:
            self._scale = np.ones((1, 6))
        self.magnitudes = np.zeros(0)
        self.force_bw = 0.0
        """The last control step's residual external force: the magnitude of the net force the
        residual forces added (the assist in ``base`` aside), body weights, averaged over the
        step's substeps (gated modes: 0 in a substep with no foot on the floor)."""
        self._net_force_n = 0.0       # the current substep's |net residual force|, N

    def set_action(self, action: np.ndarray, data: mujoco.MjData, heading: np.ndarray) -> np.ndarray:
        """Take the RFC part of an action (``dim`` numbers in [-1, 1], as the environment
        clips them) for this control step; ``heading``
        (3, 3) is the character's heading frame (root and all-body wrenches are given in it).
        Foot forces are placed in the world from the geoms' poses at the start of the step
        (a foot in contact hardly moves within one 1/30 s step). Returns the magnitudes (body
        weights) the reward's residual term penalises."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.dim,):
            raise ValueError(f"rfc {self.mode!r} expects {self.dim} action numbers, got {a.shape}")
        if self.mode == "none":
            self.magnitudes = np.zeros(0)
            self._wrench[:] = self.base
        elif self.mode in ("root", "all"):
            w = a.reshape(-1, 6) * self._scale          # body weights (torques: x 1 m)
            ids = self.body_ids[:1] if self.mode == "root" else self.body_ids
            self._wrench[:] = self.base
            self._wrench[ids, :3] += (w[:, :3] @ heading.T) * self.weight_n
            self._wrench[ids, 3:] += (w[:, 3:] @ heading.T) * self.weight_n
            self.magnitudes = w.ravel()
        elif self.mode == "relay":
            self.set_relay(a, data, heading)
        else:
            w, mag = foot_wrenches([self], a[None], [data])
            self.set_foot_wrench(w[0], mag[0])
        return self.magnitudes

    def set_relay(self, action: np.ndarray, data: mujoco.MjData, heading: np.ndarray) -> None:
        """``relay``: the pelvis wrench of ``action`` (6 numbers, heading frame, body weights;
        torque x 1 m) as a wrench on each foot geom's body and the motor torques that pass it
        up the leg, for whichever geoms will touch (``apply`` splits it): ``relay_wrenches``
        for one environment."""
        relay_wrenches([self], np.asarray(action, dtype=np.float64)[None], [data], heading[None])

    def set_foot_wrench(self, wrench: np.ndarray, magnitudes: np.ndarray) -> None:
        """Take this step's foot wrenches ((4, 6) world frame at the foot bodies' COMs, from
        ``foot_wrenches``) and their force magnitudes (20,), body weights."""
        self._foot_wrench[:] = wrench
        self.magnitudes = magnitudes
        self._last_touching = None          # new forces: write them at the next substep

    def apply(self, data: mujoco.MjData) -> None:
        """Write this substep's ``xfrc_applied`` (and, ``relay``, the servo targets). Foot
        forces are gated by ``data``'s contacts, i.e. those MuJoCo found at the start of the
        previous substep (``mj_step`` keeps them): one substep (1/180 s) late, which spares
        splitting every step into ``mj_step1`` and ``mj_step2``; they are rewritten only when
        those contacts change."""
        if self.mode not in GATED_MODES:
            data.xfrc_applied[:] = self._wrench
            return
        if data is not self._bound:           # views of data's arrays, taken once per data
            self._bind(data)
        if self._sensors is not None:
            touching = tuple((self._sensors > 0.0).tolist())
        else:
            touching = self.touching(data)
        if touching == self._last_touching:
            return
        xfrc, feet = self._xfrc, self.foot_bodies
        if self.mode == "relay":
            if self._last_touching is None:      # the step's first substep: its targets and gains
                self._ctrl_base[:] = self._ctrl
                # torques (N*m) -> servo target offsets (rad): / kp
                np.divide(self._relay_torque, self._gear * self._gainprm[:, 0], out=self._relay_ctrl)
                xfrc[:] = self.base
            share = relay_shares(touching)
            xfrc[feet] = self.base[feet] + share[:, None] * self._relay_wrench
            np.add(self._ctrl_base, share @ self._relay_ctrl, out=self._ctrl)
            self._net_force_n = float(np.linalg.norm(share @ self._relay_wrench[:, :3]))
        else:
            if self._last_touching is None:
                xfrc[:] = self.base
            gated = self._foot_wrench * np.array(touching)[:, None]
            xfrc[feet] = self.base[feet] + gated
            self._net_force_n = float(np.linalg.norm(gated[:, :3].sum(axis=0)))
        self._last_touching = touching

    def _floor_geoms(self, data: mujoco.MjData) -> np.ndarray:
        """The geoms in contact with the floor in ``data``'s contact list."""
        g = data.contact.geom[:data.ncon]
        other = np.where(g[:, 0] == self.floor, g[:, 1], np.where(g[:, 1] == self.floor, g[:, 0], -1))
        return other[other >= 0]

    def step(self, data: mujoco.MjData, substeps: int) -> None:
        """Advance ``data`` one control step of ``substeps`` physics steps under these residual
        forces: the gated modes ``apply`` them before every substep, the others write them
        once and step in one call; ``force_bw`` is then the step's residual force."""
        m = self.model
        if self.mode not in GATED_MODES:
            data.xfrc_applied[:] = self._wrench
            net = (self._wrench[:, :3] - self.base[:, :3]).sum(axis=0)
            self.force_bw = float(np.linalg.norm(net)) / self.weight_n
            mujoco.mj_step(m, data, substeps)
            return
        total = 0.0
        for _ in range(substeps):
            self.apply(data)
            total += self._net_force_n
            mujoco.mj_step(m, data)
        self.force_bw = total / (substeps * self.weight_n)

    def _bind(self, data: mujoco.MjData) -> None:
        self._bound = data
        self._xfrc, self._ctrl = data.xfrc_applied, data.ctrl
        self._sensors = None if self._sensor_adr is None else data.sensordata[slice(*self._sensor_adr)]

    def relay_torques(self, touching: tuple[bool, ...] | None = None) -> np.ndarray:
        """``relay``: the motor torques (N*m, one per actuator) that pass this step's wrench up
        the legs for the foot geoms ``touching`` (default: those of the last substep applied),
        before the servos' clamp."""
        if self.mode != "relay":
            raise ValueError(f"relay torques need rfc 'relay', not {self.mode!r}")
        touching = self._last_touching if touching is None else touching
        return relay_shares(tuple(touching or (False,) * len(self.foot_geoms))) @ self._relay_torque

    @property
    def last_touching(self) -> tuple[bool, ...] | None:
        """Which foot geoms the last applied substep gated on (None before the first)."""
        return self._last_touching

    @staticmethod
    def _contact_sensors(model: mujoco.MjModel) -> tuple[int, int] | None:
        """The sensordata slice of the four ``floor_<geom>`` contact sensors (``bodies`` puts
        them in every humanoid, in FOOT_GEOMS order), or None for a model without them."""
        try:
            adr = [int(model.sensor_adr[model.sensor(f"floor_{g}").id]) for g in FOOT_GEOMS]
        except KeyError:
            return None
        if adr != list(range(adr[0], adr[0] + len(adr))):
            return None
        return adr[0], adr[0] + len(adr)

    def touching(self, data: mujoco.MjData) -> tuple[bool, ...]:
        """Which of the four foot geoms touch the floor: the model's contact sensors, computed
        by MuJoCo in the same step as ``data``'s contacts (``touching_from_contacts`` is the
        slow reference that scans the contact list)."""
        if self._sensor_adr is None:
            return self.touching_from_contacts(data)
        a, b = self._sensor_adr
        return tuple((data.sensordata[a:b] > 0.0).tolist())

    def touching_from_contacts(self, data: mujoco.MjData) -> tuple[bool, ...]:
        """Which of the four foot geoms touch the floor in ``data``'s contacts."""
        return tuple(np.isin(self.foot_geoms, self._floor_geoms(data)).tolist())
