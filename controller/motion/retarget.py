"""Retargeting: a ``SourceMotion`` on its own skeleton -> a ``Clip`` on our 24-joint skeleton.

Assumed of the source: its rest pose (``SourceMotion.rest_positions``) is a standing human, legs
down from the hips, torso up, arms horizontal or lowered (a T-pose, an A-pose, a standing
frame), since A_root and every B_i below are read from it and our rest is the T-pose. Its
rotations are taken from that rest whatever the joints' own frames: a BVH whose zero-rotation
pose is not standing (rest frames turned onto the bones) comes here re-based on a T-pose or
standing frame of its own (``controller.motion.rest_pose.stand``).

Rest-pose alignment, joint by joint, on world-frame rotations:
  * W turns the source's world into ours (+Z up);
  * A_root turns our rest body frame (up +Z, left +X) into the source's rest body frame, found
    from its rest joints (up: pelvis -> neck, left: right hip -> left hip);
  * for a mapped joint i, B_i is the smallest rotation taking our rest bone direction (i to its
    nearest mapped descendant) onto the source's, seen in the source's rest body frame; our body's
    world rotation is then G_i(t) = D_i(t) A_root B_i with D_i(t) the source joint's rotation
    away from its rest pose. At the rest pose this reproduces the source's rest pose on our body;
  * joints the source lacks keep their parent's rotation (they stay at rest); source joints
    outside the map fold into their mapped ancestor, since D carries the whole chain above it;
  * the root path is the source pelvis, scaled by the ratio of leg lengths, started at x = y = 0
    and lowered or lifted until the body's lowest point over the clip touches z = 0.

A source on our own skeleton (``own_skeleton``: SMPL's 24 joint names and tree standing in the
T-pose, as ``evo-design export --bvh`` writes a found body's motion) needs no alignment: its
rotations from the T-pose are the clip's, A_root and every B_i the identity, whatever the
bone lengths of the body it was written for.
"""
from __future__ import annotations

import functools

import numpy as np
from scipy.spatial.transform import Rotation

from bodies import Design, Humanoid, build_humanoid
from bodies.skeleton import JOINTS, PARENTS, children
from controller.motion.clip import Clip, canonical_sign
from controller.motion.kinematics import ground, leg_length, limit_excess
from controller.motion.source import MotionFormatError, SourceMotion, source_fk

RETARGET_VERSION = 15
"""Bumped whenever the retargeting changes, so cached clips are re-imported."""

_PRIMARY_CHILD = {"Pelvis": "Spine1", "Spine3": "Neck"}
_UP_JOINTS = ("Neck", "Spine3", "Spine2", "Spine1", "Head")
_W = {"z": Rotation.identity(), "y": Rotation.from_euler("x", 90, degrees=True)}


@functools.lru_cache(maxsize=1)
def default_body() -> Humanoid:
    """The base design's humanoid: clips are stored for it."""
    return build_humanoid(Design.default())


def _chain_below(joint: str) -> list[str]:
    """Our joints below ``joint`` along its primary chain, nearest first."""
    out = []
    kids = children(joint)
    while kids:
        nxt = _PRIMARY_CHILD.get(joint, kids[0])
        out.append(nxt)
        joint, kids = nxt, children(nxt)
    return out


def _frame(up: np.ndarray, left: np.ndarray) -> Rotation:
    """The rotation taking our body axes (up +Z, left +X) onto the given up and left."""
    rot, _ = Rotation.align_vectors(np.stack([up, left]), np.array([[0.0, 0, 1], [1.0, 0, 0]]),
                                    weights=[10.0, 1.0])
    return rot


_FLEXION = {"L_Knee": 0, "R_Knee": 0, "L_Elbow": 2, "R_Elbow": 2}
"""Hinge-like joints -> the index of our flexion axis (x, y, z); their flexion axis fixes the
twist of the bone above and of their own bone."""
_MIN_FLEXION_RAD = np.deg2rad(20.0)
_AXIS_DOMINANCE = 1.5
_MAX_HINGE_TWIST_RAD = np.deg2rad(90.0)


def _flexion_axes(D: dict[str, Rotation], a_root: Rotation) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """For the knees and elbows the source clearly bends, (our flexion axis, the source's),
    both in our rest body frame. A minimal rotation between bone directions leaves each bone's
    twist free; sources disagree on it (an ASF's elbow hinge sits off the vertical of our
    T-pose), so the twist is taken where the source bends: the dominant axis of the joint's
    rotation relative to its parent over the clip. Only a clear hinge counts: bending past
    ``_MIN_FLEXION_RAD`` in a tenth of the frames about one axis at least ``_AXIS_DOMINANCE``
    times stronger than any other; otherwise the minimal rotation stands. Returned for the joint
    and for its parent."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for joint, axis_index in _FLEXION.items():
        parent = JOINTS[PARENTS[JOINTS.index(joint)]]
        if joint not in D or parent not in D:
            continue
        rv = (D[parent].inv() * D[joint]).as_rotvec()
        if np.percentile(np.linalg.norm(rv, axis=1), 90) < _MIN_FLEXION_RAD:
            continue
        _, sv, vt = np.linalg.svd(rv, full_matrices=False)
        second = sv[1] if sv.size > 1 else 0.0     # a one-frame clip has one singular value
        if sv[0] < _AXIS_DOMINANCE * second:
            continue
        theirs = a_root.inv().apply(vt[0])
        ours = np.eye(3)[axis_index]
        out[joint] = (ours, theirs)
        out.setdefault(parent, (ours, theirs))
    return out


_TWIST_SEARCH_DEG = {"L_Wrist": 180, "R_Wrist": 180, "L_Hand": 90, "R_Hand": 90,
                     "L_Ankle": 180, "R_Ankle": 180}
"""Segments whose rest twist about their bone is taken from the data: bone directions leave it
free and sources disagree on it (HDM05's left wrist sits half a turn from its forearm in every
clip, its right one does not; a foot's roll about its length is not in its direction). The
twist, within this many degrees of the smallest alignment, that keeps the clip's rotations of
the joint most inside the joint's limits is taken: the most anatomical reading of the source."""
_TWIST_STEP_DEG = 10


def _best_twist(joint: str, b: Rotation, d_a: Rotation, g_parent: Rotation,
                rest_ours: np.ndarray, target: str | None) -> Rotation:
    """``b`` turned about our bone of ``joint`` by the twist (see ``_TWIST_SEARCH_DEG``) that
    minimises the joint's total limit excess over the clip; the smallest turn among ties."""
    i = JOINTS.index(joint)
    end = JOINTS.index(target) if target is not None else None
    axis = rest_ours[end] - rest_ours[i] if end is not None else rest_ours[i] - rest_ours[PARENTS[i]]
    axis = axis / np.linalg.norm(axis)
    limit = _TWIST_SEARCH_DEG[joint]
    steps = np.arange(-limit, limit + 1, _TWIST_STEP_DEG)
    steps = steps[np.argsort(np.abs(steps), kind="stable")]
    best, best_cost = b, np.inf
    for deg in steps:
        cand = b * Rotation.from_rotvec(np.deg2rad(deg) * axis)
        cost = float(limit_excess(g_parent.inv() * d_a * cand, joint).sum())
        if cost < best_cost - 1e-9:
            best, best_cost = cand, cost
    return best


def _ancestor_alignment(aligned: dict[str, Rotation], i: int) -> Rotation:
    """B of the nearest aligned ancestor of joint i (a leaf continues its parent's bone)."""
    p = PARENTS[i]
    while p >= 0:
        if JOINTS[p] in aligned:
            return aligned[JOINTS[p]]
        p = PARENTS[p]
    return Rotation.identity()


OWN_SKELETON_DEG = 20.0
"""Largest angle between a bone of a source's rest pose and the base body's same bone for the
source to be on our own skeleton in the T-pose (a body of another phenotype differs by a few
degrees; an A-pose by about 45)."""


def own_skeleton(motion: SourceMotion, body: Humanoid) -> bool:
    """Whether ``motion`` is on our own skeleton: SMPL's 24 joint names, each SMPL joint mapped
    to the source joint of its own name, SMPL's tree, and a rest pose whose every bone points
    within ``OWN_SKELETON_DEG`` of ``body``'s T-pose bone."""
    names = list(motion.joint_names)
    if sorted(names) != sorted(JOINTS) or any(motion.joint_map.get(j) != j for j in JOINTS):
        return False
    index = {n: k for k, n in enumerate(names)}
    if any(motion.parents[index[j]] != (index[JOINTS[p]] if p >= 0 else -1)
           for j, p in zip(JOINTS, PARENTS)):
        return False
    rest = _W[motion.up_axis].apply(motion.rest_positions)[[index[j] for j in JOINTS]]
    ours = body.geometry.joints
    for i in range(1, len(JOINTS)):
        a, b = rest[i] - rest[PARENTS[i]], ours[i] - ours[PARENTS[i]]
        na, nb = np.linalg.norm(a), np.linalg.norm(b)
        if na < 1e-9 or nb < 1e-9:
            continue
        if np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0))) > OWN_SKELETON_DEG:
            return False
    return True


def retarget(motion: SourceMotion, *, category: str, body: Humanoid | None = None) -> Clip:
    """``motion`` on our skeleton at the source's own frame rate, for ``body`` (default: the
    base design)."""
    motion.validate()
    body = default_body() if body is None else body
    W = _W[motion.up_axis]
    T = motion.n_frames
    index = {n: k for k, n in enumerate(motion.joint_names)}
    smap = {ours: index[src] for ours, src in motion.joint_map.items()}
    rest_src = W.apply(motion.rest_positions)
    rest_ours = body.geometry.joints

    up_joint = next((j for j in _UP_JOINTS if j in smap), None)
    if up_joint is None or "R_Hip" not in smap:
        raise MotionFormatError(motion.path, "cannot find the rest body's up and left: no spine/neck or no right hip mapped")
    up = rest_src[smap[up_joint]] - rest_src[smap["Pelvis"]]
    left = rest_src[smap["L_Hip"]] - rest_src[smap["R_Hip"]]
    own = own_skeleton(motion, body)
    a_root = Rotation.identity() if own else _frame(up, left - up * (left @ up) / (up @ up))

    # D_j(t) in our world axes for each mapped source joint.
    D = {ours: W * Rotation.from_quat(motion.global_rotations[:, k]) * W.inv() for ours, k in smap.items()}

    hinge_axes = _flexion_axes(D, a_root)
    aligned: dict[str, Rotation] = {}
    G = [None] * len(JOINTS)
    for i, joint in enumerate(JOINTS):
        if joint not in smap:
            G[i] = G[PARENTS[i]] if i else Rotation.identity(T)
            continue
        target = next((c for c in _chain_below(joint) if c in smap), None)
        if joint == "Pelvis" or own:
            b = Rotation.identity()
        elif target is None:
            b = _ancestor_alignment(aligned, i)
        else:
            ours = rest_ours[JOINTS.index(target)] - rest_ours[i]
            theirs = a_root.inv().apply(rest_src[smap[target]] - rest_src[smap[joint]])
            if np.linalg.norm(theirs) < 1e-6 or np.linalg.norm(ours) < 1e-6:
                b = _ancestor_alignment(aligned, i)
            else:
                b, _ = Rotation.align_vectors(theirs[None], ours[None])
                hinge = hinge_axes.get(joint)
                if hinge is not None:
                    ours_axis, theirs_axis = hinge
                    if b.apply(ours_axis) @ theirs_axis < 0:
                        theirs_axis = -theirs_axis
                    hinged, _ = Rotation.align_vectors(np.stack([theirs, theirs_axis]),
                                                       np.stack([ours, ours_axis]), weights=[100.0, 1.0])
                    if (b.inv() * hinged).magnitude() <= _MAX_HINGE_TWIST_RAD:
                        b = hinged
        G[i] = D[joint] * a_root * b
        if joint in _TWIST_SEARCH_DEG and not own:
            b = _best_twist(joint, b, D[joint] * a_root, G[PARENTS[i]], rest_ours, target)
            G[i] = D[joint] * a_root * b
        aligned[joint] = b

    rot = np.empty((T, len(JOINTS), 4))
    rot[:, 0] = G[0].as_quat(scalar_first=True)
    for i in range(1, len(JOINTS)):
        rot[:, i] = (G[PARENTS[i]].inv() * G[i]).as_quat(scalar_first=True)

    pelvis = W.apply(source_fk(motion)[:, smap["Pelvis"]])
    src_leg = (np.linalg.norm(rest_src[smap["L_Knee"]] - rest_src[smap["L_Hip"]])
               + np.linalg.norm(rest_src[smap["L_Ankle"]] - rest_src[smap["L_Knee"]]))
    if src_leg < 1e-3:
        raise MotionFormatError(motion.path, "the source's left leg has no length")
    body_leg = leg_length(rest_ours)
    root = (pelvis - pelvis[0] * np.array([1.0, 1.0, 0.0])) * (body_leg / src_leg)
    clip = Clip(name=motion.name, category=category, fps=motion.fps, root_pos=root,
                rot=canonical_sign(rot), source=motion.path, source_fps=motion.fps,
                leg_length=body_leg, meta={"warnings": list(motion.warnings)})
    return ground(clip, body)
