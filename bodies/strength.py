"""Motor strength that follows the body's size, as muscle does.

A joint's torque limit (N*m, each of its hinges' motors at |ctrl| = 1) is

    limit[j] = BASE_GEAR[j] x gear[j] x factor[j]

clipped to ``LIMIT_RANGE`` x ``BASE_GEAR[j]``, where ``BASE_GEAR`` is the base body's
(``bodies.skeleton``), ``gear[j]`` the design's field, now strength relative to a typical
person of that build (1 = typical), and ``factor[j]`` what the build itself allows:

    factor[j] = (A[p] / A_base[p]) ** 1.5  x  M(beta.muscle)

* ``p`` is the segment that holds the muscles driving joint ``j``: the one above it (the thigh
  for the knee, the shank for the ankle, the forearm for the wrist, the pelvis for the hip and
  the lowest spine joint, the chest for the neck and collars; ``MUSCLE_SEGMENT``).
* A muscle's force follows its physiological cross-section and its moment arm the width of
  the joint it crosses, which grows as the square root of that cross-section: torque ~ A x
  sqrt(A) = A^1.5. For geometrically similar bodies this is the classic isometric law, force
  ~ L^2, arm ~ L, torque ~ L^3.
* ``A[p]`` is the segment's frame cross-section: the area of the ellipse with the second
  moments of its points projected on the plane normal to its bone (``cross_sections``),
  divided by what Anny's fat and muscle phenotypes (``beta.weight``, ``beta.muscle``) do to the
  base body's cross-section there (``phenotype_ratios``), so that fat is tissue, not muscle,
  and the muscle phenotype acts through ``M`` alone. Under the design's fields it is exactly:
  ``height`` s -> s^2, ``size`` k of the segment -> k^2, ``length`` of a one-child segment
  -> unchanged (a longer muscle of the same cross-section is not stronger), ``length`` l of
  the pelvis or chest (scaled whole) -> l^2; ``weight`` and ``density`` (more or denser
  tissue) leave it unchanged. The other phenotypes (gender, age, stature, proportions) act
  through the shape Anny gives them.
* ``M(m) = 1.25 ** (2 m - 1)``: 1 at the base body's 0.5; 0.8 and 1.25 at 0 and 1, the span
  of fat-free mass index from about 16 to 25 kg/m^2 around a typical 20 (the upper end is the
  drug-free limit of Kouri et al. 1995, Clin. J. Sport Med. 5:223): at a fixed frame, muscle
  mass is cross-section x length, so torque follows it.

So a body scaled uniformly by s has every limit scaled by s^3 (its mass too: strength per kg
is unchanged), and the base body's limits are exactly ``BASE_GEAR``.

The clip: the law compounds (a chest 1.5x long and 2x thick on a 1.25x body is 28x as
strong, with gear 4 on top); a motor stays within ``LIMIT_RANGE``, 0.25-4x the base body's,
the range the old ``gear`` box spanned, which the controller trained over and which simulates
stably at dt = 1/450 s with the hinges' 0.1 kg*m^2 armature
(``tests/bodies/test_random_designs.py``). Where gear x factor leaves that range the clip
binds and the motor's ``gear`` field (and the build's fields, up to where it stops binding)
has no effect on it. What holds:

* Free box: the clip binds wherever gear x factor leaves 0.25-4. It does on most random
  designs (100 of 100 uniform over the box, 54% of their motors; measured).
* Human preset (``evo_design.presets``): the clip never binds for a body of the preset. The
  preset bounds every motor's gear x factor to ``LIMIT_RANGE`` (its fields alone do not: gear
  2 on a thigh 1.3x thick is 4.39x the base knee at scale 1, and before that bound 27 of 86
  feasible random designs of the preset's box had a motor clipped, 3% of their motors); a
  search keeps each ``gear`` in the part of 0.5-2 that meets it
  (``evo_design.presets.Preset.keep_strength``), so gear keeps its effect. Over the preset's
  corners for the product (Anny's 32 phenotype corners, each with the height scale, the
  thickness of every muscle-holding segment, the pelvis and chest length and gear all at
  their top or all at their bottom, then projected onto the preset's stature and BMI), the
  build alone gives 0.13-4.5x, inside the 0.125-8x that gear 0.5-2 can bring to 0.25-4x; a
  build beyond it is not a body of the preset (infeasible to a search).
"""
from __future__ import annotations

import functools

import numpy as np

from bodies.design import Design
from bodies.geometry import BodyGeometry, _bone_axes, design_geometry
from bodies.skeleton import ACTUATED_JOINTS, BASE_GEAR, JOINTS, PARENTS

MUSCLE_SEGMENT: dict[str, str] = {j: JOINTS[PARENTS[JOINTS.index(j)]] for j in ACTUATED_JOINTS}
"""Actuated joint -> the segment whose cross-section sets its strength (the one above it)."""

MUSCLE_SPAN = 1.25
"""M(1) / M(0.5) = M(0.5) / M(0): strength of the most muscular phenotype over a typical one."""

LIMIT_RANGE = (0.25, 4.0)
"""A torque limit over the base body's, at least and at most (see the module docstring)."""

_GRID = np.linspace(0.0, 1.0, 11)
"""Phenotype values at which ``phenotype_ratios`` is measured (linear in between)."""


def cross_sections(geometry: BodyGeometry) -> np.ndarray:
    """(24,) each segment's cross-section across its bone axis, m^2: pi x the product of the
    standard deviations of its points along the two principal directions normal to the bone
    (the area of the ellipse of the same second moments). A linear map of the segment scales
    it by the determinant of the map restricted to that plane."""
    u = _bone_axes(geometry.joints)                                   # (24, 3)
    helper = np.where(np.abs(u[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    a = np.cross(u, helper)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(u, a)
    out = np.empty(len(JOINTS))
    for i, points in enumerate(geometry.points):
        plane = (points - points.mean(axis=0)) @ np.stack([a[i], b[i]], axis=1)   # (n, 2)
        c = plane.T @ plane / (len(points) - 1)
        out[i] = np.pi * np.sqrt(max(c[0, 0] * c[1, 1] - c[0, 1] * c[1, 0], 0.0))
    return out


@functools.lru_cache(maxsize=1)
def _base_cross_sections() -> np.ndarray:
    return cross_sections(design_geometry(Design.default()))


@functools.lru_cache(maxsize=2)
def _ratio_table(phenotype: str) -> np.ndarray:
    """(11, 24) cross-sections of the base body with ``beta.<phenotype>`` at each grid value,
    over the base body's."""
    base = _base_cross_sections()
    return np.stack([cross_sections(design_geometry(
        Design.default().with_values({f"beta.{phenotype}": float(v)}))) / base for v in _GRID])


def phenotype_ratios(phenotype: str, value: float) -> np.ndarray:
    """(24,) what ``beta.<phenotype>`` = ``value`` does to the base body's cross-sections
    (measured at 11 values on [0, 1], linear in between)."""
    table = _ratio_table(phenotype)
    return np.array([np.interp(value, _GRID, table[:, i]) for i in range(len(JOINTS))])


def muscle_factor(muscle: float) -> float:
    """M(m) = ``MUSCLE_SPAN`` ** (2 m - 1)."""
    return float(MUSCLE_SPAN ** (2.0 * muscle - 1.0))


def strength_factors(design: Design, geometry: BodyGeometry | None = None) -> dict[str, float]:
    """Actuated joint -> ``factor[j]`` of the module docstring (1 for every joint of the base
    body); ``geometry``: ``design_geometry(design)`` where the caller has it."""
    if geometry is None:
        geometry = design_geometry(design)
    beta = design.group("beta")
    frame = (cross_sections(geometry) / _base_cross_sections()
             / phenotype_ratios("weight", beta["weight"])
             / phenotype_ratios("muscle", beta["muscle"]))
    m = muscle_factor(beta["muscle"])
    return {j: float(frame[JOINTS.index(MUSCLE_SEGMENT[j])] ** 1.5 * m) for j in ACTUATED_JOINTS}


def torque_limits(design: Design, geometry: BodyGeometry | None = None) -> dict[str, float]:
    """Actuated joint -> the torque limit of each of its hinges' motors, N*m."""
    factors = strength_factors(design, geometry)
    gear = design.group("gear")
    lo, hi = LIMIT_RANGE
    return {j: BASE_GEAR[j] * min(max(gear[j] * factors[j], lo), hi) for j in ACTUATED_JOINTS}
