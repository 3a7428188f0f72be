"""Convex hulls of the segment point clouds, with outward-facing triangles.

SciPy's Qhull (the library trimesh itself calls) on the raw points, then each facet turned to
face outwards; trimesh's own ``convex_hull`` does the same plus mesh repair, several times
slower, and a design -> model build has a budget of 100 ms.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from bodies.anny_mesh import PHENOTYPES, segmented_body


@dataclass(frozen=True)
class Hull:
    """A closed convex triangle mesh: vertices (n, 3) metres, faces (m, 3) counter-clockwise
    seen from outside."""

    vertices: np.ndarray
    faces: np.ndarray

    @property
    def volume(self) -> float:
        """Volume in m^3 (divergence theorem over the outward triangles)."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def convex_hull(points: np.ndarray) -> Hull:
    """The convex hull of ``points`` (n >= 4, not coplanar), facets oriented outwards."""
    qh = ConvexHull(points)
    used = qh.vertices
    remap = np.full(len(points), -1)
    remap[used] = np.arange(len(used))
    faces = remap[qh.simplices]
    verts = points[used]
    a, b, c = (verts[faces[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    inward = np.einsum("ij,ij->i", normal, qh.equations[:, :3]) < 0
    faces[inward] = faces[inward][:, [0, 2, 1]]
    return Hull(vertices=verts, faces=faces)


@dataclass(frozen=True)
class HullBody:
    """The rest T-pose body as 24 hulls plus joint positions (see ``SegmentedBody``)."""

    hulls: tuple[Hull, ...]
    joints: np.ndarray
    mesh_height: float


@functools.lru_cache(maxsize=64)
def _hull_body(phenotype_items: tuple[tuple[str, float], ...]) -> HullBody:
    body = segmented_body(dict(phenotype_items))
    return HullBody(hulls=tuple(convex_hull(p) for p in body.points), joints=body.joints,
                    mesh_height=body.mesh_height)


def hull_body(phenotype: dict[str, float]) -> HullBody:
    """Hulls of Anny's 24 segments for ``phenotype`` (cached per phenotype)."""
    return _hull_body(tuple((k, float(phenotype[k])) for k in PHENOTYPES))
