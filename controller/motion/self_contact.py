"""Moving a clip's poses out of self-interpenetration, and out of the floor, with the least
change (an import step).

Retargeted arms and hands pass through the torso and thighs of our thicker bodies (over
``../shared/motions``, before this step, the deepest overlap of two segments that the model
lets collide is 64 mm in the median clip), and in lie-downs, get-ups, rolls and cartwheels
hands and wrists reach up to 19 cm under the floor (the clip is grounded on its feet: the
source's arms are thinner and its wrists fixed): a body held on such a reference cannot take
the pose, and the controller is asked for the impossible. Each frame is posed on the body and
corrected by damped least-norm differential IK over MuJoCo's own contacts (the segment pairs
the simulation lets collide, and with ``floor`` every segment but the feet against the floor,
found by ``mj_collision``):

* every contact of depth d between bodies A and B asks for a relative motion of its two points
  along the contact normal of d + ``margin_m`` (``n . (J_B - J_A) dq = d + margin``; the
  floor is the world body, whose Jacobian is zero);
* a foot that stands (``contacts.stance_masks``) is held where the reference has it
  (``J_foot dq = x_ref - x``, weighted by ``foot_weight``);
* a foot that slides along the floor (its ankle or toe joint faster than ``swing_speed_m_s``
  horizontally) is swinging: where its hull comes closer to the floor than
  ``swing_clearance_m`` it is lifted to it (a row like a contact's, normal up). A reference
  foot that skims the floor at speed drags in the simulation, friction holding it while the
  reference slides on (HDM05's deposits step forward with the toes 0-3 mm off the floor at
  3.5 m/s: held on that reference the body lost the leg, 55 mm MPJPE; lifted, 26 mm);
* the step is the one that meets both at the least kinetic cost: in the metric of the body's
  joint-space inertia (``mj_fullM``), so light segments move before heavy ones and a hand
  comes out of the belly by the elbow and wrist, not by a twist of the spine that swings the
  other arm (with the plain norm of the coordinates, the root's costing 10 hinges', the other
  hand moved 153 mm there and the joints 33 mm on average; in this metric 0 mm and 10 mm),
  damped (``damping``); a hinge the step would push past its range is held and the step
  solved again without it; repeated until no contact is deeper than ``tolerance_m`` and
  every standing foot is within it of its place, or ``iterations`` run out.

Frames are corrected one by one from the reference (never from the previous frame's answer, so
a correction does not outlive its overlap); the corrections (in the model's velocity space)
are then smoothed over time (a Gaussian of ``smooth_frames``) and each frame corrected again
from its smoothed pose, so the cleaned clip does not jitter where an overlap starts and ends.
Measured on four of the deepest clips (05_06, 60_09, HDM lie-down 014, 02_01) in a prototype:
deepest overlap 31-174 mm -> under 0.5 mm, joints moved 4-18 mm on average.

The step runs on the body the clips are imported for (the base body); another body's env
refits the reference to its own size (``controller.sim.reference``), where its own hulls may
touch again.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from bodies import Humanoid
from bodies.skeleton import HINGE_ORDER, JOINTS, hinge_names
from controller.motion.clip import Clip, canonical_sign
from controller.motion.contacts import stance_masks
from controller.motion.kinematics import clip_qpos, joint_positions

FOOT_BODIES = {"L": ("L_Ankle", "L_Toe"), "R": ("R_Ankle", "R_Toe")}


@dataclass(frozen=True)
class CleaningOptions:
    margin_m: float = 0.002        # a contact is pushed this far past touching
    tolerance_m: float = 0.0005    # contacts shallower than this are left alone
    iterations: int = 30           # IK steps per frame at most
    damping: float = 1e-3          # Levenberg damping of the least-norm step, m^2
    foot_weight: float = 10.0      # weight of holding a standing foot over a contact row
    smooth_frames: float = 2.0     # std of the Gaussian the corrections are smoothed by, frames
    floor: bool = True             # segments other than the feet are moved out of the floor too
    swing_clearance_m: float = 0.01  # a foot sliding faster than swing_speed is kept this far up
    swing_speed_m_s: float = 1.0   # horizontal speed of a foot joint above which it is in the air


@dataclass(frozen=True)
class CleaningReport:
    """What cleaning did to one clip."""

    frames: int
    frames_changed: int            # frames with a contact deeper than the tolerance before
    max_depth_before_m: float
    max_depth_after_m: float
    moved_mean_m: float            # mean over frames of the mean joint displacement
    moved_max_m: float             # largest joint displacement of any frame


class _Poser:
    """The body's model and data, and the hinge/foot bookkeeping one clip's cleaning needs."""

    def __init__(self, humanoid: Humanoid, options: CleaningOptions) -> None:
        m = humanoid.model
        self.m, self.d, self.o = m, mujoco.MjData(m), options
        self.lo, self.hi = m.jnt_range[1:, 0].copy(), m.jnt_range[1:, 1].copy()
        self.feet = {side: [m.body(n).id for n in names] for side, names in FOOT_BODIES.items()}
        self._foot_ids = {b for ids in self.feet.values() for b in ids}
        self._jp = np.zeros((3, m.nv))
        self._floor = next(g for g in range(m.ngeom) if m.geom_bodyid[g] == 0
                           and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE)
        self._geoms = {b: range(m.body_geomadr[b], m.body_geomadr[b] + m.body_geomnum[b])
                       for b in self._foot_ids}
        self._fromto = np.zeros(6)

    def contacts(self, lifted: tuple[int, ...] = ()) -> list[tuple[int, int, np.ndarray, np.ndarray, float]]:
        """(body A, body B, point, normal from A to B, depth m) of the current pose's
        segment-segment contacts, and (``floor``) contacts of a segment other than a foot with
        the floor (the world body, 0), deeper than the tolerance; and for each foot body in
        ``lifted`` (a sliding foot, in the air) closer to the floor than the swing clearance,
        a contact of depth clearance - distance, normal up."""
        m, d = self.m, self.d
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_collision(m, d)
        out = []
        for c in d.contact[:d.ncon]:
            a, b = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            if -c.dist <= self.o.tolerance_m:
                continue
            if a and b or (self.o.floor and (a or b) and (a or b) not in self._foot_ids):
                out.append((a, b, c.pos.copy(), c.frame[:3].copy(), float(-c.dist)))
        clearance = self.o.swing_clearance_m
        for body in lifted:
            for g in self._geoms[body]:
                dist = mujoco.mj_geomDistance(m, d, g, self._floor, 2.0 * clearance + 0.1, self._fromto)
                if clearance - dist > self.o.tolerance_m:
                    out.append((0, body, self._fromto[:3].copy(), np.array([0.0, 0.0, 1.0]),
                                float(clearance - dist)))
        return out

    def depth(self, qpos: np.ndarray, lifted: tuple[int, ...] = ()) -> float:
        self.d.qpos[:] = qpos
        return max((c[4] for c in self.contacts(lifted)), default=0.0)

    def _step(self, A: np.ndarray, b: np.ndarray, hinges: np.ndarray) -> np.ndarray:
        """The least-metric ``dq`` with ``A dq = b`` (damped); a hinge the step would push past
        its range is held still and the step solved again without it (at most three times),
        so that clipping does not undo the step."""
        M = self.metric()
        free = np.ones(self.m.nv, dtype=bool)
        for _ in range(3):
            W = np.zeros_like(M)
            W[np.ix_(free, free)] = np.linalg.inv(M[np.ix_(free, free)])
            AW = A @ W
            dq = AW.T @ np.linalg.solve(AW @ A.T + self.o.damping * np.eye(len(b)), b)
            # hinge dofs follow the root's six; qpos has the root's seven
            past = ((hinges + dq[6:] < self.lo) & (dq[6:] < 0)) | ((hinges + dq[6:] > self.hi) & (dq[6:] > 0))
            if not past.any():
                break
            free[6:][past] = False
        return dq

    def metric(self) -> np.ndarray:
        """(nv, nv) the body's joint-space inertia at the current pose (``mj_fullM``, armature
        included): a step's cost is the kinetic energy it would take at unit speed, so light
        segments move before heavy ones."""
        m, d = self.m, self.d
        mujoco.mj_crb(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        return M

    def _jac(self, point: np.ndarray, body: int) -> np.ndarray:
        mujoco.mj_jac(self.m, self.d, self._jp, None, point, body)
        return self._jp.copy()

    def clean(self, qpos: np.ndarray, held: list[int], lifted: tuple[int, ...] = (),
              anchor: np.ndarray | None = None) -> np.ndarray:
        """``qpos`` moved out of every contact deeper than the tolerance, ``held`` bodies kept
        where they are in the pose ``anchor`` (default ``qpos``), ``lifted`` foot bodies up to
        the swing clearance (see the module docstring)."""
        m, d, o = self.m, self.d, self.o
        d.qpos[:] = qpos if anchor is None else anchor
        mujoco.mj_kinematics(m, d)
        anchors = {b: d.xpos[b].copy() for b in held}
        d.qpos[:] = qpos
        for _ in range(o.iterations):
            deep = self.contacts(lifted)
            off = any(np.linalg.norm(d.xpos[b] - p) > o.tolerance_m for b, p in anchors.items())
            if not deep and not off:
                break
            rows = [n @ (self._jac(p, b) - self._jac(p, a)) for a, b, p, n, _ in deep]
            rhs = [depth + o.margin_m for *_, depth in deep]
            for body, target in anchors.items():
                rows += list(o.foot_weight * self._jac(d.xpos[body], body))
                rhs += list(o.foot_weight * (target - d.xpos[body]))
            dq = self._step(np.asarray(rows), np.asarray(rhs), d.qpos[7:])
            q = d.qpos.copy()
            mujoco.mj_integratePos(m, q, dq, 1.0)
            q[7:] = np.clip(q[7:], self.lo, self.hi)
            d.qpos[:] = q
        return d.qpos.copy()

    def offset(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        v = np.zeros(self.m.nv)
        mujoco.mj_differentiatePos(self.m, v, 1.0, q0, q1)
        return v

    def shifted(self, q0: np.ndarray, v: np.ndarray) -> np.ndarray:
        q = q0.copy()
        mujoco.mj_integratePos(self.m, q, v, 1.0)
        q[7:] = np.clip(q[7:], self.lo, self.hi)
        return q

    def joints(self, qpos: np.ndarray) -> np.ndarray:
        """(T, 24, 3) the joints' world positions of each pose."""
        out = np.empty((len(qpos), len(JOINTS), 3))
        for t, q in enumerate(qpos):
            self.d.qpos[:] = q
            mujoco.mj_kinematics(self.m, self.d)
            out[t] = self.d.xpos[1:]
        return out


def _clip_from_qpos(clip: Clip, qpos: np.ndarray, frames: np.ndarray, humanoid: Humanoid) -> Clip:
    """``clip`` with the root path and rotations of ``frames`` (a (T,) mask) those of the poses
    ``qpos`` (the inverse of ``kinematics.clip_qpos``: a joint's local rotation is its hinges'
    in their order); the other frames as they were."""
    m = humanoid.model
    root = m.joint("root").qposadr[0]
    q = qpos[frames]
    rot, root_pos = clip.rot.copy(), clip.root_pos.copy()
    root_pos[frames] = q[:, root:root + 3]
    new = np.empty((len(q), len(JOINTS), 4))
    new[:, 0] = q[:, root + 3:root + 7]
    for i, joint in enumerate(JOINTS[1:], start=1):
        angles = np.stack([q[:, m.joint(h).qposadr[0]] for h in hinge_names(joint)], axis=1)
        xyzw = Rotation.from_euler(HINGE_ORDER[joint].upper(), angles).as_quat()
        new[:, i] = xyzw[:, [3, 0, 1, 2]]
    rot[frames] = canonical_sign(new / np.linalg.norm(new, axis=2, keepdims=True))
    return replace(clip, root_pos=root_pos, rot=rot)


def _sliding_feet(clip: Clip, humanoid: Humanoid, poser: _Poser, speed_m_s: float
                  ) -> list[tuple[int, ...]]:
    """Per frame, the foot bodies (ankle, toe) whose joint moves along the floor faster than
    ``speed_m_s``: a foot that fast is swinging, and one that touches the floor in the reference
    would drag on it in the simulation (friction holds it while the reference slides on)."""
    if clip.n_frames < 2:
        return [()] * clip.n_frames
    pos = joint_positions(clip, humanoid)
    out: list[tuple[int, ...]] = [()] * clip.n_frames
    names = [n for side in FOOT_BODIES.values() for n in side]
    speed = {n: np.linalg.norm(np.gradient(pos[:, JOINTS.index(n), :2], axis=0), axis=1) * clip.fps
             for n in names}
    for t in range(clip.n_frames):
        out[t] = tuple(poser.m.body(n).id for n in names if speed[n][t] > speed_m_s)
    return out


def clean_self_contact(clip: Clip, humanoid: Humanoid, *,
                       options: CleaningOptions = CleaningOptions()) -> tuple[Clip, CleaningReport]:
    """The clip with every frame moved out of self-interpenetration (and, ``options.floor``,
    out of the floor) on ``humanoid`` (see the module docstring), and what that cost; frames
    without an overlap are returned as they are (bit for bit when no frame has one)."""
    poser = _Poser(humanoid, options)
    ref = clip_qpos(clip, humanoid)
    lifted = _sliding_feet(clip, humanoid, poser, options.swing_speed_m_s)
    before = np.array([poser.depth(q, lifted[t]) for t, q in enumerate(ref)])
    changed = before > 0.0
    if not changed.any():
        return clip, CleaningReport(clip.n_frames, 0, 0.0, 0.0, 0.0, 0.0)
    stance = stance_masks(clip, humanoid)
    held = [[b for side in FOOT_BODIES if stance[side][t] for b in poser.feet[side]]
            for t in range(clip.n_frames)]
    first = np.array([poser.clean(q, held[t], lifted[t]) if changed[t] else q
                      for t, q in enumerate(ref)])
    v = np.array([poser.offset(q0, q1) for q0, q1 in zip(ref, first)])
    if options.smooth_frames > 0:
        v = gaussian_filter1d(v, options.smooth_frames, axis=0, mode="nearest")
    moved = np.abs(v).max(axis=1) > 0.0
    # a standing foot is held where the reference has it, not where the smoothed correction
    # of a neighbouring frame moved it
    out = np.array([poser.clean(poser.shifted(q, v[t]), held[t], lifted[t], anchor=q) if moved[t] else q
                    for t, q in enumerate(ref)])
    after = np.array([poser.depth(q, lifted[t]) for t, q in enumerate(out)])
    disp = np.linalg.norm(poser.joints(out) - poser.joints(ref), axis=2).mean(axis=1)
    cleaned = _clip_from_qpos(clip, out, moved, humanoid)
    return cleaned, CleaningReport(frames=clip.n_frames, frames_changed=int(changed.sum()),
                                   max_depth_before_m=float(before.max()),
                                   max_depth_after_m=float(after.max()),
                                   moved_mean_m=float(disp.mean()), moved_max_m=float(disp.max()))
