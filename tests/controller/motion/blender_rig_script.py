"""Run inside Blender (``blender --background --factory-startup --python blender_rig_script.py --
JOB.json``): re-export mocap takes onto other armatures, for ``test_blender_rigs.py``.

For each take of the job, the source BVH is imported with Blender's own importer (io_anim_bvh,
Y up -> Blender's Z up), and each variant armature of the take is built as a Blender armature
(``edit_bones``: its own names, tree, rolls, extra bones), animated from the source's bone
matrices (each bone keyed so that its armature-space pose is the source segment's rotation from
rest applied to the bone's own rest, ``pose_bone.matrix``) and written out:
  * ``writer: "blender"``: with Blender's own BVH exporter (world-aligned rest frames: Blender
    writes every joint's channels in armature axes, whatever the bone's roll);
  * ``writer: "rolled"``: from the armature's ``pose_bone.matrix`` read back frame by frame,
    each joint's channels relative to its own rest frame (the bone's rolled frame, X along the
    bone), OFFSETs in the parent's frame, as Maya, MotionBuilder and iClone bake them, in the
    variant's up axis (Y: the whole world turned).
Bone kinds: ``joint`` (follows its source bone), ``static`` (a root or IK root at rest),
``copy`` (a world copy of its source bone, e.g. an IK target), ``twist`` (a leaf helper bone
turning about its own axis on top of its parent), ``bend`` + ``twist_chain`` (a segment split
into a swing bone and a twist bone inside the chain, the twist about the bone axis carried by
the second, as Daz Genesis rigs do). A variant may sample every ``step``-th source frame (60
fps from 120) and start with the bind (T-pose) frame. Prints one ``RESULT {json}`` line.
"""
import builtins
import json
import math
import sys

import bpy
import numpy as np
from mathutils import Euler, Matrix, Vector

# Debian's Blender 3.4 beside Python 3.11: its BVH add-on opens files with mode "rU".
_open = builtins.open
builtins.open = lambda f, mode="r", *a, **k: _open(f, mode.replace("U", ""), *a, **k)

X_ALONG_BONE = np.array(Matrix.Rotation(math.pi / 2, 3, "Z"))
"""Blender's bone frame has Y along the bone; Maya's joint frames have X along it."""

Y_UP = np.array(Matrix.Rotation(-math.pi / 2, 3, "X"))
"""Blender's Z-up world -> a Y-up file's world."""


def _rot(m):
    return np.asarray(m)[:3, :3]


def _pose4(rot, head):
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, head
    return out


def import_source(path):
    before = set(bpy.data.objects)
    bpy.ops.import_anim.bvh(filepath=path, rotate_mode="NATIVE", frame_start=1,
                            use_fps_scale=False, update_scene_fps=False)
    arm = next(o for o in bpy.data.objects if o not in before and o.type == "ARMATURE")
    frame_end = int(arm.animation_data.action.frame_range[1])
    rest = {b.name: np.array(b.matrix_local) for b in arm.data.bones}
    poses = {b.name: np.empty((frame_end, 4, 4)) for b in arm.data.bones}
    world = np.array(arm.matrix_world)
    assert np.allclose(world, np.eye(4)), world     # the axes change is in the bones
    for f in range(1, frame_end + 1):
        bpy.context.scene.frame_set(f)
        for pb in arm.pose.bones:
            poses[pb.name][f - 1] = np.array(pb.matrix)
    return arm, rest, poses


def _point(spec, rest):
    """A rest point (source units, Blender axes) from its description in the job."""
    if "bone" in spec:
        return rest[spec["bone"]][:3, 3]
    if "between" in spec:
        a, b = (rest[n][:3, 3] for n in spec["between"])
        return a + spec["t"] * (b - a)
    return np.asarray(spec["point"], dtype=float)


def build_armature(variant, src_rest, rng):
    data = bpy.data.armatures.new(variant["name"])
    obj = bpy.data.objects.new(variant["name"], data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    edit = {}
    for b in variant["bones"]:
        eb = data.edit_bones.new(b["name"])
        eb.head = _point(b["head"], src_rest).tolist()
        eb.tail = _point(b["tail"], src_rest).tolist()
        if (eb.tail - eb.head).length < 1e-6:
            raise ValueError(f"{variant['name']}: bone {b['name']} has no length")
        if b.get("parent"):
            eb.parent = edit[b["parent"]]
            eb.use_connect = (eb.parent.tail - eb.head).length < 1e-6
        edit[b["name"]] = eb
        if b.get("same_roll_as"):        # a twist bone inside its segment shares its frame
            eb.roll = edit[b["same_roll_as"]].roll
        elif variant.get("random_rolls"):
            eb.roll = float(rng.uniform(-math.pi, math.pi))
    bpy.ops.object.mode_set(mode="OBJECT")
    obj.select_set(False)
    return obj


def _turns_y(angles):
    """(F, 3, 3) rotations about the local Y axis by ``angles`` (radians)."""
    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros((len(angles), 3, 3))
    out[:, 0, 0], out[:, 0, 2], out[:, 1, 1], out[:, 2, 0], out[:, 2, 2] = c, s, 1.0, -s, c
    return out


def _swing(r):
    """(F, 3, 3) ``r`` with its twist about the local Y axis taken out (``r = swing @ twist``)."""
    angle = 2.0 * np.arctan2(r[:, 0, 2] - r[:, 2, 0], 1.0 + np.trace(r, axis1=1, axis2=2))
    return r @ np.transpose(_turns_y(angle), (0, 2, 1))


def target_poses(variant, obj, src_rest, src_poses, frames, bind):
    """name -> (n, 4, 4) armature-space pose of each bone at each output frame (the bind pose
    first when ``bind``): a bone that follows a source bone turns by that bone's rotation from
    its rest (after the rest alignment ``align``: the rig's rest direction onto the source's)."""
    rest = {b.name: np.array(b.matrix_local) for b in obj.data.bones}
    frames = np.asarray(frames)
    k0 = int(bind)
    n = len(frames) + k0
    out = {}
    twist = _turns_y(math.radians(variant.get("twist_deg", 30.0)) * np.sin(2 * math.pi * frames / 97.0))
    for b in variant["bones"]:
        name, kind, parent = b["name"], b["kind"], b.get("parent")
        B = rest[name]
        pose = np.tile(B, (n, 1, 1))
        out[name] = pose
        if kind == "static":
            continue
        a = b.get("align")
        align = (np.eye(3) if a is None
                 else np.array(Vector(a[0]).rotation_difference(Vector(a[1])).to_matrix()))
        if b.get("follow") is not None:
            src = src_poses[b["follow"]][frames]
            delta = src[:, :3, :3] @ (_rot(src_rest[b["follow"]]).T @ align)
        if parent is not None:
            rigid = out[parent] @ (np.linalg.inv(rest[parent]) @ B)
        if kind == "copy" or b.get("moves") or parent is None:
            pose[k0:, :3, 3] = src[:, :3, 3]
            pose[:k0, :3, 3] = src[:1, :3, 3]        # the bind pose where the take starts
        else:
            pose[:, :3, 3] = rigid[:, :3, 3]
        if kind in ("joint", "copy", "twist_chain"):
            pose[k0:, :3, :3] = delta @ _rot(B)
        elif kind == "twist":
            pose[k0:, :3, :3] = rigid[k0:, :3, :3] @ twist
        elif kind == "bend":
            local = np.transpose(rigid[k0:, :3, :3], (0, 2, 1)) @ (delta @ _rot(B))
            pose[k0:, :3, :3] = rigid[k0:, :3, :3] @ _swing(local)
        else:
            raise ValueError(f"unknown bone kind {kind!r}")
    return out


def key_armature(obj, poses, n):
    """Key every bone's ``matrix_basis`` so that its ``pose_bone.matrix`` is ``poses``."""
    obj.animation_data_create()
    action = bpy.data.actions.new(obj.name + "_action")
    obj.animation_data.action = action
    rest = {b.name: np.array(b.matrix_local) for b in obj.data.bones}
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
        bone = pb.bone
        P = poses[pb.name]
        if bone.parent is None:
            basis = np.linalg.inv(rest[pb.name]) @ P
        else:
            par = bone.parent.name
            rel = np.linalg.inv(rest[par]) @ rest[pb.name]
            basis = np.linalg.inv(rel) @ np.linalg.inv(poses[par]) @ P
        values = np.empty((n, 7))
        values[:, :3] = basis[:, :3, 3]
        prev = None
        for k in range(n):
            q = Matrix(basis[k, :3, :3].tolist()).to_quaternion()
            if prev is not None and q.dot(prev) < 0:
                q.negate()
            prev = q
            values[k, 3:] = tuple(q)
        for path, cols in (("location", range(3)), ("rotation_quaternion", range(3, 7))):
            for i, c in enumerate(cols):
                fc = action.fcurves.new(f'pose.bones["{pb.name}"].{path}', index=i, action_group=pb.name)
                fc.keyframe_points.add(n)
                co = np.empty(2 * n)
                co[0::2] = np.arange(1, n + 1)
                co[1::2] = values[:, c]
                fc.keyframe_points.foreach_set("co", co.tolist())
                fc.keyframe_points.foreach_set("interpolation", [0] * n)   # constant
                fc.update()


def write_rolled(obj, path, n, *, fps, unit, up, order="ZXY"):
    """The armature's animation as a BVH whose joints' channels are relative to their own rest
    frames (the bone's rolled frame with X along the bone), read back from ``pose_bone.matrix``."""
    bones = list(obj.data.bones)
    turn = Y_UP if up == "y" else np.eye(3)
    frame = {b.name: _rot(b.matrix_local) @ X_ALONG_BONE for b in bones}
    moves = set()
    poses = {b.name: np.empty((n, 4, 4)) for b in bones}
    for k in range(n):
        bpy.context.scene.frame_set(k + 1)
        for pb in obj.pose.bones:
            poses[pb.name][k] = np.array(pb.matrix)
    for b in bones:
        if b.parent is not None:
            rel = np.einsum("tij,tj->ti", np.linalg.inv(poses[b.parent.name])[:, :3, :3],
                            poses[b.name][:, :3, 3] - poses[b.parent.name][:, :3, 3])
            if np.ptp(rel, axis=0).max() > 1e-6:
                moves.add(b.name)
    lines = ["HIERARCHY"]
    channels = []

    def node(b, depth):
        pad = "\t" * depth
        if b.parent is None:
            lines.append(f"{pad}ROOT {b.name}")
            offset = np.zeros(3)
        else:
            lines.append(f"{pad}JOINT {b.name}")
            offset = frame[b.parent.name].T @ (np.array(b.head_local) - np.array(b.parent.head_local))
        lines.append(pad + "{")
        lines.append(pad + "\tOFFSET %.6f %.6f %.6f" % tuple(offset * unit))
        six = b.parent is None or b.name in moves
        rot = " ".join(f"{a}rotation" for a in order)
        lines.append(pad + (f"\tCHANNELS 6 Xposition Yposition Zposition {rot}" if six
                            else f"\tCHANNELS 3 {rot}"))
        channels.append((b, six))
        if b.children:
            for c in b.children:
                node(c, depth + 1)
        else:
            end = frame[b.name].T @ (np.array(b.tail_local) - np.array(b.head_local))
            lines.extend([pad + "\tEnd Site", pad + "\t{",
                          pad + "\t\tOFFSET %.6f %.6f %.6f" % tuple(end * unit), pad + "\t}"])
        lines.append(pad + "}")

    roots = [b for b in bones if b.parent is None]
    assert len(roots) == 1, [b.name for b in roots]
    node(roots[0], 0)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {1.0 / fps:.6f}"]
    prev = {}
    axes = {"X": 0, "Y": 1, "Z": 2}
    for k in range(n):
        row = []
        for b, six in channels:
            F = _rot(poses[b.name][k]) @ X_ALONG_BONE
            head = poses[b.name][k][:3, 3]
            if b.parent is None:
                local, pos = turn @ F, turn @ head
            else:
                Fp = _rot(poses[b.parent.name][k]) @ X_ALONG_BONE
                local, pos = Fp.T @ F, Fp.T @ (head - poses[b.parent.name][k][:3, 3])
            e = Matrix(local.tolist()).to_euler(order[::-1], prev.get(b.name, Euler((0, 0, 0), order[::-1])))
            prev[b.name] = e
            if six:
                row += list(pos * unit)
            row += [math.degrees(e[axes[a]]) for a in order]
        lines.append(" ".join(f"{v:.6f}" for v in row))
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


def export_blender(obj, path, n, *, fps, unit, order, root_only, start=1):
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = int(fps), 1.0
    for o in bpy.data.objects:
        o.select_set(False)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.export_anim.bvh(filepath=path, frame_start=start, frame_end=start + n - 1, global_scale=unit,
                            rotate_mode=order, root_transform_only=root_only)


def main():
    job = json.load(open(sys.argv[sys.argv.index("--") + 1]))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = []
    for take in job["takes"]:
        src, src_rest, src_poses = import_source(take["source"])
        n_src = next(iter(src_poses.values())).shape[0]
        skip = take.get("skip", 0)
        done = {}
        for variant in take["variants"]:        # the source armature as Blender exports it
            if variant["writer"] == "roundtrip":
                export_blender(src, variant["path"], n_src - skip, fps=variant["fps"], start=1 + skip,
                               unit=variant["unit"], order=variant.get("order", "NATIVE"), root_only=True)
                done[variant["name"]] = {"name": variant["name"], "path": variant["path"],
                                         "frames": n_src - skip}
        bpy.data.objects.remove(src)            # every frame_set would evaluate it too
        for variant in take["variants"]:
            if variant["writer"] == "roundtrip":
                continue
            rng = np.random.default_rng(variant.get("seed", 0))
            frames = list(range(skip, n_src, variant.get("step", 1)))
            bind = bool(variant.get("bind_frame"))
            n = len(frames) + int(bind)
            obj = build_armature(variant, src_rest, rng)
            poses = target_poses(variant, obj, src_rest, src_poses, frames, bind)
            key_armature(obj, poses, n)
            if variant["writer"] == "rolled":
                write_rolled(obj, variant["path"], n, fps=variant["fps"], unit=variant["unit"],
                             up=variant.get("up", "z"), order=variant.get("order", "ZXY"))
            else:
                export_blender(obj, variant["path"], n, fps=variant["fps"], unit=variant["unit"],
                               order=variant.get("order", "ZXY"), root_only=variant.get("root_only", True))
            done[variant["name"]] = {"name": variant["name"], "path": variant["path"], "frames": n,
                                     "bones": [b.name for b in obj.data.bones]}
            bpy.data.objects.remove(obj)
        result += [done[v["name"]] for v in take["variants"]]
    print("RESULT " + json.dumps(result))


main()
