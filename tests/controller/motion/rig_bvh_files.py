"""BVH files of one motion written through the rigs of the common animation pipelines.

``write_rig_bvh`` plays a clip (on our body, ``controller.motion.clip``) on a pipeline's rig
(``RIGS``: Mixamo, HumanIK/MotionBuilder, Rokoko, Character Creator/iClone, Unreal, Blender
Rigify, Daz) and writes it in that pipeline's habits: its joint names and extra bones (twist,
roll and share bones, fingers, toes, IK bones, a static root), its unit, its world axes, and
either world-aligned rest frames (the zero-rotation pose is the T-pose) or rest frames turned
onto the bones (each joint's local X along its bone with a random roll, so the OFFSETs point
along the parent's bone and the zero-rotation pose is a tangle, as Maya, MotionBuilder and
iClone bake them). The rig's mapped joints sit at our body's joints, so every rig carries the
same motion; helper bones turn about their bone by a varying twist that moves no joint.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from bodies import Humanoid
from bodies.skeleton import JOINTS
from controller.motion.clip import Clip
from controller.motion.formats.bvh import BvhData, write_bvh
from controller.motion.kinematics import global_matrices, joint_positions

HELPER_TWIST_DEG = 35.0
"""Amplitude of the twist helper bones carry on top of their segment (a sine over the clip)."""

WORLDS = {
    "+y": Rotation.from_euler("x", -90, degrees=True),   # Y up, facing +Z (Mixamo, Maya)
    "+z": Rotation.identity(),                           # Z up, facing -Y (Blender)
    "+z facing +y": Rotation.from_euler("z", 180, degrees=True),  # Unreal
    "-y": Rotation.from_euler("x", 90, degrees=True),
    "-z": Rotation.from_euler("x", 180, degrees=True),
    "+x": Rotation.from_euler("y", 90, degrees=True),
}
"""File world axes -> the turn from our world (Z up, facing -Y) into them."""


@dataclass(frozen=True)
class RigJoint:
    """``segment``: the SMPL joint whose motion the joint follows (None: static, a rig root at
    the floor); ``at``: its T-pose position, metres, our world; ``helper``: a twist/roll/share
    bone (turns about its bone on top of its segment)."""

    name: str
    parent: str | None
    segment: str | None
    at: np.ndarray
    helper: bool = False


@dataclass(frozen=True)
class Rig:
    family: str
    joints: list[RigJoint]
    expected: dict[str, str]          # SMPL joint -> the rig joint the importer must map
    unit: float                       # metres per file unit
    world: str                        # a key of WORLDS
    turned_frames: bool               # rest frames along the bones (zero pose not standing)
    rotation_order: str = "ZXY"

    def names(self) -> list[str]:
        return [j.name for j in self.joints]


class _Builder:
    """Collects a rig's joints from our body's T-pose joint positions."""

    def __init__(self, body: Humanoid) -> None:
        self.p = {n: body.geometry.joints[k].copy() for k, n in enumerate(JOINTS)}
        self.joints: list[RigJoint] = []

    def add(self, name, parent, segment, at=None, *, helper=False):
        at = self.p[segment] if at is None else np.asarray(at, dtype=float)
        self.joints.append(RigJoint(name, parent, segment, at, helper))
        return name

    def lerp(self, a, b, f):
        return self.p[a] + f * (self.p[b] - self.p[a])

    def beyond(self, a, b, f):
        """A point past joint b on the line a -> b, f of a->b's length further."""
        return self.p[b] + f * (self.p[b] - self.p[a])


_SIDES = (("L", "Left", "l", 1.0), ("R", "Right", "r", -1.0))


def _fingers(b, hand, side, x, names):
    """Middle, index and thumb chains below ``hand``: names(finger, k) -> joint name."""
    d = b.p[f"{side}_Hand"] - b.p[f"{side}_Wrist"]
    b.add(names("mid", 1), hand, f"{side}_Hand")
    for k in (2, 3):
        b.add(names("mid", k), names("mid", k - 1), f"{side}_Hand", b.p[f"{side}_Hand"] + 0.35 * (k - 1) * d)
    fwd = np.array([0.0, -0.022, 0.0])
    b.add(names("index", 1), hand, f"{side}_Hand", b.p[f"{side}_Hand"] + fwd)
    b.add(names("index", 2), names("index", 1), f"{side}_Hand", b.p[f"{side}_Hand"] + fwd + 0.35 * d)
    thumb = b.p[f"{side}_Wrist"] + np.array([0.02 * x, -0.03, -0.01])
    b.add(names("thumb", 1), hand, f"{side}_Wrist", thumb)
    b.add(names("thumb", 2), names("thumb", 1), f"{side}_Wrist", thumb + np.array([0.02 * x, -0.02, 0]))


def _humanik_like(body, *, prefix="", n_spine=3, roll_bones=False, toe="ToeBase", fingers=None):
    """Mixamo / HumanIK / Rokoko: ``Hips``, ``Spine``..., ``LeftUpLeg``..., optional roll bones."""
    b = _Builder(body)
    P = prefix
    b.add(P + "Hips", None, "Pelvis")
    spine_at = {3: [("Spine1", None), ("Spine2", None), ("Spine3", None)],
                4: [("Spine1", None), ("Spine1", ("Spine1", "Spine2")), ("Spine2", None), ("Spine3", None)],
                5: [("Spine1", None), ("Spine1", ("Spine1", "Spine2")), ("Spine2", None),
                    ("Spine2", ("Spine2", "Spine3")), ("Spine3", None)]}[n_spine]
    names = [P + ("Spine" if k == 0 else f"Spine{k}") for k in range(n_spine)]
    parent = P + "Hips"
    for name, (seg, mid) in zip(names, spine_at):
        b.add(name, parent, seg, None if mid is None else b.lerp(*mid, 0.5))
        parent = name
    chest = names[-1]
    b.add(P + "Neck", chest, "Neck")
    b.add(P + "Head", P + "Neck", "Head")
    b.add(P + "HeadTop_End", P + "Head", "Head", b.p["Head"] + [0, 0, 0.12])
    expected = {"Pelvis": P + "Hips", "Spine1": names[0], "Spine2": names[round((n_spine - 1) / 2)],
                "Spine3": names[-1], "Neck": P + "Neck", "Head": P + "Head"}
    for s, side, _, x in _SIDES:
        n = lambda w: f"{P}{side}{w}"  # noqa: E731
        b.add(n("UpLeg"), P + "Hips", f"{s}_Hip")
        b.add(n("Leg"), n("UpLeg"), f"{s}_Knee")
        b.add(n("Foot"), n("Leg"), f"{s}_Ankle")
        b.add(n(toe), n("Foot"), f"{s}_Toe")
        b.add(n("Toe_End"), n(toe), f"{s}_Toe", b.p[f"{s}_Toe"] + [0, -0.05, 0])
        b.add(n("Shoulder"), chest, f"{s}_Collar")
        b.add(n("Arm"), n("Shoulder"), f"{s}_Shoulder")
        b.add(n("ForeArm"), n("Arm"), f"{s}_Elbow")
        b.add(n("Hand"), n("ForeArm"), f"{s}_Wrist")
        _fingers(b, n("Hand"), s, x, fingers or (lambda f, k: n(f"Hand{f.title() if f != 'mid' else 'Middle'}{k}")))
        if roll_bones:
            b.add(n("UpLegRoll"), n("UpLeg"), f"{s}_Hip", b.lerp(f"{s}_Hip", f"{s}_Knee", 0.5), helper=True)
            b.add(n("LegRoll"), n("Leg"), f"{s}_Knee", b.lerp(f"{s}_Knee", f"{s}_Ankle", 0.5), helper=True)
            b.add(n("ArmRoll"), n("Arm"), f"{s}_Shoulder", b.lerp(f"{s}_Shoulder", f"{s}_Elbow", 0.5), helper=True)
            b.add(n("ForeArmRoll"), n("ForeArm"), f"{s}_Elbow", b.lerp(f"{s}_Elbow", f"{s}_Wrist", 0.5), helper=True)
        expected.update({f"{s}_Hip": n("UpLeg"), f"{s}_Knee": n("Leg"), f"{s}_Ankle": n("Foot"),
                         f"{s}_Toe": n(toe), f"{s}_Collar": n("Shoulder"), f"{s}_Shoulder": n("Arm"),
                         f"{s}_Elbow": n("ForeArm"), f"{s}_Wrist": n("Hand")})
        expected[f"{s}_Hand"] = (fingers or (lambda f, k: n(f"HandMiddle{k}")))("mid", 1)
    return b.joints, expected


def mixamo(body) -> Rig:
    joints, expected = _humanik_like(body, prefix="mixamorig:")
    return Rig("Mixamo", joints, expected, unit=0.01, world="+y", turned_frames=False)


def humanik(body) -> Rig:
    joints, expected = _humanik_like(body, n_spine=4, roll_bones=True)
    return Rig("HumanIK / MotionBuilder", joints, expected, unit=0.0254, world="+y",
               turned_frames=True, rotation_order="ZYX")


def rokoko(body) -> Rig:
    names = {"mid": "Middle", "index": "Index", "thumb": "Thumb"}
    joints, expected = _humanik_like(body, n_spine=5, fingers=None)
    fix = {f"{side}Hand{f}{k}": f"{side}{f}{['', 'Proximal', 'Intermediate', 'Distal'][k]}"
           for _, side, _, _ in _SIDES for f in names.values() for k in (1, 2, 3)}
    joints = [RigJoint(fix.get(j.name, j.name), fix.get(j.parent, j.parent), j.segment, j.at, j.helper)
              for j in joints]
    expected = {k: fix.get(v, v) for k, v in expected.items()}
    return Rig("Rokoko", joints, expected, unit=1.0, world="+y", turned_frames=False)


def character_creator(body) -> Rig:
    b = _Builder(body)
    C = "CC_Base_"
    b.add(C + "BoneRoot", None, None, np.zeros(3))
    b.add(C + "Hip", C + "BoneRoot", "Pelvis")
    b.add(C + "Pelvis", C + "Hip", "Pelvis")
    b.add(C + "Waist", C + "Hip", "Spine1")
    b.add(C + "Spine01", C + "Waist", "Spine2")
    b.add(C + "Spine02", C + "Spine01", "Spine3")
    b.add(C + "NeckTwist01", C + "Spine02", "Neck")
    b.add(C + "NeckTwist02", C + "NeckTwist01", "Neck", b.lerp("Neck", "Head", 0.5))
    b.add(C + "Head", C + "NeckTwist02", "Head")
    b.add(C + "FacialBone", C + "Head", "Head", b.p["Head"] + [0, -0.05, 0.02])
    b.add(C + "JawRoot", C + "FacialBone", "Head", b.p["Head"] + [0, -0.06, -0.03])
    expected = {"Pelvis": C + "Hip", "Spine1": C + "Waist", "Spine2": C + "Spine01",
                "Spine3": C + "Spine02", "Neck": C + "NeckTwist01", "Head": C + "Head"}
    for s, _, _, x in _SIDES:
        n = lambda w: f"{C}{s}_{w}"  # noqa: E731
        b.add(n("Eye"), C + "FacialBone", "Head", b.p["Head"] + [0.03 * x, -0.08, 0.03])
        b.add(n("Thigh"), C + "Pelvis", f"{s}_Hip")
        b.add(n("ThighTwist01"), n("Thigh"), f"{s}_Hip", b.lerp(f"{s}_Hip", f"{s}_Knee", 0.3), helper=True)
        b.add(n("ThighTwist02"), n("Thigh"), f"{s}_Hip", b.lerp(f"{s}_Hip", f"{s}_Knee", 0.6), helper=True)
        b.add(n("Calf"), n("Thigh"), f"{s}_Knee")
        b.add(n("KneeShareBone"), n("Calf"), f"{s}_Knee", helper=True)
        b.add(n("CalfTwist01"), n("Calf"), f"{s}_Knee", b.lerp(f"{s}_Knee", f"{s}_Ankle", 0.4), helper=True)
        b.add(n("Foot"), n("Calf"), f"{s}_Ankle")
        b.add(n("ToeBaseShareBone"), n("Foot"), f"{s}_Ankle", b.lerp(f"{s}_Ankle", f"{s}_Toe", 0.8), helper=True)
        b.add(n("ToeBase"), n("Foot"), f"{s}_Toe")
        for k, dx in enumerate((0.0, 0.02, 0.035)):
            toe = ("BigToe1", "IndexToe1", "MidToe1")[k]
            b.add(n(toe), n("ToeBase"), f"{s}_Toe", b.p[f"{s}_Toe"] + [(0.01 - dx) * x, -0.03, 0])
        b.add(n("RibsTwist"), C + "Spine02", "Spine3", b.p["Spine3"] + [0.08 * x, -0.05, 0.05], helper=True)
        b.add(n("Clavicle"), C + "Spine02", f"{s}_Collar")
        b.add(n("Upperarm"), n("Clavicle"), f"{s}_Shoulder")
        b.add(n("UpperarmTwist01"), n("Upperarm"), f"{s}_Shoulder", b.lerp(f"{s}_Shoulder", f"{s}_Elbow", 0.3), helper=True)
        b.add(n("UpperarmTwist02"), n("Upperarm"), f"{s}_Shoulder", b.lerp(f"{s}_Shoulder", f"{s}_Elbow", 0.6), helper=True)
        b.add(n("Forearm"), n("Upperarm"), f"{s}_Elbow")
        b.add(n("ElbowShareBone"), n("Forearm"), f"{s}_Elbow", helper=True)
        b.add(n("ForearmTwist01"), n("Forearm"), f"{s}_Elbow", b.lerp(f"{s}_Elbow", f"{s}_Wrist", 0.4), helper=True)
        b.add(n("ForearmTwist02"), n("Forearm"), f"{s}_Elbow", b.lerp(f"{s}_Elbow", f"{s}_Wrist", 0.8), helper=True)
        b.add(n("Hand"), n("Forearm"), f"{s}_Wrist")
        _fingers(b, n("Hand"), s, x, lambda f, k: n(f"{f.title()}{k}"))
        expected.update({f"{s}_Hip": n("Thigh"), f"{s}_Knee": n("Calf"), f"{s}_Ankle": n("Foot"),
                         f"{s}_Toe": n("ToeBase"), f"{s}_Collar": n("Clavicle"),
                         f"{s}_Shoulder": n("Upperarm"), f"{s}_Elbow": n("Forearm"),
                         f"{s}_Wrist": n("Hand"), f"{s}_Hand": n("Mid1")})
    return Rig("Character Creator / iClone", b.joints, expected, unit=0.01, world="+y",
               turned_frames=True, rotation_order="ZYX")


def unreal(body) -> Rig:
    b = _Builder(body)
    b.add("root", None, None, np.zeros(3))
    b.add("pelvis", "root", "Pelvis")
    spine = [("Spine1", None), ("Spine1", ("Spine1", "Spine2")), ("Spine2", None),
             ("Spine2", ("Spine2", "Spine3")), ("Spine3", None)]
    parent = "pelvis"
    for k, (seg, mid) in enumerate(spine, 1):
        b.add(f"spine_0{k}", parent, seg, None if mid is None else b.lerp(*mid, 0.5))
        parent = f"spine_0{k}"
    b.add("neck_01", "spine_05", "Neck")
    b.add("neck_02", "neck_01", "Neck", b.lerp("Neck", "Head", 0.5))
    b.add("head", "neck_02", "Head")
    b.add("ik_foot_root", "root", None, np.zeros(3))
    expected = {"Pelvis": "pelvis", "Spine1": "spine_01", "Spine2": "spine_03", "Spine3": "spine_05",
                "Neck": "neck_01", "Head": "head"}
    for s, _, a, x in _SIDES:
        n = lambda w: f"{w}_{a}"  # noqa: E731
        b.add(n("thigh"), "pelvis", f"{s}_Hip")
        b.add(n("thigh_twist_01"), n("thigh"), f"{s}_Hip", b.lerp(f"{s}_Hip", f"{s}_Knee", 0.5), helper=True)
        b.add(n("calf"), n("thigh"), f"{s}_Knee")
        b.add(n("calf_twist_01"), n("calf"), f"{s}_Knee", b.lerp(f"{s}_Knee", f"{s}_Ankle", 0.5), helper=True)
        b.add(n("foot"), n("calf"), f"{s}_Ankle")
        b.add(n("ball"), n("foot"), f"{s}_Toe")
        b.add(n("clavicle"), "spine_05", f"{s}_Collar")
        b.add(n("upperarm"), n("clavicle"), f"{s}_Shoulder")
        b.add(n("upperarm_twist_01"), n("upperarm"), f"{s}_Shoulder", b.lerp(f"{s}_Shoulder", f"{s}_Elbow", 0.5), helper=True)
        b.add(n("lowerarm"), n("upperarm"), f"{s}_Elbow")
        b.add(n("lowerarm_twist_01"), n("lowerarm"), f"{s}_Elbow", b.lerp(f"{s}_Elbow", f"{s}_Wrist", 0.5), helper=True)
        b.add(n("hand"), n("lowerarm"), f"{s}_Wrist")
        _fingers(b, n("hand"), s, x, lambda f, k: n(f"{'middle' if f == 'mid' else f}_0{k}"))
        b.add(n("ik_foot"), "ik_foot_root", None, b.p[f"{s}_Ankle"])
        expected.update({f"{s}_Hip": n("thigh"), f"{s}_Knee": n("calf"), f"{s}_Ankle": n("foot"),
                         f"{s}_Toe": n("ball"), f"{s}_Collar": n("clavicle"), f"{s}_Shoulder": n("upperarm"),
                         f"{s}_Elbow": n("lowerarm"), f"{s}_Wrist": n("hand"), f"{s}_Hand": n("middle_01")})
    return Rig("Unreal mannequin", b.joints, expected, unit=0.01, world="+z facing +y",
               turned_frames=True, rotation_order="XYZ")


def rigify(body) -> Rig:
    b = _Builder(body)
    b.add("spine", None, "Pelvis")
    for k, seg in enumerate(("Spine1", "Spine2", "Spine3"), 1):
        b.add(f"spine.00{k}", "spine" if k == 1 else f"spine.00{k - 1}", seg)
    b.add("spine.004", "spine.003", "Neck")
    b.add("spine.005", "spine.004", "Neck", b.lerp("Neck", "Head", 0.5))
    b.add("spine.006", "spine.005", "Head")
    b.add("face", "spine.006", "Head", b.p["Head"] + [0, -0.05, 0.03])
    expected = {"Pelvis": "spine", "Spine1": "spine.001", "Spine2": "spine.002", "Spine3": "spine.003",
                "Neck": "spine.004", "Head": "spine.006"}
    for s, _, _, x in _SIDES:
        n = lambda w: f"{w}.{s}"  # noqa: E731
        b.add(n("pelvis"), "spine", "Pelvis", b.p["Pelvis"] + [0.08 * x, -0.05, -0.05])
        b.add(n("thigh"), "spine", f"{s}_Hip")
        b.add(n("shin"), n("thigh"), f"{s}_Knee")
        b.add(n("foot"), n("shin"), f"{s}_Ankle")
        b.add(n("toe"), n("foot"), f"{s}_Toe")
        b.add(n("heel.02"), n("foot"), f"{s}_Ankle", b.p[f"{s}_Ankle"] + [0, 0.05, -0.06])
        b.add(n("breast"), "spine.003", "Spine3", b.p["Spine3"] + [0.09 * x, -0.1, 0])
        b.add(n("shoulder"), "spine.003", f"{s}_Collar")
        b.add(n("upper_arm"), n("shoulder"), f"{s}_Shoulder")
        b.add(n("forearm"), n("upper_arm"), f"{s}_Elbow")
        b.add(n("hand"), n("forearm"), f"{s}_Wrist")
        b.add(n("palm.02"), n("hand"), f"{s}_Wrist", b.lerp(f"{s}_Wrist", f"{s}_Hand", 0.2))
        _fingers(b, n("palm.02"), s, x,
                 lambda f, k: n({"mid": "f_middle", "index": "f_index", "thumb": "thumb"}[f] + f".0{k}"))
        expected.update({f"{s}_Hip": n("thigh"), f"{s}_Knee": n("shin"), f"{s}_Ankle": n("foot"),
                         f"{s}_Toe": n("toe"), f"{s}_Collar": n("shoulder"), f"{s}_Shoulder": n("upper_arm"),
                         f"{s}_Elbow": n("forearm"), f"{s}_Wrist": n("hand"), f"{s}_Hand": n("f_middle.01")})
    return Rig("Blender Rigify", b.joints, expected, unit=1.0, world="+z", turned_frames=False,
               rotation_order="XYZ")


def daz(body) -> Rig:
    b = _Builder(body)
    b.add("hip", None, "Pelvis")
    b.add("pelvis", "hip", "Pelvis")
    b.add("abdomenLower", "hip", "Spine1")
    b.add("abdomenUpper", "abdomenLower", "Spine1", b.lerp("Spine1", "Spine2", 0.5))
    b.add("chestLower", "abdomenUpper", "Spine2")
    b.add("chestUpper", "chestLower", "Spine3")
    b.add("neckLower", "chestUpper", "Neck")
    b.add("neckUpper", "neckLower", "Neck", b.lerp("Neck", "Head", 0.5))
    b.add("head", "neckUpper", "Head")
    expected = {"Pelvis": "hip", "Spine1": "abdomenLower", "Spine2": "chestLower", "Spine3": "chestUpper",
                "Neck": "neckLower", "Head": "head"}
    for s, _, a, x in _SIDES:
        n = lambda w: f"{a}{w}"  # noqa: E731
        b.add(n("ThighBend"), "pelvis", f"{s}_Hip")
        b.add(n("ThighTwist"), n("ThighBend"), f"{s}_Hip", b.lerp(f"{s}_Hip", f"{s}_Knee", 0.4), helper=True)
        b.add(n("Shin"), n("ThighTwist"), f"{s}_Knee")        # twist bones inside the chain
        b.add(n("Foot"), n("Shin"), f"{s}_Ankle")
        b.add(n("Toe"), n("Foot"), f"{s}_Toe")
        b.add(n("Collar"), "chestUpper", f"{s}_Collar")
        b.add(n("ShldrBend"), n("Collar"), f"{s}_Shoulder")
        b.add(n("ShldrTwist"), n("ShldrBend"), f"{s}_Shoulder", b.lerp(f"{s}_Shoulder", f"{s}_Elbow", 0.5), helper=True)
        b.add(n("ForearmBend"), n("ShldrTwist"), f"{s}_Elbow")
        b.add(n("ForearmTwist"), n("ForearmBend"), f"{s}_Elbow", b.lerp(f"{s}_Elbow", f"{s}_Wrist", 0.5), helper=True)
        b.add(n("Hand"), n("ForearmTwist"), f"{s}_Wrist")
        _fingers(b, n("Hand"), s, x, lambda f, k: n(f"{f.title()}{k}"))
        expected.update({f"{s}_Hip": n("ThighBend"), f"{s}_Knee": n("Shin"), f"{s}_Ankle": n("Foot"),
                         f"{s}_Toe": n("Toe"), f"{s}_Collar": n("Collar"), f"{s}_Shoulder": n("ShldrBend"),
                         f"{s}_Elbow": n("ForearmBend"), f"{s}_Wrist": n("Hand"), f"{s}_Hand": n("Mid1")})
    return Rig("Daz Genesis", b.joints, expected, unit=0.01, world="+y", turned_frames=False)


def cgspeed(body) -> Rig:
    """The cgspeed MotionBuilder-friendly conversion of CMU's ASF/AMC files (the "CMU BVH"
    releases): ``Hips > LHipJoint > LeftUpLeg > LeftLeg > LeftFoot > LeftToeBase``, ``Hips >
    LowerBack > Spine > Spine1 > Neck > Neck1 > Head``, ``Spine1 > LeftShoulder > LeftArm >
    LeftForeArm > LeftHand > LeftFingerBase > LeftHandIndex1``, ``LeftHand > LThumb``; CMU's
    length unit, Y up, world-aligned rest frames, Euler ZYX."""
    from controller.motion.formats.bvh import CMU_UNIT

    b = _Builder(body)
    b.add("Hips", None, "Pelvis")
    expected = {"Pelvis": "Hips"}
    for s, side, _, _ in _SIDES:
        b.add(f"{s}HipJoint", "Hips", "Pelvis", b.lerp("Pelvis", f"{s}_Hip", 0.5))
        b.add(f"{side}UpLeg", f"{s}HipJoint", f"{s}_Hip")
        b.add(f"{side}Leg", f"{side}UpLeg", f"{s}_Knee")
        b.add(f"{side}Foot", f"{side}Leg", f"{s}_Ankle")
        b.add(f"{side}ToeBase", f"{side}Foot", f"{s}_Toe")
        expected.update({f"{s}_Hip": f"{side}UpLeg", f"{s}_Knee": f"{side}Leg",
                         f"{s}_Ankle": f"{side}Foot", f"{s}_Toe": f"{side}ToeBase"})
    b.add("LowerBack", "Hips", "Spine1")
    b.add("Spine", "LowerBack", "Spine2")
    b.add("Spine1", "Spine", "Spine3")
    b.add("Neck", "Spine1", "Neck")
    b.add("Neck1", "Neck", "Neck", b.lerp("Neck", "Head", 0.5))
    b.add("Head", "Neck1", "Head")
    expected.update({"Spine1": "LowerBack", "Spine2": "Spine", "Spine3": "Spine1", "Neck": "Neck",
                     "Head": "Head"})
    for s, side, _, x in _SIDES:
        b.add(f"{side}Shoulder", "Spine1", f"{s}_Collar")
        b.add(f"{side}Arm", f"{side}Shoulder", f"{s}_Shoulder")
        b.add(f"{side}ForeArm", f"{side}Arm", f"{s}_Elbow")
        b.add(f"{side}Hand", f"{side}ForeArm", f"{s}_Wrist")
        b.add(f"{side}FingerBase", f"{side}Hand", f"{s}_Hand")
        b.add(f"{side}HandIndex1", f"{side}FingerBase", f"{s}_Hand", b.beyond(f"{s}_Wrist", f"{s}_Hand", 0.5))
        b.add(f"{s}Thumb", f"{side}Hand", f"{s}_Wrist", b.p[f"{s}_Wrist"] + np.array([0.02 * x, -0.03, -0.01]))
        expected.update({f"{s}_Collar": f"{side}Shoulder", f"{s}_Shoulder": f"{side}Arm",
                         f"{s}_Elbow": f"{side}ForeArm", f"{s}_Wrist": f"{side}Hand",
                         f"{s}_Hand": f"{side}FingerBase"})
    return Rig("CMU (cgspeed)", b.joints, expected, unit=CMU_UNIT, world="+y", turned_frames=False,
               rotation_order="ZYX")


RIGS = {"mixamo": mixamo, "humanik": humanik, "rokoko": rokoko, "cc": character_creator,
        "unreal": unreal, "rigify": rigify, "daz": daz}
"""Family key -> rig builder (body -> Rig)."""


def _bone_frame(direction: np.ndarray, rng: np.random.Generator) -> Rotation:
    """A rotation whose X axis points along ``direction`` (any, if zero), rolled at random."""
    x = direction / np.linalg.norm(direction) if np.linalg.norm(direction) > 1e-9 else rng.normal(size=3)
    x = x / np.linalg.norm(x)
    y = rng.normal(size=3)
    y -= x * (y @ x)
    y /= np.linalg.norm(y)
    return Rotation.from_matrix(np.stack([x, y, np.cross(x, y)], axis=1))


def write_rig_bvh(path, rig: Rig, clip: Clip, body: Humanoid, *, t_pose_frame: bool = False,
                  world: str | None = None, turned_frames: bool | None = None, seed: int = 0):
    """Write ``clip`` played on ``body`` through ``rig`` as a BVH file and return its path.
    ``t_pose_frame``: start with a T-pose frame (every segment at rest) at frame 0's root
    position, as bind-pose frames do; ``world`` / ``turned_frames`` override the rig's."""
    world_turn = WORLDS[world or rig.world]
    turned = rig.turned_frames if turned_frames is None else turned_frames
    rng = np.random.default_rng(seed)
    G = Rotation.from_matrix(global_matrices(clip.rot).reshape(-1, 3, 3))
    T = clip.n_frames
    G = {n: Rotation.from_quat(G.as_quat().reshape(T, len(JOINTS), 4)[:, k]) for k, n in enumerate(JOINTS)}
    pelvis = joint_positions(clip, body)[:, 0]
    if t_pose_frame:
        G = {n: Rotation.concatenate([Rotation.identity(), g]) for n, g in G.items()}
        pelvis = np.vstack([pelvis[:1], pelvis])
        T += 1
    joints = rig.joints
    index = {j.name: k for k, j in enumerate(joints)}
    kids = {j.name: [c for c in joints if c.parent == j.name] for j in joints}
    phase = np.linspace(0.0, 2 * np.pi, T)

    # World rotation of each joint's frame over time, in the file's world: Q = F Gs F^-1 M.
    Q, M = [], []
    for j in joints:
        if j.segment is None:
            seg = Rotation.identity(T)
        else:
            seg = G[j.segment]
            axis = j.at - body.geometry.joints[JOINTS.index(j.segment)]
            if j.helper and np.linalg.norm(axis) > 1e-9:
                twist = np.radians(HELPER_TWIST_DEG) * np.sin(phase + len(Q))
                seg = seg * Rotation.from_rotvec(twist[:, None] * axis / np.linalg.norm(axis))
            if t_pose_frame:
                seg = Rotation.concatenate([Rotation.identity(), seg[1:]]) if j.helper else seg
        bone = (kids[j.name][0].at - j.at) if kids[j.name] else (
            j.at - joints[index[j.parent]].at if j.parent else np.array([0.0, 0, 1]))
        m = _bone_frame(world_turn.apply(bone), rng) if turned else Rotation.identity()
        M.append(m)
        Q.append(world_turn * seg * world_turn.inv() * m)

    X = {j.name: world_turn.apply(j.at) / rig.unit for j in joints}
    offsets = np.array([M[index[j.parent]].inv().apply(X[j.name] - X[j.parent]) if j.parent else X[j.name]
                        for j in joints])
    channels, columns = [], []
    rot_channels = tuple(f"{a}rotation" for a in rig.rotation_order)
    for k, j in enumerate(joints):
        local = Q[k] if j.parent is None else Q[index[j.parent]].inv() * Q[k]
        cols = []
        moves = j.parent is None or (j.segment == "Pelvis" and joints[index[j.parent]].segment is None)
        if moves:
            here = world_turn.apply(pelvis) / rig.unit if j.segment is not None else np.tile(X[j.name], (T, 1))
            cols.append(here if j.parent is None else Q[index[j.parent]].inv().apply(here - X[j.parent]))
        cols.append(local.as_euler(rig.rotation_order, degrees=True))
        channels.append((("Xposition", "Yposition", "Zposition") if moves else ()) + rot_channels)
        columns.append(np.hstack(cols))
    ends = [(k, M[k].inv().apply(world_turn.apply(j.at - joints[index[j.parent]].at)) * 0.3 / rig.unit)
            for k, j in enumerate(joints) if not kids[j.name] and j.parent]
    data = BvhData(path=str(path), joint_names=rig.names(), parents=[index[j.parent] if j.parent else -1 for j in joints],
                   offsets=offsets, channels=channels, end_sites=ends, frame_time=1.0 / clip.fps,
                   values=np.hstack(columns))
    return write_bvh(path, data)
