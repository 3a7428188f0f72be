"""A source's rest pose made a standing one, and its up axis found from the data.

The retargeter aligns our T-pose with the source's rest pose (``controller.motion.retarget``),
so that rest must be a standing human: legs down from the hips, torso up, arms horizontal or
lowered. A BVH's rest is its zero-rotation pose, which is one when every rest frame is aligned
with the world (Blender, Mixamo, CMU). Maya, MotionBuilder and iClone exports turn each joint's
rest frame onto its bone instead: the OFFSETs point along the parent's bone axis and the
zero-rotation pose is a tangle (every bone along one axis). ``stand`` detects that from the
zero pose's joint positions and takes the rest from the rig: a T-pose frame when the clip
holds one (legs straight and down, arms straight and horizontal, as the bind frame that such
exports start with), else a rest built from the bones (``standing_from_offsets``): the OFFSETs
give every bone's length and the joint tree, and each mapped bone is laid along our own
T-pose's direction for it (the retargeter's rest), turned the least from the most standing
frame, whose up axis, heading and bone twists it keeps. Only where that gives no standing pose
is the most standing frame itself the rest. ``rebase_on_pose`` re-expresses every rotation
from that rest, so the retargeter sees the same motion whichever way the frames were baked.
``SourceMotion.rest_pose`` records which, and ``guessed`` where the pose it came from does
not stand (the importer warns, ``motion check`` flags the clip).

No per-family bind-pose profile is kept: the retargeter reads rotations from whatever
standing rest it is given (an A- or T-pose alike), so a profile would add only the bones' true
twists in the bind pose, and none could be checked here against a real file of those families;
the twists taken from the frame are refitted for knees and elbows by the retargeter's hinge
axes (``retarget._flexion_axes``).

The up axis is the world axis nearest the rest's feet-to-head direction, of either sign; a rig
whose up is -Y, -Z or an X axis is turned (``turn_world``) to +Y or +Z, the contract's two.
The facing needs no decision here: the retargeter takes it from the rest's hips (left) and
spine (up), whichever way the rig faces.

Angles are in degrees, computed from SMPL-mapped joints only (``SourceMotion.joint_map``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from controller.motion.source import (MotionFormatError, SourceMotion, rebase_on_pose, rebase_rest,
                                      source_fk, turn_world)

__all__ = ["STANDING_DEG", "TPOSE_DEG", "UP_AXIS_DEG", "PoseAngles", "pose_angles",
           "signed_up_axis", "stand", "standing_from_offsets"]

STANDING_DEG = 30.0
"""A standing pose: legs within this of straight down (hip to ankle), knees bent less than
this, torso (pelvis to neck) within this of up, no arm raised more than 1.5x this above the
horizontal. Loose enough for an A-pose, a relaxed stand and a walking frame; a tangle of
turned rest frames misses by far more (its legs point along the spine)."""

TPOSE_DEG = 12.0
"""A T-pose frame: legs and torso within this of vertical, knees and elbows straight within
this, each arm within this of horizontal and pointing to its own side."""

UP_AXIS_DEG = 40.0
"""The rest's feet-to-head direction must lie within this of a world axis (a standing rest's
lies within a few degrees)."""

_TOPS = ("Head", "Neck", "Spine3", "Spine2", "Spine1")

_TURNS = {"+y": ("y", Rotation.identity()), "+z": ("z", Rotation.identity()),
          "-y": ("y", Rotation.from_euler("x", 180, degrees=True)),
          "-z": ("z", Rotation.from_euler("x", 180, degrees=True)),
          "+x": ("z", Rotation.from_euler("y", -90, degrees=True)),
          "-x": ("z", Rotation.from_euler("y", 90, degrees=True))}
"""Signed up axis -> (the contract's up axis, the world turn that brings it there)."""


@dataclass(frozen=True)
class PoseAngles:
    """Per-frame shape of a pose, degrees; ``up`` (T, 3) the unit feet-to-head direction. Arm
    figures are NaN without mapped shoulders and wrists (a legs-and-spine rig)."""

    up: np.ndarray
    legs: np.ndarray       # largest angle of a hip->ankle line from straight down
    knees: np.ndarray      # largest knee bend (0 = straight)
    torso: np.ndarray      # pelvis->top line from up
    raised: np.ndarray     # highest shoulder->wrist elevation above the horizontal (-90 = hanging)
    arms: np.ndarray       # largest angle of a shoulder->wrist line from its own side's horizontal
    elbows: np.ndarray     # largest elbow bend

    def standing(self) -> np.ndarray:
        """(T,) bool: the frames that stand (``STANDING_DEG``)."""
        with np.errstate(invalid="ignore"):
            arms_ok = ~(self.raised > 1.5 * STANDING_DEG)
        return ((self.legs < STANDING_DEG) & (self.knees < STANDING_DEG)
                & (self.torso < STANDING_DEG) & arms_ok)

    def t_pose(self) -> np.ndarray:
        """(T,) bool: the frames in a T-pose (``TPOSE_DEG``); none without arms."""
        with np.errstate(invalid="ignore"):
            return ((self.legs < TPOSE_DEG) & (self.knees < TPOSE_DEG) & (self.torso < TPOSE_DEG)
                    & (self.arms < TPOSE_DEG) & (self.elbows < TPOSE_DEG))

    def standing_cost(self) -> np.ndarray:
        """(T,) degrees: how far each frame is from standing straight (legs, knees, torso)."""
        return self.legs + self.knees + self.torso

    def t_pose_cost(self) -> np.ndarray:
        return self.standing_cost() + self.arms + self.elbows

    def describe(self, t: int) -> str:
        arms = "" if np.isnan(self.raised[t]) else f", arms raised {self.raised[t]:.0f}"
        return (f"legs {self.legs[t]:.0f} from down, knees bent {self.knees[t]:.0f}, torso "
                f"{self.torso[t]:.0f} from up{arms} deg")


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Degrees between (..., 3) vectors (0 where either is zero)."""
    c = np.einsum("...k,...k->...", _unit(a), _unit(b))
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def pose_angles(positions: np.ndarray, joints: dict[str, int]) -> PoseAngles:
    """The shape of each pose in ``positions`` (T, J, 3), any units and axes; ``joints`` maps
    SMPL joint names to columns (Pelvis, both hips, knees and ankles needed: ``validate``
    guarantees the left ones; a missing right leg counts as the left one)."""
    P = positions
    top = next((joints[k] for k in _TOPS if k in joints), joints["Pelvis"])
    legs = [(joints[f"{s}_Hip"], joints[f"{s}_Knee"], joints[f"{s}_Ankle"]) for s in "LR"
            if all(f"{s}_{k}" in joints for k in ("Hip", "Knee", "Ankle"))]
    feet = np.mean([P[:, a] for _, _, a in legs], axis=0)
    up = _unit(P[:, top] - feet)
    down = -up
    leg = np.max([_angle(P[:, a] - P[:, h], down) for h, _, a in legs], axis=0)
    knee = np.max([_angle(P[:, k] - P[:, h], P[:, a] - P[:, k]) for h, k, a in legs], axis=0)
    torso = _angle(P[:, top] - P[:, joints["Pelvis"]], up) if top != joints["Pelvis"] else np.zeros(len(P))
    T = len(P)
    raised, arms, elbows = (np.full(T, np.nan) for _ in range(3))
    sides = [s for s in "LR" if all(f"{s}_{k}" in joints for k in ("Shoulder", "Elbow", "Wrist"))]
    if sides and "R_Hip" in joints:
        left = P[:, joints["L_Hip"]] - P[:, joints["R_Hip"]]
        left = _unit(left - up * np.einsum("tk,tk->t", left, up)[:, None])
        r, a, e = [], [], []
        for s in sides:
            sh, el, wr = (P[:, joints[f"{s}_{k}"]] for k in ("Shoulder", "Elbow", "Wrist"))
            arm = wr - sh
            r.append(90.0 - _angle(arm, up))
            a.append(_angle(arm, left if s == "L" else -left))
            e.append(_angle(el - sh, wr - el))
        raised, arms, elbows = np.max(r, axis=0), np.max(a, axis=0), np.max(e, axis=0)
    return PoseAngles(up=up, legs=leg, knees=knee, torso=torso, raised=raised, arms=arms,
                      elbows=elbows)


def signed_up_axis(up: np.ndarray) -> tuple[str, float]:
    """("+y", "-z", ...: the world axis nearest the direction ``up``, its angle from it, deg)."""
    u = _unit(np.asarray(up, dtype=float))
    k = int(np.argmax(np.abs(u)))
    sign = "+" if u[k] > 0 else "-"
    return sign + "xyz"[k], float(np.degrees(np.arccos(min(1.0, abs(u[k])))))


_AXES = {f"{sign}{a}": np.eye(3)[k] * (1 if sign == "+" else -1) for k, a in enumerate("xyz") for sign in "+-"}
_PRIMARY_CHILD = {"Spine3": "Neck"}


def _min_turn(a: np.ndarray, b: np.ndarray) -> Rotation:
    """The smallest rotation taking direction ``a`` onto direction ``b``."""
    a, b = _unit(a), _unit(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.clip(a @ b, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return Rotation.identity()
        perp = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        return Rotation.from_rotvec(np.pi * _unit(perp))
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c))


def _frame_turn(x_from: np.ndarray, z_from: np.ndarray, x_to: np.ndarray, z_to: np.ndarray) -> Rotation:
    """The rotation taking the frame of (x_from, z_from orthogonalised) onto that of (x_to, z_to)."""
    def basis(x, z):
        x = _unit(x)
        z = _unit(z - x * (z @ x))
        return np.stack([x, np.cross(z, x), z], axis=1)
    return Rotation.from_matrix(basis(x_to, z_to) @ basis(x_from, z_from).T)


def _t_pose_bones(smpl: dict[str, int]) -> dict[str, tuple[str, np.ndarray]]:
    """SMPL joint -> (the next mapped joint below it, our T-pose's unit direction to it, our
    world: +Z up, +X left), for every mapped joint but the pelvis that has one."""
    from bodies.skeleton import JOINTS, children
    from controller.motion.retarget import default_body

    ours = default_body().geometry.joints
    out = {}
    for name in smpl:
        if name == "Pelvis":
            continue
        kid, kids = name, children(name)
        while kids:
            kid = _PRIMARY_CHILD.get(kid, kids[0])
            if kid in smpl:
                break
            kids = children(kid)
        if kid != name and kid in smpl:
            out[name] = (kid, _unit(ours[JOINTS.index(kid)] - ours[JOINTS.index(name)]))
    return out


def standing_from_offsets(motion: SourceMotion, frame: int) -> tuple[np.ndarray, float]:
    """((J, 4) global rotations of a standing rest built from the bones, the largest turn of a
    bone from ``frame``'s pose, deg). The bones keep their OFFSET lengths and each mapped bone
    is laid along our own T-pose's direction for it (the retargeter's rest: legs down, spine to
    head up, arms out to their own side, feet forward), in the body frame of the pelvis (its
    hip line and pelvis-to-chest line as in our T-pose, up the world axis nearest ``frame``'s
    feet-to-head direction). Each bone is turned from ``frame``'s pose by the smallest rotation
    that lays it so, which keeps its turn about its own axis and the pelvis's heading from
    that frame; helper and unmapped bones (fingers, face, twist bones) ride with their parents."""
    from bodies.skeleton import JOINTS
    from controller.motion.retarget import default_body

    index = {n: k for k, n in enumerate(motion.joint_names)}
    smpl = {name: index[src] for name, src in motion.joint_map.items()}
    pos = source_fk(replace(motion, global_rotations=motion.global_rotations[frame:frame + 1],
                            root_positions=motion.root_positions[frame:frame + 1]))[0]
    glob = Rotation.from_quat(motion.global_rotations[frame])
    up = _AXES[signed_up_axis(pose_angles(pos[None], smpl).up[0])[0]]
    hips = pos[smpl["L_Hip"]] - pos[smpl["R_Hip"]]
    left = _unit(hips - up * (hips @ up))
    ours_to_source = Rotation.from_matrix(np.stack([left, np.cross(up, left), up], axis=1))
    ours = default_body().geometry.joints
    top = next((k for k in _TOPS if k in smpl), None)
    our_top = ours[JOINTS.index(top)] - ours[0] if top is not None else np.array([0.0, 0, 1])
    src_top = pos[smpl[top]] - pos[smpl["Pelvis"]] if top is not None else up
    our_hips = ours[JOINTS.index("L_Hip")] - ours[JOINTS.index("R_Hip")]
    turns = {0: _frame_turn(hips, src_top, ours_to_source.apply(our_hips), ours_to_source.apply(our_top))}
    target = {smpl[a]: (smpl[b], ours_to_source.apply(d)) for a, (b, d) in _t_pose_bones(smpl).items()}
    worst = float(np.degrees(turns[0].magnitude()))
    for j in range(1, len(motion.joint_names)):
        parent = turns[motion.parents[j]]
        if j in target:
            k, direction = target[j]
            fix = _min_turn(parent.apply(pos[k] - pos[j]), direction)
            worst = max(worst, float(np.degrees(fix.magnitude())))
            turns[j] = fix * parent
        else:
            turns[j] = parent
    rest = Rotation.concatenate([turns[j] * glob[j] for j in range(len(motion.joint_names))])
    return rest.as_quat(), worst


def stand(motion: SourceMotion) -> SourceMotion:
    """``motion`` with a standing rest pose and its up axis found (see the module docstring):
    the zero pose when it stands, else the data's T-pose frame, else a T-pose built from the
    bones' offsets (``standing_from_offsets``, bone twists from the most standing frame), and
    only where that does not stand either, the most standing frame itself (a guess: warned);
    then turned to +Y or +Z up. ``motion.rest_pose`` records which ("zero pose", "t-pose
    frame", "offsets", "motion frame") with the frame, its distance from standing (the sum of
    its legs', knees' and torso's angles, deg) and ``guessed``: true for a motion frame, and
    for offsets whose frame does not stand (up, heading and twists then come from a pose that
    is not upright); a rest
    whose feet-to-head direction is off every world axis by more than ``UP_AXIS_DEG`` raises
    ``MotionFormatError``."""
    index = {n: k for k, n in enumerate(motion.joint_names)}
    joints = {smpl: index[src] for smpl, src in motion.joint_map.items()}
    zero = pose_angles(motion.rest_positions[None], joints)
    warns = list(motion.warnings)
    if zero.standing()[0]:
        up = zero.up[0]
        record = {"source": "zero pose"}
    else:
        shape = pose_angles(source_fk(motion), joints)
        t_poses = np.flatnonzero(shape.t_pose())
        why = f"the zero-rotation pose is not a standing one ({zero.describe(0)}; rest frames turned onto the bones)"
        if t_poses.size:
            frame = int(t_poses[np.argmin(shape.t_pose_cost()[t_poses])])
            record = {"source": "t-pose frame", "frame": frame}
            warns.append(f"rest pose taken from frame {frame} (a T-pose): {why}")
            motion = rebase_rest(motion, frame)
            up = shape.up[frame]
        else:
            frame = int(np.argmin(shape.standing_cost()))
            cost = float(shape.standing_cost()[frame])
            rotations, turned = standing_from_offsets(motion, frame)
            built = rebase_on_pose(motion, rotations)
            rest = pose_angles(built.rest_positions[None], joints)
            stands = bool(shape.standing()[frame])
            if rest.standing()[0]:
                record = {"source": "offsets", "frame": frame, "deg_from_standing": round(cost, 1),
                          "frame_stands": stands, "bones_turned_deg": round(turned, 1),
                          "guessed": not stands}
                warns.append(f"rest pose built from the bones' offsets (our T-pose; up, heading and "
                             f"bone twists from frame {frame}, {shape.describe(frame)}"
                             + ("" if stands else ", which does not stand: they are GUESSED")
                             + f"; bones turned up to {turned:.0f} deg): {why}")
                motion, up = built, rest.up[0]
            else:
                record = {"source": "motion frame", "frame": frame, "deg_from_standing": round(cost, 1),
                          "frame_stands": stands, "pose": shape.describe(frame), "guessed": True}
                warns.append(f"rest pose GUESSED from frame {frame} (the most standing frame, "
                             f"{cost:.0f} deg from standing: {shape.describe(frame)}): {why}, and "
                             f"the offsets do not make a standing one ({rest.describe(0)})")
                motion = rebase_rest(motion, frame)
                up = shape.up[frame]
    axis, off = signed_up_axis(up)
    if off > UP_AXIS_DEG:
        raise MotionFormatError(motion.path, f"the rest pose's feet-to-head direction "
                                f"{np.round(up, 3).tolist()} is {off:.0f} deg from every world axis: "
                                "cannot tell the up axis")
    contract_axis, turn = _TURNS[axis]
    if axis[0] == "-" or axis[1] == "x":
        warns.append(f"up is {axis.upper()}: the world is turned to +{contract_axis.upper()} up")
        motion = turn_world(motion, turn, contract_axis)
    motion.up_axis = contract_axis
    motion.warnings = warns
    motion.rest_pose = record
    return motion
