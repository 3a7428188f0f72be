"""Design D -> a compiled MuJoCo humanoid, and its export (MJCF + OBJ meshes + design.json)."""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from bodies.design import Design
from bodies.geometry import BodyGeometry, design_geometry
from bodies.errors import InputError
from bodies.mjcf import humanoid_xml, mesh_assets
from bodies.skeleton import ARMS_DOWN_POSE, JOINTS, PARENTS


class BodyBuildError(InputError, RuntimeError):
    """A design whose humanoid MuJoCo cannot compile (the message says why)."""


NO_EXCLUDE = int(np.iinfo(np.int32).max)
"""An exclude signature that matches no body pair (MuJoCo's are ``(body1 << 16) + body2``)."""


@dataclass
class Humanoid:
    """A design's compiled humanoid. ``model`` stands in the T-pose with its soles on z = 0;
    ``body_ids[i]`` is the MuJoCo body of SMPL joint ``JOINTS[i]`` (MuJoCo numbers bodies
    depth-first, not in SMPL's order).

    ``model`` is compiled once with an exclude slot for every segment pair that may need one
    (``candidate_pairs``): the first ``len(excludes)`` of ``model.exclude_signature`` are the
    excluded pairs, sorted as MuJoCo's collision filter reads them, and the rest are
    ``NO_EXCLUDE``. The exported ``humanoid.xml`` (``xml``, which lists ``excludes`` only, and
    the segments' points as OBJ meshes) compiles to a model that moves as this one does,
    bitwise (``tests/bodies/test_body.py``)."""

    design: Design
    geometry: BodyGeometry
    model: mujoco.MjModel
    excludes: list[tuple[str, str]]
    body_ids: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.body_ids = np.array([self.model.body(n).id for n in JOINTS])

    @functools.cached_property
    def xml(self) -> str:
        """The MJCF document of the export, its meshes the OBJ files of ``assets``."""
        return humanoid_xml(self.design, self.geometry, excludes=self.excludes)

    @functools.cached_property
    def assets(self) -> dict[str, bytes]:
        """OBJ bytes of the segments' points by file name, as ``xml`` references them."""
        return mesh_assets(self.geometry)

    @functools.cached_property
    def hull_points(self) -> tuple[np.ndarray, ...]:
        """Per segment, the points that are vertices of its convex hull (world frame, T-pose):
        the vertices MuJoCo's hull graph names (``mesh_graph``), in the segments' order."""
        m, out = self.model, []
        for i, points in enumerate(self.geometry.points):
            adr = m.mesh_graphadr[m.geom_dataid[m.body_geomadr[self.body_ids[i]]]]
            n = m.mesh_graph[adr]
            out.append(points[np.sort(m.mesh_graph[adr + 2 + n: adr + 2 + 2 * n])])
        return tuple(out)

    @property
    def mass_kg(self) -> float:
        return float(self.model.body_mass.sum())

    @property
    def height_m(self) -> float:
        return self.geometry.height

    def summary(self) -> dict:
        """The numbers a person checks first: mass, height and the model's sizes."""
        return {
            "mass_kg": round(self.mass_kg, 4),
            "height_m": round(self.height_m, 4),
            "nbody": int(self.model.nbody),
            "njnt": int(self.model.njnt),
            "nu": int(self.model.nu),
            "ngeom": int(self.model.ngeom),
            "excluded_pairs": [list(p) for p in self.excludes],
        }

    def export(self, out_dir: str | Path) -> Path:
        """Write ``humanoid.xml`` with its OBJ meshes beside it and ``design.json``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for name, data in self.assets.items():
            (out / name).write_bytes(data)
        path = out / "humanoid.xml"
        path.write_text(self.xml)
        self.design.save(out / "design.json")
        return path


def rest_overlaps(model: mujoco.MjModel) -> list[tuple[str, str]]:
    """Body pairs whose geoms interpenetrate in either rest pose, the T-pose (qpos0) or
    ``ARMS_DOWN_POSE`` (floor contacts aside), among the pairs ``model`` does not exclude."""
    data = mujoco.MjData(model)
    pairs = set()
    for pose in ({}, ARMS_DOWN_POSE):
        data.qpos[:] = model.qpos0
        for hinge, angle in pose.items():
            data.qpos[model.jnt_qposadr[model.joint(hinge).id]] = angle
        mujoco.mj_forward(model, data)
        for c in data.contact[: data.ncon]:
            b1, b2 = sorted((int(model.geom_bodyid[c.geom1]), int(model.geom_bodyid[c.geom2])))
            if b1 != 0 and c.dist < 0.0:
                pairs.add((model.body(b1).name, model.body(b2).name))
    return _in_joint_order(pairs)


def _in_joint_order(pairs) -> list[tuple[str, str]]:
    order = {name: i for i, name in enumerate(JOINTS)}
    return sorted((tuple(sorted(p, key=order.get)) for p in pairs), key=lambda p: (order[p[0]], order[p[1]]))


def tree_neighbours() -> list[tuple[str, str]]:
    """Segment pairs two links apart in the skeleton: siblings (the thighs and the lower
    spine under the pelvis; the neck and the collars under the upper spine) and grandparent
    and grandchild (the pelvis and the middle spine). Their hulls meet through soft tissue
    at the joints between them — a thigh against the belly at every hip flexion, a collar
    against the neck in most frames — which rigid hulls turn into contacts no human has.
    MuJoCo itself leaves out only parent and child."""
    pairs = set()
    for i, p in enumerate(PARENTS):
        if p < 0:
            continue
        if PARENTS[p] >= 0:
            pairs.add((PARENTS[p], i))
        pairs.update((j, i) for j in range(i) if PARENTS[j] == p)
    return sorted((JOINTS[a], JOINTS[b]) for a, b in sorted(pairs))


@functools.cache
def candidate_pairs() -> tuple[tuple[str, str], ...]:
    """Every segment pair that is not parent and child (MuJoCo never collides those): the
    pairs an exclude slot is compiled for."""
    return tuple((JOINTS[a], JOINTS[b]) for a in range(len(JOINTS)) for b in range(a + 1, len(JOINTS))
                 if PARENTS[b] != a and PARENTS[a] != b)


def set_excludes(model: mujoco.MjModel, pairs) -> None:
    """Make ``model`` exclude exactly the body ``pairs`` (names) from collision, in the exclude
    slots it was compiled with (at least as many as ``pairs``)."""
    ids = sorted({tuple(sorted((model.body(a).id, model.body(b).id))) for a, b in pairs})
    if len(ids) > model.nexclude:
        raise ValueError(f"{len(ids)} excluded pairs but the model has {model.nexclude} slots")
    sig = model.exclude_signature
    sig[:] = NO_EXCLUDE
    sig[:len(ids)] = [(b1 << 16) + b2 for b1, b2 in ids]


def _compile(spec: mujoco.MjSpec) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as err:
        raise BodyBuildError(f"MuJoCo cannot compile this design's humanoid: {err}") from None


def humanoid_spec(design: Design, geometry: BodyGeometry,
                  excludes: tuple[tuple[str, str], ...] = ()) -> mujoco.MjSpec:
    """The design's MJCF parsed, with one mesh per segment given as its points in the body's
    frame (MuJoCo computes the convex hull, its volume and inertia, from them)."""
    spec = mujoco.MjSpec.from_string(humanoid_xml(design, geometry, excludes=excludes,
                                                  mesh_files=False))
    for i, name in enumerate(JOINTS):
        mesh = spec.add_mesh()
        mesh.name = name
        mesh.uservert = geometry.local_points(i).ravel().tolist()  # float32 in MuJoCo
    return spec


def build_humanoid(design: Design) -> Humanoid:
    """Compile ``design``'s humanoid: its phenotype's segments scaled by its fields, with
    self-contact between segments more than two links apart (``tree_neighbours``) except the
    pairs that overlap at rest (``rest_overlaps``). One compile: the overlaps are found with
    every exclude slot empty, then written into the slots (``set_excludes``)."""
    geometry = design_geometry(design)
    model = _compile(humanoid_spec(design, geometry, candidate_pairs()))
    set_excludes(model, ())
    excludes = _in_joint_order(set(rest_overlaps(model)) | set(tree_neighbours()))
    set_excludes(model, excludes)
    return Humanoid(design=design, geometry=geometry, model=model, excludes=excludes)
