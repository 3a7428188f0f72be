"""MJCF text for a design's humanoid, and its segment meshes as OBJ point files.

One free-floating Pelvis; every other SMPL joint is three world-aligned hinges with per-axis
limits, armature, damping, the design's frictionloss, and a motor each whose gear is the joint's torque limit
(``bodies.strength``: the design's gear times what the build's size allows).
Masses come from hull volume x density (MuJoCo computes the hulls, and both, from the
meshes). Every geom collides with the floor and with every non-adjacent segment; pairs that
overlap at rest are listed in ``<contact><exclude>``.
"""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from bodies.design import Design
from bodies.geometry import BodyGeometry
from bodies.strength import torque_limits
from bodies.skeleton import (ARMATURE, AXES, DAMPING, FOOT_CONTACT_GEOMS, HINGE_ORDER,
                             JOINTS, PARENTS, hinge_names, limits_rad)

TIMESTEP_S = 1.0 / 450.0
"""UHC's physics rate; the controller may run fewer substeps per 30 Hz control step."""

def obj_points(points: np.ndarray) -> bytes:
    """An OBJ file of ``points`` (n, 3) metres as vertices and no faces: MuJoCo makes a mesh
    without faces the convex hull of its vertices, as it does for the points the build hands
    it (``bodies.humanoid.humanoid_spec``), so the file compiles to the same model bitwise.
    Nine significant digits hold MuJoCo's float32 exactly."""
    v = np.asarray(points, dtype=np.float32)
    return "".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in v.tolist()).encode()


def mesh_file(segment: str) -> str:
    return f"{segment}.obj"


def mesh_assets(geometry: BodyGeometry) -> dict[str, bytes]:
    """OBJ bytes per mesh file name: each segment's points in its own body's frame (origin at
    the joint)."""
    return {mesh_file(name): obj_points(geometry.local_points(i)) for i, name in enumerate(JOINTS)}


def _vec(v) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def humanoid_xml(design: Design, geometry: BodyGeometry, *,
                 excludes: list[tuple[str, str]] = (), meshdir: str | None = None,
                 mesh_files: bool = True) -> str:
    """The MJCF document; meshes are referenced by ``mesh_file`` names (compile with
    ``mesh_assets`` as assets, or write both beside each other). ``mesh_files=False`` leaves
    the ``<mesh>`` assets out: the caller adds them to the parsed ``mujoco.MjSpec``, one per
    segment named as the segment, before compiling."""
    density = design.group("density")
    friction = design.group("friction")
    torque = torque_limits(design, geometry)
    mass_scale = design.weight
    lines = [
        '<mujoco model="evo_design_humanoid">',
        '  <compiler angle="radian" autolimits="true"'
        + (f' meshdir={quoteattr(meshdir)}' if meshdir else "") + "/>",
        f'  <option timestep="{TIMESTEP_S:.10g}" integrator="implicitfast"/>',
        '  <visual><global offwidth="1280" offheight="960"/><headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/></visual>',
        "  <default>",
        '    <geom type="mesh" contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001"'
        ' rgba="0.80 0.62 0.52 1"/>',
        '    <motor ctrllimited="true" ctrlrange="-1 1"/>',
        "  </default>",
        "  <asset>",
        '    <texture name="grid" type="2d" builtin="checker" width="64" height="64"'
        ' rgb1="0.35 0.40 0.45" rgb2="0.25 0.30 0.35"/>',
        '    <texture name="sky" type="skybox" builtin="gradient" width="32" height="32"'
        ' rgb1="0.55 0.65 0.75" rgb2="0.15 0.15 0.20"/>',
        '    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>',
    ]
    if mesh_files:
        lines += [f'    <mesh name="{n}" file="{mesh_file(n)}"/>' for n in JOINTS]
    lines += [
        "  </asset>",
        "  <worldbody>",
        '    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true"/>',
        '    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1"'
        ' conaffinity="1"/>',
    ]

    kids = {i: [c for c, p in enumerate(PARENTS) if p == i] for i in range(len(JOINTS))}

    def body(i: int, depth: int) -> None:
        name = JOINTS[i]
        pad = "  " * depth
        pos = geometry.joints[i] - (geometry.joints[PARENTS[i]] if PARENTS[i] >= 0 else 0.0)
        lines.append(f'{pad}<body name="{name}" pos="{_vec(pos)}">')
        if PARENTS[i] < 0:
            lines.append(f'{pad}  <freejoint name="root"/>')
        else:
            lim = limits_rad(name)
            for axis, hinge in zip(HINGE_ORDER[name], hinge_names(name)):
                lo, hi = lim[axis]
                lines.append(
                    f'{pad}  <joint name="{hinge}" type="hinge" axis="{_vec(AXES[axis])}"'
                    f' range="{lo:.6g} {hi:.6g}" armature="{ARMATURE[name]:g}"'
                    f' damping="{DAMPING[name]:g}" frictionloss="{friction[name]:.6g}"/>'
                )
        lines.append(f'{pad}  <geom name="{name}" mesh="{name}"'
                     f' density="{density[name] * mass_scale:.8g}"/>')
        for c in kids[i]:
            body(c, depth + 1)
        lines.append(f"{pad}</body>")

    body(0, 2)
    lines.append("  </worldbody>")
    if excludes:
        lines.append("  <contact>")
        lines += [f'    <exclude body1="{a}" body2="{b}"/>' for a, b in excludes]
        lines.append("  </contact>")
    lines.append("  <actuator>")
    for name in JOINTS[1:]:
        for hinge in hinge_names(name):
            lines.append(f'    <motor name="{hinge}" joint="{hinge}"'
                         f' gear="{torque[name]:.10g}"/>')
    lines.append("  </actuator>")
    lines.append("  <sensor>")
    lines += [f'    <contact name="floor_{g}" geom1="floor" geom2="{g}" data="found" num="1"/>'
              for g in FOOT_CONTACT_GEOMS]
    lines.append("  </sensor>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


