"""A BVH file's skeleton interpreted: ``read_bvh`` reads a BVH file into a ``SourceMotion``.

``parse_bvh`` (``controller.motion.formats.bvh_file``) reads the file's grammar; here the parsed
skeleton is given meaning:
  * ``find_joint_map`` finds the SMPL joints in the file's joint names and tree (sides, helper
    bones, knees, elbows, head by name; the rest from the tree). The rig family
    (``controller.motion.formats.rigs``: Mixamo, HumanIK/MotionBuilder/Rokoko, Character
    Creator/iClone, Unreal, Blender Rigify, Daz, 3ds Max, CMU) only adds a prefix to drop or
    a name to read otherwise; twist, roll and share bones, fingers and toes are never mapped
    and fold into their segments: a helper bone inside the chain (Daz's ``lThighBend >
    lThighTwist > lShin``) gives the segment its rotation where it carries the segment's twist
    (``fold_chain_helpers``). A rig lacking a leg or the hips fails naming the SMPL segments
    it could not find;
  * the world rotation of joint j is the product of the locals down the chain
    (``chain_globals``) and the zero-rotation pose is the file's rest;
  * when that zero pose is not a standing human (rest frames turned onto the bones, as Maya,
    MotionBuilder and iClone bake them) the rest is a T-pose frame the file carries, else our
    T-pose laid out on the bones' offsets, and the up axis (Y or Z, either sign, or X) from that
    rest (``controller.motion.rest_pose.stand``, which records how in ``rest_pose``);
  * the length unit (m, cm, mm, inches, CMU's) is inferred from the skeleton's size (a
    stature estimate from the leg's bone lengths, see ``LEG_TO_STATURE``), whatever the pose;
  * a lone T-pose frame 0 that some CMU conversions carry, and the bind frame (the T-pose rest
    itself) that exports put first, are dropped (``reference_frame_jump``).

This module is the BVH reader's public API: ``BvhData``, ``parse_bvh`` and ``write_bvh`` are
importable from here too.
"""
from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from bodies.skeleton import JOINTS
from controller.motion.formats.bvh_file import BvhData, JointTree, parse_bvh, write_bvh
from controller.motion.formats.rigs import HELPER_WORDS, RigFamily, identify_rig
from controller.motion.rest_pose import pose_angles, stand
from controller.motion.source import MotionFormatError, SourceMotion, chain_globals, source_fk

__all__ = ["CMU_UNIT", "HEIGHT_RANGE_M", "LEG_TO_STATURE", "REQUIRED_JOINTS", "UNIT_CANDIDATES", "BvhData",
           "bvh_to_source", "chain_helpers", "find_joint_map", "fold_chain_helpers", "leg_length", "parse_bvh", "read_bvh",
           "reference_frame_jump", "rest_height", "write_bvh"]

CMU_UNIT = 0.056444
"""Metres per CMU BVH length unit (the ASF's inch/0.45, per the CMU FAQ)."""

UNIT_CANDIDATES: tuple[tuple[float, str], ...] = (
    (1.0, "metres"), (0.01, "centimetres"), (0.001, "millimetres"), (0.0254, "inches"),
    (CMU_UNIT, "CMU units (x0.056444)"),
)
"""Metres per file unit that ``read_bvh`` chooses between when no ``scale`` is given."""

HEIGHT_RANGE_M = (1.4, 2.0)
"""A standing adult's height, metres."""

LEG_TO_STATURE = 0.49
"""Hip-knee-ankle length / standing height of an adult (SMPL's and our default body's 0.49).
The unit is chosen by this stature estimate rather than by the rest pose's extent: skeletons
miss the soles and often the head top, and CMU's BVH drops the thorax length (its rest
extent falls well short of the performer's height), while bone lengths ignore an A-pose's
splay."""


REQUIRED_JOINTS = ("Pelvis", "L_Hip", "R_Hip", "L_Knee", "L_Ankle")
"""SMPL joints a skeleton must have to be retargeted (the pelvis path, the leg that scales it,
and the hips that give the body's left)."""


# ------------------------------------------------------------------------------------ joint map

_NAME_PREFIXES = {"mixamorig", "bip", "bip01", "bip001", "character1"}
_SIDE_WORDS = {"l": "L", "left": "L", "r": "R", "right": "R"}
# body words that may follow a bare one-letter side in an all-lowercase name ("lhand", "rfoot")
_SIDED_WORDS = {"hand", "foot", "hip", "thigh", "shin", "knee", "ankle", "toe", "toes", "shoulder",
                "collar", "clavicle", "elbow", "wrist", "arm", "forearm", "leg", "upleg", "femur",
                "tibia", "humerus", "radius", "fingers", "thumb", "hipjoint", "shldr", "buttock"}


def _side_and_base(name: str, rig: RigFamily | None = None) -> tuple[str | None, str]:
    """("L" | "R" | None, the lower-case rest of the name): the rig family's prefix and alias
    applied (``CC_Base_L_Thigh`` -> ``L_Thigh``, Rigify's ``spine.006`` -> ``head``), a
    namespace (``mixamorig:``) and rig prefixes dropped, camelCase and separators split words,
    and a word "l"/"left"/"r"/"right" is the side (``LHipJoint``, ``lThigh``, ``LeftUpLeg``,
    ``thigh_l``, ``thigh.L``, ``Bip01 L Foot``)."""
    if rig is not None:
        name = rig.read_as(name)
    name = re.split(r"[:|]", name)[-1]
    words = []
    for part in re.split(r"[\s_.\-]+", name):
        words += [w.lower() for w in re.findall(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+", part)]
    words = [w for w in words if w not in _NAME_PREFIXES]
    sides = [_SIDE_WORDS[w] for w in words if w in _SIDE_WORDS]
    base = "".join(w for w in words if w not in _SIDE_WORDS)
    if sides:
        return sides[0], base
    if len(base) > 1 and base[0] in "lr" and base[1:] in _SIDED_WORDS:
        return base[0].upper(), base[1:]
    return None, base


def _is_twist(b: str) -> bool:
    """A helper bone (``HELPER_WORDS``: twist, roll, share, corrective): never mapped."""
    return any(w in b for w in HELPER_WORDS)


def _is_knee(b: str) -> bool:
    return not _is_twist(b) and (b == "leg" or any(
        k in b for k in ("knee", "shin", "calf", "lowerleg", "lowleg", "tibia", "crus")))


def _is_elbow(b: str) -> bool:
    return not _is_twist(b) and any(k in b for k in ("forearm", "elbow", "lowerarm", "lowarm", "radius"))


def _is_head(b: str) -> bool:
    return b == "head" or (b.startswith("head") and not any(k in b for k in ("end", "top", "nub", "site")))


def _first(candidates: list[int], test) -> int | None:
    return next((c for c in candidates if test(c)), None)


def _wrist_at_finger_base(jidx: dict[str, int], data: "BvhData") -> dict[str, int]:
    """CMU's BVH (converted from Acclaim) splits the wrist: ``LeftHand`` carries only the
    forearm's twist, and a joint at the same point below it (``LeftFingerBase``, Acclaim's
    ``lhand``) the wrist's flexion and deviation. SMPL's wrist plays that second joint, whose
    global rotation holds both; the wrist's hinges put the twist first."""
    out = dict(jidx)
    rest = data.rest_positions()
    for side in "LR":
        wrist, hand = out.get(f"{side}_Wrist"), out.get(f"{side}_Hand")
        if wrist is None or hand is None:
            continue
        j, chain = hand, []
        while j >= 0 and j != wrist:
            chain.append(j)
            j = data.parents[j]
        if j != wrist:
            continue
        for k in reversed(chain[1:]):  # joints strictly between wrist and hand, top first
            if np.linalg.norm(rest[k] - rest[wrist]) < 1e-9:
                out[f"{side}_Wrist"] = k
    return out


def find_joint_map(names: list[str], parents: list[int]) -> dict[str, int]:
    """SMPL joint name -> index of the source joint at the same anatomical place.

    Names find only the knees, elbows and head (and sides), read through the rig family's
    prefix and aliases (``controller.motion.formats.rigs``); helper bones (twist, roll, share)
    are never picked; the rest follows from the tree, so one rule covers CMU's MotionBuilder
    and 3ds Max namings, the Second-Life/Poser skeleton, Mixamo, HumanIK, Rokoko, Character
    Creator, Unreal, Rigify and Daz: hip/shoulder = the nearest same-side ancestor of knee/elbow that is not a twist bone,
    collar = the same-side ancestor above the shoulder, ankle/wrist/toe = the shallowest
    descendant named foot|ankle / hand|wrist / toe|ball (else the only child), SMPL's hand = the
    wrist's middle, else index, else finger joint; chest = the branch point of collars and head,
    pelvis = the branch point of the hips and chest (without arms: the head's parent is the
    chest), Spine1..3 = the joints from pelvis to chest
    (first, middle, last), neck = the first joint from chest towards the head."""
    tree = JointTree(parents)
    rig = identify_rig(names)
    info = [_side_and_base(n, rig) for n in names]
    base = [b for _, b in info]
    out: dict[str, int] = {}
    for side in ("L", "R"):
        sided = [j for j, (s, _) in enumerate(info) if s == side]
        order = sorted(sided, key=lambda j: tree.depth[j])

        def upper(j: int) -> list[int]:  # same-side, non-twist ancestors, nearest first
            chain = []
            for a in tree.ancestors(j):
                if info[a][0] != side:
                    break
                if not _is_twist(base[a]):
                    chain.append(a)
            return chain

        def only_child(j: int) -> int | None:
            kids = tree.children[j]
            return kids[0] if len(kids) == 1 else None

        def named_below(j: int, *keys: str) -> int | None:  # shallowest named descendant, else the only child
            found = _first(tree.descendants(j), lambda k: not _is_twist(base[k])
                           and any(key in base[k] for key in keys))
            return only_child(j) if found is None else found

        knee = _first(order, lambda j: _is_knee(base[j]))
        if knee is not None:
            out[f"{side}_Knee"] = knee
            if chain := upper(knee):
                out[f"{side}_Hip"] = chain[0]
            ankle = named_below(knee, "foot", "ankle")
            if ankle is not None:
                out[f"{side}_Ankle"] = ankle
                toe = named_below(ankle, "toe", "ball")
                if toe is not None:
                    out[f"{side}_Toe"] = toe
        elbow = _first(order, lambda j: _is_elbow(base[j]))
        if elbow is not None:
            out[f"{side}_Elbow"] = elbow
            chain = upper(elbow)
            if chain:
                out[f"{side}_Shoulder"] = chain[0]
            if len(chain) > 1:
                out[f"{side}_Collar"] = chain[1]
            wrist = named_below(elbow, "hand", "wrist")
            if wrist is not None:
                out[f"{side}_Wrist"] = wrist
                fingers = [j for j in tree.descendants(wrist) if "thumb" not in base[j]]
                hand = next((h for key in ("mid", "index", "finger")
                             if (h := _first(fingers, lambda j: key in base[j])) is not None),
                            None)
                if hand is None:
                    kids = [c for c in tree.children[wrist] if "thumb" not in base[c]]
                    hand = kids[0] if len(kids) == 1 else None
                if hand is not None:
                    out[f"{side}_Hand"] = hand
    head = _first(sorted(range(len(names)), key=lambda j: tree.depth[j]), lambda j: _is_head(base[j]))
    if head is not None:
        out["Head"] = head
    tops = [out.get(f"{s}_Collar", out.get(f"{s}_Shoulder")) for s in ("L", "R")] + [head]
    tops = [t for t in tops if t is not None]
    chest = tree.lca(tops) if len(tops) >= 2 else None
    if chest is None and head is not None and parents[head] >= 0:
        chest = parents[head]  # no arms to branch from: the joint below the head
    legs = [out[h] for h in ("L_Hip", "R_Hip") if h in out]
    if legs:
        pelvis = tree.lca(legs + ([chest] if chest is not None else []))
        out["Pelvis"] = pelvis
        if chest is not None and chest != pelvis:
            spine = [j for j in tree.path(pelvis, chest) if not _is_twist(base[j])]
            picks = {1: ("Spine3",), 2: ("Spine1", "Spine3")}.get(len(spine), ("Spine1", "Spine2", "Spine3"))
            where = {1: [0], 2: [0, -1]}.get(len(spine), [0, round((len(spine) - 1) / 2), -1])
            out.update({smpl: spine[k] for smpl, k in zip(picks, where)})
            if head is not None and (neck := tree.path(chest, head)[:-1]):
                out["Neck"] = neck[0]
    return out


# -------------------------------------------------------------------------------- SourceMotion

def _choose_scale(height_units: float) -> tuple[float, str, bool]:
    """(metres per unit, its name, whether the height is in ``HEIGHT_RANGE_M``): the candidate
    unit putting the stature nearest the range (log distance; neighbouring candidates differ by
    more than the range's 1.43x, so at most one falls inside)."""
    lo, hi = HEIGHT_RANGE_M

    def miss(s: float) -> float:
        h = height_units * s
        return max(np.log(lo / h), np.log(h / hi), 0.0)

    s, name = min(UNIT_CANDIDATES, key=lambda c: miss(c[0]))
    return s, name, miss(s) == 0.0


def leg_length(data: BvhData, jidx: dict[str, int]) -> float:
    """Left hip-knee-ankle bone lengths, file units (pose-independent)."""
    rest = data.rest_positions()
    h, k, a = (rest[jidx[n]] for n in ("L_Hip", "L_Knee", "L_Ankle"))
    return float(np.linalg.norm(k - h) + np.linalg.norm(a - k))


def rest_height(data: BvhData, up_axis: str) -> float:
    """The rest pose's extent along the up axis (joints and End Sites), file units: a
    standing-height proxy (soles to head top where the skeleton has a head End Site)."""
    k = "xyz".index(up_axis)
    pts = np.vstack([data.rest_positions(), data.end_site_rest_positions()])
    return float(np.ptp(pts[:, k]))


def bvh_to_source(data: BvhData, *, scale: float | None = None,
                  keep_reference_frame: bool = False) -> SourceMotion:
    """The contract's SourceMotion (metres, world-frame rotations from the rest pose) for a
    parsed BVH. ``scale``: metres per file unit (None: inferred from the skeleton's size).
    ``keep_reference_frame``: keep a frame 0 that is a T-pose jump away from the motion (see
    ``reference_frame_jump``), which is otherwise dropped with a warning."""
    path = data.path
    warns: list[str] = []
    if data.n_frames == 0:
        raise MotionFormatError(path, "no frames ('Frames: 0')")
    jidx = _wrist_at_finger_base(find_joint_map(data.joint_names, data.parents), data)
    missing = [k for k in REQUIRED_JOINTS if k not in jidx]
    if missing:
        rig = identify_rig(data.joint_names)
        others = [k for k in JOINTS if k not in jidx and k not in missing]
        raise MotionFormatError(
            path, f"unknown skeleton{f' ({rig.name} names)' if rig else ''}: no joint found for "
                  f"SMPL's {', '.join(missing)}"
                  + (f" (nor for {', '.join(others)})" if others else "")
                  + f"; joints: {', '.join(data.joint_names)}")
    rest_all = data.rest_positions()
    if scale is None:
        stature = leg_length(data, jidx) / LEG_TO_STATURE
        if stature <= 0:
            raise MotionFormatError(path, "the rest skeleton's left leg has no length")
        scale, unit, plausible = _choose_scale(stature)
        if not plausible:
            warns.append(f"unit guessed: a stature of {stature:.4g} file units (leg / "
                         f"{LEG_TO_STATURE}) is outside {HEIGHT_RANGE_M[0]}-{HEIGHT_RANGE_M[1]} m "
                         f"in every candidate unit; assumed {unit} ({stature * scale:.2f} m tall)")
    elif not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale {scale!r} must be a positive number of metres per file unit")

    # Everything is computed on the whole tree, then cut to the pelvis's subtree (a file may
    # carry a "Reference" joint above the hips; its motion is folded into the pelvis).
    glob = fold_chain_helpers(chain_globals(data.local_rotations(), data.parents), data, jidx)
    trans = data.local_translations()
    pelvis = jidx["Pelvis"]
    tree = JointTree(data.parents)
    chain = [pelvis] + tree.ancestors(pelvis)
    root_pos = trans[:, chain[-1]].copy()
    for j in reversed(chain[:-1]):  # FK down the chain above the pelvis
        root_pos += Rotation.from_quat(glob[:, data.parents[j]]).apply(trans[:, j])
    keep = [pelvis] + tree.descendants(pelvis)
    keep.sort()  # the pelvis subtree keeps the file's parent-before-child order
    if len(keep) < len(data.joint_names):
        dropped = [data.joint_names[j] for j in range(len(data.joint_names)) if j not in set(keep)]
        warns.append(f"joints outside the pelvis's subtree dropped: {', '.join(dropped)}")
    new = {old: k for k, old in enumerate(keep)}
    parents = [-1] + [new[data.parents[j]] for j in keep[1:]]

    # Position channels below the pelvis would change bone lengths, which the contract fixes.
    moved = [data.joint_names[j] for j in keep[1:]
             if np.abs(trans[:, j] - data.offsets[j]).max() * scale > 1e-3]
    if moved:
        warns.append(f"translation channels of {', '.join(moved)} ignored (bone lengths fixed at the OFFSETs)")

    # End Sites ride along as leaf joints until the rest is settled (the side check uses the
    # feet's), then are cut off.
    ends = [(new[j], off) for j, off in data.end_sites if j in new]
    names = [data.joint_names[j] for j in keep]
    n_joints = len(names)
    end_names = [f"{names[j]} End Site {k}" for k, (j, _) in enumerate(ends)]
    rest = rest_all[keep] * scale
    ends_rest = np.array([rest[j] + off * scale for j, off in ends]).reshape(-1, 3)
    glob = np.ascontiguousarray(glob[:, keep])
    ends_glob = glob[:, [j for j, _ in ends]].reshape(glob.shape[0], -1, 4)
    motion = SourceMotion(
        name=Path(path).stem, path=path, fmt="bvh", fps=data.fps, joint_names=names + end_names,
        parents=parents + [j for j, _ in ends], rest_positions=np.vstack([rest, ends_rest]),
        global_rotations=np.concatenate([glob, ends_glob], axis=1), root_positions=root_pos * scale,
        up_axis="y", joint_map={smpl: data.joint_names[j] for smpl, j in jidx.items() if j in new},
        warnings=warns, fps_from="header",
    ).validate()
    motion = stand(motion)
    _check_sides(motion, jidx, {names[j]: n_joints + k for k, (j, _) in enumerate(ends)}, data)
    motion = replace(motion, joint_names=names, parents=parents,
                     rest_positions=motion.rest_positions[:n_joints].copy(),
                     global_rotations=np.ascontiguousarray(motion.global_rotations[:, :n_joints]))
    jump = reference_frame_jump(source_fk(motion), at_rest=_starts_at_rest(motion))
    warns = motion.warnings
    if jump is not None:
        if keep_reference_frame:
            warns.append(f"frame 0 looks like a reference pose: joints jump {jump:.2f} m to frame 1")
        else:
            warns.append(f"frame 0 dropped: a reference pose, joints jump {jump:.2f} m to frame 1")
            motion.global_rotations = motion.global_rotations[1:].copy()
            motion.root_positions = motion.root_positions[1:].copy()
    return motion


def chain_helpers(data: BvhData, jidx: dict[str, int]) -> dict[int, tuple[list[int], int]]:
    """Mapped joint -> (the helper bones inside its segment, top first, the next mapped joint)
    (Daz's ``lThighBend > lThighTwist > lShin``: the hip's ``([lThighTwist], lShin)``): from the
    mapped joint down, while the only child leading to a mapped joint (its subtree holds one)
    is an unmapped helper bone (``HELPER_WORDS``). Helper bones hung off a limb beside the next
    joint (CC_Base's, Unreal's twist leaves) lead to none and are not listed; neither is a
    segment that branches."""
    tree = JointTree(data.parents)
    rig = identify_rig(data.joint_names)
    mapped = set(jidx.values())
    leads = [j in mapped or any(d in mapped for d in tree.descendants(j)) for j in range(len(data.parents))]
    out: dict[int, tuple[list[int], int]] = {}
    for m in sorted(mapped):
        c, chain = m, []
        while True:
            branches = [k for k in tree.children[c] if leads[k]]
            if len(branches) != 1:
                break
            if branches[0] in mapped:
                if chain:
                    out[m] = (chain, branches[0])
                break
            if not _is_twist(_side_and_base(data.joint_names[branches[0]], rig)[1]):
                break
            c = branches[0]
            chain.append(c)
    return out


def _twist_deg(rel: Rotation, axis: np.ndarray) -> np.ndarray:
    """(T,) |angle| of each rotation's twist about ``axis`` (swing-twist split), degrees."""
    q = rel.as_quat()
    along = q[:, :3] @ (axis / np.linalg.norm(axis))
    return np.degrees(np.abs(2.0 * np.arctan2(np.abs(along), np.abs(q[:, 3]))))


def fold_chain_helpers(glob: np.ndarray, data: BvhData, jidx: dict[str, int]) -> np.ndarray:
    """(T, J, 4) world rotations with each mapped joint's taken from the bone of its segment
    that carries the segment's twist (``chain_helpers``): a helper bone inside the chain either
    carries it (Daz: the bend bone's twist is locked, the twist bone below turns the segment
    about its bone) or is a skinning aid whose extra twist the next joint undoes. Which one
    shows in the next joint: the segment's rotation is the candidate (the mapped bone, or a
    helper, i.e. the product of the locals down to it) relative to which the next joint's
    rotation twists least about the segment's bone, mean over the clip (knees and elbows are
    hinges, the wrist twists little). Else the twist would land on the next joint, whose
    limits clip it. The next joint's world rotation is unchanged, and its position still
    follows from the OFFSETs of the joint and its helpers added up, turned by the segment's
    rotation (exact for a twist about the bone, as helper bones turn)."""
    folds = chain_helpers(data, jidx)
    if not folds:
        return glob
    rest = data.rest_positions()
    out = glob.copy()
    for m, (chain, k) in folds.items():
        axis = rest[k] - rest[m]
        if np.linalg.norm(axis) < 1e-12:
            continue
        child = Rotation.from_quat(glob[:, k])
        cost = [float(_twist_deg(Rotation.from_quat(glob[:, c]).inv() * child, axis).mean())
                for c in [m] + chain]
        best = ([m] + chain)[int(np.argmin(cost))]
        out[:, m] = glob[:, best]
    return out


def reference_frame_jump(positions: np.ndarray, *, at_rest: bool = False) -> float | None:
    """The largest joint displacement from frame 0 to frame 1 (metres) when frame 0 alone is not
    part of the motion, else None. cgspeed-style CMU BVHs start with a T-pose
    "characterisation" frame (root rotation 0, round limb angles) at frame 1's root position:
    joints then move further in that one step than in ordinary frames (> 4x the 99th
    percentile and > 5 cm) while the next step is ordinary (a blend-in over several frames,
    as the salsa files start with, is motion and stays). ``at_rest``: frame 0 is the rig's
    T-pose rest itself (``_starts_at_rest``: the bind frame that exports put first); then the
    jump alone marks it, however fast the take's own first steps are."""
    if positions.shape[0] < 3:
        return None
    step = np.linalg.norm(np.diff(positions, axis=0), axis=2).max(axis=1)  # (T-1,) metres
    typical = float(np.percentile(step[1:], 99))
    isolated = at_rest or step[1] <= 2.0 * typical
    return float(step[0]) if isolated and step[0] > max(4.0 * typical, 0.05) else None


AT_REST_DEG = 0.5
"""Frame 0 is the rest when every joint's rotation relative to the pelvis is within this of
the rest's (a bind frame holds it exactly; a take's own frame is never that still)."""


def _starts_at_rest(motion: SourceMotion) -> bool:
    """Whether frame 0 of the (standing, End Sites cut) ``motion`` is its rest pose, up to the
    pelvis's heading, and that rest is a T-pose: the zero pose (world-aligned rest frames) or
    the T-pose frame 0 that ``stand`` took the rest from. A bind frame, which the take's own
    motion never repeats to the half degree (``AT_REST_DEG``)."""
    record = motion.rest_pose or {}
    if not (record.get("source") == "zero pose"
            or (record.get("source") == "t-pose frame" and record.get("frame") == 0)):
        return False
    index = {n: k for k, n in enumerate(motion.joint_names)}
    joints = {smpl: index[src] for smpl, src in motion.joint_map.items() if src in index}
    if not pose_angles(motion.rest_positions[None], joints).t_pose()[0]:
        return False
    glob = Rotation.from_quat(motion.global_rotations[0])
    relative = glob[0].inv() * glob  # pelvis (column 0) to each joint, from the rest's
    return bool(np.degrees(relative.magnitude()).max() < AT_REST_DEG)


def _check_sides(motion: SourceMotion, jidx: dict[str, int], end_of: dict[str, int],
                 data: BvhData) -> None:
    """Warn when the names' left hip lies on the performer's right in the (standing) rest:
    left = up x forward, with forward from the ankles to the toes (or to the feet's End Sites,
    column ``end_of[ankle name]`` of ``motion``)."""
    rest = motion.rest_positions
    col = {n: k for k, n in enumerate(motion.joint_names)}
    tips = []
    for s in ("L", "R"):
        a, tip = jidx.get(f"{s}_Ankle"), jidx.get(f"{s}_Toe")
        if a is None:
            continue
        a_name = data.joint_names[a]
        t = col.get(data.joint_names[tip]) if tip is not None else end_of.get(a_name)
        if t is not None:
            tips.append(rest[t] - rest[col[a_name]])
    if not tips or "R_Hip" not in jidx:
        return
    upv = np.eye(3)["xyz".index(motion.up_axis)]
    fwd = np.mean(tips, axis=0)
    fwd -= upv * (fwd @ upv)
    left = np.cross(upv, fwd)
    hips = rest[col[data.joint_names[jidx["L_Hip"]]]] - rest[col[data.joint_names[jidx["R_Hip"]]]]
    if hips @ left < 0:
        motion.warnings.append("the joint named left lies on the performer's right (toes point the "
                               "other way, or a mirrored skeleton)")


def read_bvh(path: str | Path, *, scale: float | None = None,
             keep_reference_frame: bool = False) -> SourceMotion:
    """Read a BVH file into a SourceMotion in the file's own axes, metres, at the file's frame
    rate (1 / Frame Time). ``scale``: metres per file unit (None: inferred from the skeleton's
    size); a T-pose frame 0 is dropped unless ``keep_reference_frame``."""
    return bvh_to_source(parse_bvh(path), scale=scale, keep_reference_frame=keep_reference_frame)
