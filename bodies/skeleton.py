"""The 24-joint SMPL skeleton: names, tree, which Anny bones make each segment, and per-joint
hinge axes, limits and motor/joint constants.

World frame (Anny's and our simulation's): +Z up, the body faces -Y, its left is +X, metres.
SMPL's canonical frame (+Y up, faces +Z, left +X) maps onto it by a +90 deg rotation about X.
Every body frame is aligned with the world in the T-pose, so each joint is three world-aligned
hinges; the hinge order per joint is chosen so that the Euler singularity (middle angle at
+-90 deg) lies away from the poses people use (see ``HINGE_ORDER``).
"""
from __future__ import annotations

import numpy as np

JOINTS: tuple[str, ...] = (
    "Pelvis", "L_Hip", "R_Hip", "Spine1", "L_Knee", "R_Knee", "Spine2", "L_Ankle", "R_Ankle",
    "Spine3", "L_Toe", "R_Toe", "Neck", "L_Collar", "R_Collar", "Head", "L_Shoulder",
    "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist", "L_Hand", "R_Hand",
)
"""SMPL's 24 joints in SMPL's order; a segment (body) carries its joint's name."""

PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
)
"""SMPL's kinematic tree: PARENTS[i] is the index of joint i's parent (-1 for the root)."""

FOOT_CONTACT_GEOMS: tuple[str, ...] = ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")
"""The foot segments whose floor contact the model reports in a sensor each (``floor_<name>``,
the number of contacts found), which the foot residual forces are gated by."""

JOINT_INDEX = {name: i for i, name in enumerate(JOINTS)}
ACTUATED_JOINTS: tuple[str, ...] = JOINTS[1:]
"""Every joint but the free root carries three motorised hinges: 23 x 3 = 69."""


def children(joint: str) -> list[str]:
    """Names of the joints whose parent is ``joint``."""
    i = JOINT_INDEX[joint]
    return [JOINTS[c] for c, p in enumerate(PARENTS) if p == i]


def mirror_name(name: str) -> str:
    """L_X <-> R_X; names without a side are their own mirror."""
    if name.startswith("L_"):
        return "R_" + name[2:]
    if name.startswith("R_"):
        return "L_" + name[2:]
    return name


def _side(bones: list[str], side: str) -> list[str]:
    return [f"{b}.{side}" for b in bones]


_TOES = [f"toe{t}-{k}" for t in range(1, 6) for k in range(1, 4) if not (t == 1 and k == 3)]
_THUMB = ["finger1-1", "finger1-2", "finger1-3"]
_FINGERS = [f"finger{f}-{k}" for f in range(2, 6) for k in range(1, 4)]
_METACARPALS = [f"metacarpal{m}" for m in range(1, 5)]

ANNY_BONES: dict[str, list[str]] = {
    "Pelvis": ["root", "pelvis.L", "pelvis.R", "spine05"],
    "Spine1": ["spine04", "spine03"],
    "Spine2": ["spine02"],
    "Spine3": ["spine01"],
    "Neck": ["neck01", "neck02", "neck03"],
    "Head": ["head", "eye.L", "eye.R"],
}
"""Anny's 104 bones grouped into the 24 segments (the scapula bone ``shoulder01`` goes with the
collar, the thumb and metacarpals with the palm, the four fingers with SMPL's Hand)."""
for _s in ("L", "R"):
    ANNY_BONES.update({
        f"{_s}_Hip": _side(["upperleg01", "upperleg02"], _s),
        f"{_s}_Knee": _side(["lowerleg01", "lowerleg02"], _s),
        f"{_s}_Ankle": _side(["foot"], _s),
        f"{_s}_Toe": _side(_TOES, _s),
        f"{_s}_Collar": _side(["clavicle", "shoulder01"], _s),
        f"{_s}_Shoulder": _side(["upperarm01", "upperarm02"], _s),
        f"{_s}_Elbow": _side(["lowerarm01", "lowerarm02"], _s),
        f"{_s}_Wrist": _side(["wrist"] + _THUMB + _METACARPALS, _s),
        f"{_s}_Hand": _side(_FINGERS, _s),
    })

JOINT_ANCHORS: dict[str, list[str]] = {
    "Pelvis": ["root"], "Spine1": ["spine04"], "Spine2": ["spine02"], "Spine3": ["spine01"],
    "Neck": ["neck01"], "Head": ["head"],
}
"""Each joint's position is the mean of these Anny bone heads (the knuckles for Hand, the
metatarsophalangeal joints for Toe)."""
for _s in ("L", "R"):
    JOINT_ANCHORS.update({
        f"{_s}_Hip": [f"upperleg01.{_s}"], f"{_s}_Knee": [f"lowerleg01.{_s}"],
        f"{_s}_Ankle": [f"foot.{_s}"], f"{_s}_Toe": [f"toe{t}-1.{_s}" for t in range(1, 6)],
        f"{_s}_Collar": [f"clavicle.{_s}"], f"{_s}_Shoulder": [f"upperarm01.{_s}"],
        f"{_s}_Elbow": [f"lowerarm01.{_s}"], f"{_s}_Wrist": [f"wrist.{_s}"],
        f"{_s}_Hand": [f"finger{f}-1.{_s}" for f in range(2, 6)],
    })

ARM_CHAINS: dict[str, tuple[str, ...]] = {
    side: tuple(f"{side}_{j}" for j in ("Shoulder", "Elbow", "Wrist", "Hand")) for side in "LR"
}
"""Segments rotated rigidly, joint by joint, from Anny's A-pose into the T-pose."""

# Hinge order and limits, written for the left side and the midline in degrees, world axes
# (x: the body's left, y: backwards, z: up). Signs, checked by hand:
#   +x at knee/ankle/toe flexes (foot or toes move back/down); +x at hip swings the leg back;
#   +x at spine/neck/head bends forward; left shoulder +y lowers the arm, -z swings it forward;
#   left elbow -z flexes (forearm forward); left wrist +y flexes the palm down.
# Ranges are human (a trained dancer's or acrobat's where the mocap needs it): the knee allows
# 5 deg of the usual hyperextension; the wrist's twist is the forearm's pronation/supination,
# which rigid segments put at the wrist (as the ASF and CMU skeletons do).
# The middle hinge is one whose range stays well inside +-90 deg (a knee's or hip's twist, an
# ankle's roll), so the Euler singularity (middle angle +-90) lies outside the joint's range;
# only the shoulder, whose range covers most of the sphere, cannot avoid it: there the twist
# comes last and the singular pose is the arm pointing straight forward or back.
_LIMITS_LEFT_AND_MID: dict[str, tuple[str, dict[str, tuple[float, float]]]] = {
    "L_Hip": ("xzy", {"x": (-150, 50), "y": (-110, 35), "z": (-60, 60)}),
    "L_Knee": ("xyz", {"x": (-5, 160), "y": (-10, 10), "z": (-25, 25)}),
    "L_Ankle": ("xyz", {"x": (-50, 60), "y": (-35, 45), "z": (-45, 45)}),
    "L_Toe": ("xyz", {"x": (-60, 50), "y": (-10, 10), "z": (-20, 20)}),
    "Spine1": ("xyz", {"x": (-45, 75), "y": (-40, 40), "z": (-40, 40)}),
    "Spine2": ("xyz", {"x": (-45, 75), "y": (-40, 40), "z": (-40, 40)}),
    "Spine3": ("xyz", {"x": (-45, 75), "y": (-40, 40), "z": (-40, 40)}),
    "Neck": ("xyz", {"x": (-50, 60), "y": (-45, 45), "z": (-80, 80)}),
    "Head": ("xyz", {"x": (-45, 60), "y": (-40, 40), "z": (-50, 50)}),
    "L_Collar": ("yzx", {"x": (-15, 15), "y": (-35, 15), "z": (-30, 25)}),
    "L_Shoulder": ("yzx", {"x": (-135, 100), "y": (-120, 140), "z": (-135, 70)}),
    "L_Elbow": ("zyx", {"x": (-90, 90), "y": (-10, 10), "z": (-160, 0)}),
    "L_Wrist": ("xzy", {"x": (-90, 90), "y": (-70, 80), "z": (-35, 35)}),
    "L_Hand": ("yzx", {"x": (-30, 30), "y": (-70, 90), "z": (-30, 30)}),
}


def _mirror_limits(limits: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """Reflecting x -> -x keeps rotations about x and negates those about y and z."""
    out = {"x": limits["x"]}
    for axis in ("y", "z"):
        lo, hi = limits[axis]
        out[axis] = (-hi, -lo)
    return out


HINGE_ORDER: dict[str, str] = {}
"""Per joint, the order of its three hinges (intrinsic rotations in XML order)."""
JOINT_LIMITS_DEG: dict[str, dict[str, tuple[float, float]]] = {}
"""Per joint and axis, (low, high) in degrees."""
for _name, (_order, _lim) in _LIMITS_LEFT_AND_MID.items():
    HINGE_ORDER[_name], JOINT_LIMITS_DEG[_name] = _order, _lim
    if _name.startswith("L_"):
        HINGE_ORDER[mirror_name(_name)] = _order
        JOINT_LIMITS_DEG[mirror_name(_name)] = _mirror_limits(_lim)
assert set(HINGE_ORDER) == set(ACTUATED_JOINTS)

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def hinge_names(joint: str) -> list[str]:
    """MJCF joint names of ``joint``'s hinges, in XML order, e.g. ``L_Knee_x``."""
    return [f"{joint}_{a}" for a in HINGE_ORDER[joint]]


def _by_group(values: dict[str, float]) -> dict[str, float]:
    out = {}
    for joint in ACTUATED_JOINTS:
        group = joint[2:] if joint[:2] in ("L_", "R_") else joint
        out[joint] = values[group]
    return out


BASE_GEAR = _by_group({
    "Hip": 300.0, "Knee": 300.0, "Ankle": 200.0, "Toe": 60.0,
    "Spine1": 300.0, "Spine2": 300.0, "Spine3": 300.0, "Neck": 120.0, "Head": 60.0,
    "Collar": 150.0, "Shoulder": 150.0, "Elbow": 120.0, "Wrist": 60.0, "Hand": 30.0,
})
"""Motor gear of the base body, N*m per unit control (|ctrl| <= 1): human peak torques,
hip/knee/spine 300 N*m; the design's gear field scales these."""

ARMATURE = _by_group({
    "Hip": 0.1, "Knee": 0.1, "Ankle": 0.1, "Toe": 0.1, "Spine1": 0.1, "Spine2": 0.1,
    "Spine3": 0.1, "Neck": 0.1, "Head": 0.1, "Collar": 0.1, "Shoulder": 0.1, "Elbow": 0.1,
    "Wrist": 0.1, "Hand": 0.1,
})
"""Rotor inertia per hinge, kg*m^2: at least 0.1, so that random full-strength torques stay
stable at dt = 1/450 s on the lightest segments (hands, toes)."""

DAMPING = _by_group({
    "Hip": 5.0, "Knee": 5.0, "Ankle": 3.0, "Toe": 1.0, "Spine1": 5.0, "Spine2": 5.0,
    "Spine3": 5.0, "Neck": 2.0, "Head": 2.0, "Collar": 2.0, "Shoulder": 3.0, "Elbow": 2.0,
    "Wrist": 1.0, "Hand": 1.0,
})
"""Passive joint damping per hinge, N*m*s/rad (integrated implicitly)."""


ARMS_DOWN_POSE: dict[str, float] = {"L_Shoulder_y": 1.3, "R_Shoulder_y": -1.3}
"""The second rest pose, arms relaxed at the sides (75 deg below horizontal), hinge -> rad.
Convex hulls of the armpit overlap the chest there, as soft tissue does; segment pairs that
interpenetrate in it or in the T-pose are excluded from self-contact."""


def limits_rad(joint: str) -> dict[str, tuple[float, float]]:
    """Per-axis (low, high) limits of ``joint`` in radians."""
    return {a: (np.deg2rad(lo), np.deg2rad(hi)) for a, (lo, hi) in JOINT_LIMITS_DEG[joint].items()}
