"""Design D -> a compiled MuJoCo humanoid, and its export (MJCF + STL meshes + design.json)."""
from __future__ import annotations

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


@dataclass
class Humanoid:
    """A design's compiled humanoid. ``model`` stands in the T-pose with its soles on z = 0;
    ``body_ids[i]`` is the MuJoCo body of SMPL joint ``JOINTS[i]`` (MuJoCo numbers bodies
    depth-first, not in SMPL's order)."""

    design: Design
    geometry: BodyGeometry
    xml: str
    assets: dict[str, bytes]
    model: mujoco.MjModel
    excludes: list[tuple[str, str]]
    body_ids: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.body_ids = np.array([self.model.body(n).id for n in JOINTS])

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
        """Write ``humanoid.xml`` with its STL meshes beside it and ``design.json``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for name, data in self.assets.items():
            (out / name).write_bytes(data)
        path = out / "humanoid.xml"
        path.write_text(self.xml)
        self.design.save(out / "design.json")
        return path


def _compile(xml: str, assets: dict[str, bytes]) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_string(xml, assets)
    except ValueError as err:
        raise BodyBuildError(f"MuJoCo cannot compile this design's humanoid: {err}") from None


def rest_overlaps(model: mujoco.MjModel) -> list[tuple[str, str]]:
    """Body pairs whose geoms interpenetrate in either rest pose, the T-pose (qpos0) or
    ``ARMS_DOWN_POSE`` (floor contacts aside)."""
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


def build_humanoid(design: Design) -> Humanoid:
    """Compile ``design``'s humanoid: hulls from its phenotype, scaled by its fields, with
    self-contact between segments more than two links apart (``tree_neighbours``) except the
    pairs that overlap at rest (``rest_overlaps``)."""
    geometry = design_geometry(design)
    assets = mesh_assets(geometry)
    probe = _compile(humanoid_xml(design, geometry), assets)
    order = {name: i for i, name in enumerate(JOINTS)}
    excludes = sorted(set(rest_overlaps(probe)) | set(tree_neighbours()),
                      key=lambda p: (order[p[0]], order[p[1]]))
    if excludes:
        xml = humanoid_xml(design, geometry, excludes=excludes)
        model = _compile(xml, assets)
    else:
        xml, model = humanoid_xml(design, geometry), probe
    return Humanoid(design=design, geometry=geometry, xml=xml, assets=assets, model=model,
                    excludes=excludes)
