"""CMU takes re-exported by Blender onto the armatures of other animation pipelines, and how far
each imports from the original.

``rig_variants`` describes, for one take, the armatures ``blender_rig_script.py`` builds in
Blender (run by ``make_rigs``): Mixamo's, HumanIK/MotionBuilder's, Character Creator/iClone's,
the Unreal mannequin's and Daz Genesis's joint names and trees, each armature's rest a T-pose
(legs straight down, arms straight out, the source's bone lengths; every bone's motion the
source segment's, turned from the source's rest direction onto the rig's), with the extra bones
those rigs carry (a static root, twist and share bones as leaves, Daz's bend/twist pairs inside
the chain, Unreal's IK bones), written by Blender's own BVH exporter (world-aligned rest
frames) or with each joint's channels in its own rolled rest frame (Maya, MotionBuilder,
iClone), at the take's rate or 60 fps, with or without the bind (T-pose) frame first, and named
like the CMU trial as re-exports are (``02_01.bvh``). ``compare`` measures a variant's
imported clip against the original's: root-relative joint positions on the base body, frame by
frame at 30 Hz, after the one turn about the vertical that best aligns them.
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bodies.skeleton import JOINTS
from controller.motion.clip import Clip
from controller.motion.formats.bvh import parse_bvh, read_bvh
from controller.motion.kinematics import joint_positions

BLENDER = shutil.which("blender")

requires_blender = pytest.mark.skipif(
    BLENDER is None, reason="needs Blender on PATH (`make` installs Debian's /usr/bin/blender)")

SCRIPT = Path(__file__).with_name("blender_rig_script.py")

_SIDES = (("L", "Left", "l", 1.0), ("R", "Right", "r", -1.0))
_LIMB_PAIRS = {"Hip": "Knee", "Knee": "Ankle", "Shoulder": "Elbow", "Elbow": "Wrist", "Wrist": "Hand"}
"""The segments a T-pose straightens: SMPL joint -> the joint its bone points to."""


def to_blender(p: np.ndarray) -> np.ndarray:
    """A Y-up file's points in Blender's Z-up axes (its BVH importer's default conversion)."""
    p = np.asarray(p, dtype=float)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


@dataclass
class Take:
    """One CMU take: ``path`` the file both the original and the rigs are made from, ``trial``
    the CMU trial id its re-exports are named by, ``fps`` the take's true rate (the original
    import's), ``skip`` leading source frames the original import dropped (CMU's reference
    frame), ``metres`` metres per file unit (the original import's), ``label`` the name the
    test knows the take by (the trial unless two cuts of one trial are used)."""

    path: Path
    trial: str
    fps: float
    skip: int
    metres: float
    joint_map: dict[str, str]      # SMPL joint -> the source's bone (the original import's)
    rest: dict[str, np.ndarray]    # SMPL joint -> its source rest position, Blender axes, file units
    tips: dict[str, np.ndarray]    # SMPL joint -> its source bone's End Site, where it has one (same)
    label: str = ""


def take_of(path: Path, original: Clip, *, label: str | None = None) -> Take:
    motion = read_bvh(path)
    data = parse_bvh(path)
    index = {n: k for k, n in enumerate(data.joint_names)}
    rest_file = data.rest_positions()
    rest = {smpl: to_blender(rest_file[index[b]]) for smpl, b in motion.joint_map.items()}
    ends = {data.joint_names[j]: to_blender(rest_file[j] + off) for j, off in data.end_sites}
    tips = {smpl: ends[b] for smpl, b in motion.joint_map.items() if b in ends}
    m_index = {n: k for k, n in enumerate(motion.joint_names)}
    a, b = (motion.joint_map[k] for k in ("L_Hip", "L_Knee"))
    metres = (np.linalg.norm(motion.rest_positions[m_index[b]] - motion.rest_positions[m_index[a]])
              / np.linalg.norm(rest_file[index[b]] - rest_file[index[a]]))
    skip = int(original.meta.get("warnings") is not None
               and any(w.startswith("frame 0 dropped") for w in original.meta["warnings"]))
    trial = re.match(r"\d+_\d+", path.stem).group(0)
    return Take(path=path, trial=trial, fps=float(original.source_fps), skip=skip,
                metres=float(metres), joint_map=dict(motion.joint_map), rest=rest, tips=tips,
                label=label or trial)


def t_pose(take: Take) -> dict[str, np.ndarray]:
    """SMPL joint -> the rig's rest position: the source's rest with the legs straight down
    and the arms straight out sideways (bone lengths kept), Blender axes."""
    p = dict(take.rest)
    up = np.array([0.0, 0.0, 1.0])
    left = p["L_Hip"] - p["R_Hip"]
    left[2] = 0.0
    left /= np.linalg.norm(left)
    for s, _, _, x in _SIDES:
        src = take.rest
        for a, b, d in (("Hip", "Knee", -up), ("Knee", "Ankle", -up), ("Shoulder", "Elbow", x * left),
                        ("Elbow", "Wrist", x * left), ("Wrist", "Hand", x * left)):
            a, b = f"{s}_{a}", f"{s}_{b}"
            if a in p and b in p:
                p[b] = p[a] + d * np.linalg.norm(src[b] - src[a])
        if f"{s}_Toe" in p:
            p[f"{s}_Toe"] = p[f"{s}_Ankle"] + src[f"{s}_Toe"] - src[f"{s}_Ankle"]
    return p


class _Rig:
    """Collects one armature's bones (the job's ``bones`` list)."""

    def __init__(self, take: Take):
        self.take = take
        self.p = t_pose(take)
        self.bones: list[dict] = []
        self.names: dict[str, str] = {}     # SMPL joint -> the bone that plays it

    def has(self, smpl: str) -> bool:
        return smpl in self.p

    def point(self, a, b=None, t=0.0):
        pa = self.p[a] if isinstance(a, str) else np.asarray(a)
        if b is None:
            return pa
        pb = self.p[b] if isinstance(b, str) else np.asarray(b)
        return pa + t * (pb - pa)

    def add(self, name, parent, kind, follow=None, head=None, tail=None, *, segment=None, **extra):
        """``follow``: the SMPL joint whose source bone the bone follows; ``segment``: the
        (from, to) SMPL joints whose direction the bone's rest direction stands for (the rest
        alignment between the rig's T-pose and the source's rest)."""
        bone = {"name": name, "parent": parent, "kind": kind,
                "head": {"point": np.asarray(head, float).tolist()},
                "tail": {"point": np.asarray(tail, float).tolist()}, **extra}
        if follow is not None:
            bone["follow"] = self.take.joint_map[follow]
            side, _, joint = follow.rpartition("_")
            seg = segment or ((follow, f"{side}_{_LIMB_PAIRS[joint]}") if joint in _LIMB_PAIRS else None)
            if seg is not None and all(k in self.p for k in seg):
                bone["align"] = [(self.p[seg[1]] - self.p[seg[0]]).tolist(),
                                 (self.take.rest[seg[1]] - self.take.rest[seg[0]]).tolist()]
            if kind in ("joint", "bend") and follow not in self.names:
                self.names[follow] = name
        self.bones.append(bone)
        return name

    def chain(self, name, parent, smpl, child=None, *, kind="joint", **kw):
        """A bone at ``smpl`` pointing to ``child`` (the first of several that is not at the
        same point; a leaf: on past ``smpl``)."""
        if child is not None:
            kids = (child,) if isinstance(child, str) else child
            tail = next(self.p[k] for k in kids if np.linalg.norm(self.p[k] - self.p[smpl]) > 1e-6)
        else:
            back = {"Head": "Neck", "L_Toe": "L_Ankle", "R_Toe": "R_Ankle", "L_Hand": "L_Wrist",
                    "R_Hand": "R_Wrist"}[smpl]
            tail = self.point(back, smpl, 1.6)
        return self.add(name, parent, kind, smpl, self.p[smpl], tail, **kw)

    def leaf(self, name, parent, follow, a, b, t0, t1, kind="twist"):
        """A helper bone from t0 to t1 along a -> b."""
        return self.add(name, parent, kind, follow, self.point(a, b, t0), self.point(a, b, t1))

    def rooted(self, root_name, hips_name):
        """A static root bone on the floor under the pelvis (HumanIK's ``Reference``, CC_Base's
        ``BoneRoot``, Unreal's ``root``) and the moving hips bone below it: (root, hips)."""
        floor = self.floor_point()
        root = self.add(root_name, None, "static", None, floor,
                        floor + (self.p["Pelvis"] - floor) * 0.3)
        hips = self.add(hips_name, root, "joint", "Pelvis", self.p["Pelvis"], _spine_tail(self),
                        moves=True)
        return root, hips

    def bend_twist(self, bend_name, twist_name, parent, smpl, child):
        """Daz's split segment: a bend bone at ``smpl`` to the middle of ``smpl`` -> ``child``,
        then a twist bone inside the chain (same roll) on to ``child``; returns the twist."""
        mid = self.point(smpl, child, 0.5)
        bend = self.add(bend_name, parent, "bend", smpl, self.p[smpl], mid)
        return self.add(twist_name, bend, "twist_chain", smpl, mid, self.p[child],
                        same_roll_as=bend)

    def floor_point(self):
        z = min(v[2] for v in self.p.values())
        return np.array([self.p["Pelvis"][0], self.p["Pelvis"][1], z])

    def legs(self, names, parent, *, twist=None, share=None, split=False):
        """names(side, smpl) -> the bone's name: hip, knee, ankle, toe down from ``parent``."""
        for s, *_ in _SIDES:
            hip, knee, ankle, toe = (f"{s}_{k}" for k in ("Hip", "Knee", "Ankle", "Toe"))
            if split:
                top = self.bend_twist(names(s, "Hip"), names(s, "HipTwist"), parent, hip, knee)
            else:
                top = self.chain(names(s, "Hip"), parent, hip, knee)
            k = self.chain(names(s, "Knee"), top, knee, ankle)
            if self.has(toe):
                a = self.chain(names(s, "Ankle"), k, ankle, toe)
            else:           # no toe joint (the salsa files): the foot ends at the source's End Site
                tail = self.p[ankle] + self.take.tips[ankle] - self.take.rest[ankle]
                a = self.add(names(s, "Ankle"), k, "joint", ankle, self.p[ankle], tail)
            if self.has(toe):
                self.chain(names(s, "Toe"), a, toe)
            if twist:
                self.leaf(twist(s, "Hip"), top, hip, hip, knee, 0.5, 0.9)
                self.leaf(twist(s, "Knee"), k, knee, knee, ankle, 0.5, 0.9)
            if share:
                self.leaf(share(s, "Knee"), k, knee, knee, ankle, 0.0, 0.2)

    def arms(self, names, chest, *, twist=None, share=None, split=False):
        for s, *_ in _SIDES:
            col, sh, el, wr, hand = (f"{s}_{k}" for k in ("Collar", "Shoulder", "Elbow", "Wrist", "Hand"))
            c = self.chain(names(s, "Collar"), chest, col, sh)
            if split:
                upper = self.bend_twist(names(s, "Shoulder"), names(s, "ShoulderTwist"), c, sh, el)
                fore = self.bend_twist(names(s, "Elbow"), names(s, "ElbowTwist"), upper, el, wr)
            else:
                upper = self.chain(names(s, "Shoulder"), c, sh, el)
                fore = self.chain(names(s, "Elbow"), upper, el, wr)
            w = self.chain(names(s, "Wrist"), fore, wr, hand)
            self.chain(names(s, "Hand"), w, hand, segment=(wr, hand))
            if twist:
                self.leaf(twist(s, "Shoulder"), upper, sh, sh, el, 0.5, 0.9)
                self.leaf(twist(s, "Elbow"), fore, el, el, wr, 0.5, 0.9)
            if share:
                self.leaf(share(s, "Elbow"), fore, el, el, wr, 0.0, 0.2)

    def spine(self, names, parent):
        """Spine1..3, neck and head up from ``parent``; returns the chest's bone."""
        prev = parent
        order = [k for k in ("Spine1", "Spine2", "Spine3") if self.has(k)]
        for k, nxt in zip(order, order[1:] + ["Neck"]):
            prev = self.chain(names[k], prev, k, (nxt, "Neck", "Head"))
        chest = prev
        neck = self.chain(names["Neck"], chest, "Neck", "Head")
        self.chain(names["Head"], neck, "Head")
        return chest


def _hips_tail(rig):
    return rig.point("L_Hip", "R_Hip", 0.5)


def _spine_tail(rig):
    k = next(k for k in ("Spine1", "Spine2", "Spine3", "Neck")
             if np.linalg.norm(rig.p[k] - rig.p["Pelvis"]) > 1e-6)
    return rig.p[k]


def mixamo(take):
    """Mixamo's rig: ``mixamorig:Hips > Spine > Spine1 > Spine2``, ``LeftUpLeg``, ``LeftArm``..."""
    rig = _Rig(take)
    n = {"L": "Left", "R": "Right"}
    word = {"Hip": "UpLeg", "Knee": "Leg", "Ankle": "Foot", "Toe": "ToeBase", "Collar": "Shoulder",
            "Shoulder": "Arm", "Elbow": "ForeArm", "Wrist": "Hand", "Hand": "HandMiddle1"}
    hips = rig.add("mixamorig:Hips", None, "joint", "Pelvis", rig.p["Pelvis"], _spine_tail(rig))
    chest = rig.spine({"Spine1": "mixamorig:Spine", "Spine2": "mixamorig:Spine1",
                       "Spine3": "mixamorig:Spine2", "Neck": "mixamorig:Neck", "Head": "mixamorig:Head"},
                      hips)
    rig.legs(lambda s, k: f"mixamorig:{n[s]}{word[k]}", hips)
    rig.arms(lambda s, k: f"mixamorig:{n[s]}{word[k]}", chest)
    return rig


def humanik(take):
    """MotionBuilder's HumanIK names below a static ``Reference`` root, with its roll bones."""
    rig = _Rig(take)
    n = {"L": "Left", "R": "Right"}
    word = {"Hip": "UpLeg", "Knee": "Leg", "Ankle": "Foot", "Toe": "ToeBase", "Collar": "Shoulder",
            "Shoulder": "Arm", "Elbow": "ForeArm", "Wrist": "Hand", "Hand": "HandMiddle1"}
    _, hips = rig.rooted("Reference", "Hips")
    chest = rig.spine({"Spine1": "Spine", "Spine2": "Spine1", "Spine3": "Spine2", "Neck": "Neck",
                       "Head": "Head"}, hips)
    roll = lambda s, k: f"{n[s]}{word[k]}Roll"
    rig.legs(lambda s, k: f"{n[s]}{word[k]}", hips, twist=roll)
    rig.arms(lambda s, k: f"{n[s]}{word[k]}", chest, twist=roll)
    return rig


def character_creator(take):
    """Reallusion's CC_Base rig: a static bone root, hip > pelvis > thighs, twist and share bones."""
    rig = _Rig(take)
    word = {"Hip": "Thigh", "Knee": "Calf", "Ankle": "Foot", "Toe": "ToeBase", "Collar": "Clavicle",
            "Shoulder": "Upperarm", "Elbow": "Forearm", "Wrist": "Hand", "Hand": "Mid1"}
    _, hip = rig.rooted("CC_Base_BoneRoot", "CC_Base_Hip")
    pelvis = rig.add("CC_Base_Pelvis", hip, "joint", "Pelvis", rig.p["Pelvis"], _hips_tail(rig))
    chest = rig.spine({"Spine1": "CC_Base_Waist", "Spine2": "CC_Base_Spine01", "Spine3": "CC_Base_Spine02",
                       "Neck": "CC_Base_NeckTwist01", "Head": "CC_Base_Head"}, hip)
    name = lambda s, k: f"CC_Base_{s}_{word[k]}"
    rig.legs(name, pelvis, twist=lambda s, k: f"CC_Base_{s}_{word[k]}Twist01",
             share=lambda s, k: f"CC_Base_{s}_KneeShareBone")
    rig.arms(name, chest, twist=lambda s, k: f"CC_Base_{s}_{word[k]}Twist01",
             share=lambda s, k: f"CC_Base_{s}_ElbowShareBone")
    return rig


def unreal(take):
    """The UE mannequin: static ``root``, ``pelvis``, twist leaves, IK foot bones under the root."""
    rig = _Rig(take)
    word = {"Hip": "thigh", "Knee": "calf", "Ankle": "foot", "Toe": "ball", "Collar": "clavicle",
            "Shoulder": "upperarm", "Elbow": "lowerarm", "Wrist": "hand", "Hand": "middle_01"}
    side = {"L": "l", "R": "r"}
    root, pelvis = rig.rooted("root", "pelvis")
    floor = rig.floor_point()
    chest = rig.spine({"Spine1": "spine_01", "Spine2": "spine_02", "Spine3": "spine_03", "Neck": "neck_01",
                       "Head": "head"}, pelvis)
    name = lambda s, k: f"{word[k]}_{side[s]}"
    twist = lambda s, k: f"{word[k]}_twist_01_{side[s]}"
    rig.legs(name, pelvis, twist=twist)
    rig.arms(name, chest, twist=twist)
    ik = rig.add("ik_foot_root", root, "static", None, floor, floor + (rig.p["Pelvis"] - floor) * 0.2)
    for s, *_ in _SIDES:
        rig.add(f"ik_foot_{side[s]}", ik, "copy", f"{s}_Ankle", rig.p[f"{s}_Ankle"],
                rig.p[f"{s}_Toe"] if rig.has(f"{s}_Toe") else rig.point(f"{s}_Knee", f"{s}_Ankle", 1.3))
    return rig


def daz(take):
    """Daz Genesis: each thigh, upper arm and forearm a bend bone and a twist bone in the chain."""
    rig = _Rig(take)
    word = {"Hip": "ThighBend", "HipTwist": "ThighTwist", "Knee": "Shin", "Ankle": "Foot", "Toe": "Toe",
            "Collar": "Collar", "Shoulder": "ShldrBend", "ShoulderTwist": "ShldrTwist",
            "Elbow": "ForearmBend", "ElbowTwist": "ForearmTwist", "Wrist": "Hand", "Hand": "Mid1"}
    hip = rig.add("hip", None, "joint", "Pelvis", rig.p["Pelvis"], _spine_tail(rig))
    pelvis = rig.add("pelvis", hip, "joint", "Pelvis", rig.p["Pelvis"], _hips_tail(rig))
    chest = rig.spine({"Spine1": "abdomenLower", "Spine2": "abdomenUpper", "Spine3": "chestLower",
                       "Neck": "neckLower", "Head": "head"}, hip)
    name = lambda s, k: f"{s.lower()}{word[k]}"
    rig.legs(name, pelvis, split=True)
    rig.arms(name, chest, split=True)
    return rig


FAMILIES = {"mixamo": mixamo, "humanik": humanik, "cc": character_creator, "unreal": unreal, "daz": daz}


@dataclass(frozen=True)
class Variant:
    """One re-export: ``family`` a key of ``FAMILIES``; ``writer`` "blender" (Blender's exporter,
    world-aligned rest frames) or "rolled" (each joint's channels in its own randomly rolled rest
    frame); ``fps`` None for the take's own rate; ``bind_frame`` the T-pose first; ``cm`` the
    file in centimetres (else the source's units); ``up`` the file's up axis (rolled only);
    ``carries_rest`` whether the file carries its rest: world-aligned rest frames (the zero pose
    is the rig's T-pose) or the bind frame first; a rolled rig without its bind frame does not."""

    name: str
    family: str | None
    writer: str
    fps: float | None = None
    bind_frame: bool = False
    cm: bool = True
    up: str = "z"
    root_only: bool = True

    @property
    def carries_rest(self) -> bool:
        return self.writer != "rolled" or self.bind_frame


VARIANTS = (
    Variant("blender_roundtrip", None, "roundtrip", cm=False),
    Variant("mixamo_names", "mixamo", "blender"),
    Variant("unreal_twist", "unreal", "blender", root_only=False),
    Variant("daz_twist_in_chain", "daz", "blender"),
    Variant("humanik_60fps_bind", "humanik", "blender", fps=60, bind_frame=True, root_only=False),
    Variant("humanik_rolled_bind", "humanik", "rolled", bind_frame=True, up="y"),
    Variant("iclone_rolled_twist_60fps_bind", "cc", "rolled", fps=60, bind_frame=True, up="y"),
    Variant("iclone_rolled_60fps_no_bind", "cc", "rolled", fps=60, up="y"),
)
"""Each factor alone (names, twist bones as leaves and in the chain, rate and bind frame, rolled
rest frames), then iClone's CC_Base export with all of them, and the same without its bind
frame: a rig whose rest must be built from its bones and a motion frame."""


def job_variant(take: Take, variant: Variant, folder: Path) -> dict:
    fps = variant.fps or take.fps
    step = take.fps / fps
    if abs(step - round(step)) > 1e-9:
        raise ValueError(f"{variant.name}: {fps} fps is not the take's {take.fps} fps / an integer")
    path = folder / variant.name / f"{take.trial}.bvh"
    path.parent.mkdir(parents=True, exist_ok=True)
    unit = take.metres * 100.0 if variant.cm else 1.0
    spec = {"name": variant.name, "path": str(path), "writer": variant.writer, "fps": fps,
            "step": int(round(step)), "bind_frame": variant.bind_frame, "unit": unit,
            "up": variant.up, "root_only": variant.root_only,
            "random_rolls": variant.writer == "rolled", "seed": 7}
    if variant.family is not None:
        rig = FAMILIES[variant.family](take)
        spec["bones"] = rig.bones
        spec["smpl"] = rig.names
    return spec


@dataclass(frozen=True)
class Written:
    """A re-export Blender wrote: ``path`` the BVH; ``smpl`` SMPL joint -> the rig's bone that
    plays it (empty for the round trip, whose bones are the source's)."""

    path: Path
    smpl: dict[str, str]


def make_rigs(takes: list[tuple[Take, tuple[Variant, ...]]], folder: Path, *,
              timeout_s: float = 300) -> dict:
    """Run Blender once for every take and its variants: {(take label, variant name): ``Written``}."""
    job = {"takes": []}
    for take, variants in takes:
        job["takes"].append({"source": str(take.path), "skip": take.skip,
                             "variants": [job_variant(take, v, folder / take.label) for v in variants]})
    job_path = folder / "job.json"
    job_path.write_text(json.dumps(job))
    proc = subprocess.run([BLENDER, "--background", "--factory-startup", "--python-exit-code", "1",
                           "--python", str(SCRIPT),
                           "--", str(job_path)], capture_output=True, text=True, timeout=timeout_s)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"blender failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n"
                           f"{proc.stderr[-3000:]}")
    written = json.loads(lines[-1][len("RESULT "):])
    out, k = {}, 0
    for (take, variants), spec in zip(takes, job["takes"]):
        for v, asked in zip(variants, spec["variants"]):
            assert written[k]["name"] == v.name
            out[(take.label, v.name)] = Written(Path(written[k]["path"]), asked.get("smpl", {}))
            k += 1
    return out


@dataclass(frozen=True)
class Difference:
    """A variant's clip against the original's: ``mean_mm`` over frames and joints of the
    root-relative joint position distance; ``worst_joint`` the joint whose mean over frames is
    largest and ``worst_joint_mm`` that mean; ``frames`` (original, variant) at 30 Hz, compared
    over the shorter; ``yaw_deg`` the turn about the vertical applied to the variant."""

    mean_mm: float
    worst_joint: str
    worst_joint_mm: float
    frames: tuple[int, int]
    yaw_deg: float

    def __str__(self) -> str:
        return (f"{self.mean_mm:.1f} mm mean, worst {self.worst_joint} {self.worst_joint_mm:.1f} mm, "
                f"frames {self.frames[0]} vs {self.frames[1]}, yaw {self.yaw_deg:.1f} deg")


def compare(original: Clip, variant: Clip, body) -> Difference:
    pa, pb = (joint_positions(c, body) for c in (original, variant))
    n = min(len(pa), len(pb))
    pa, pb = pa[:n] - pa[:n, :1], pb[:n] - pb[:n, :1]
    x, y = pa[..., :2].reshape(-1, 2), pb[..., :2].reshape(-1, 2)
    yaw = np.arctan2(np.sum(y[:, 0] * x[:, 1] - y[:, 1] * x[:, 0]),
                     np.sum(y[:, 0] * x[:, 0] + y[:, 1] * x[:, 1]))
    pb = Rotation.from_euler("z", yaw).apply(pb.reshape(-1, 3)).reshape(pa.shape)
    d = np.linalg.norm(pa - pb, axis=-1) * 1000.0
    per_joint = d.mean(axis=0)
    k = int(np.argmax(per_joint))
    return Difference(mean_mm=float(d.mean()), worst_joint=JOINTS[k], worst_joint_mm=float(per_joint[k]),
                      frames=(original.n_frames, variant.n_frames), yaw_deg=float(np.degrees(yaw)))
