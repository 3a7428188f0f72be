"""A design's standing height, mass and motor strength without compiling its humanoid: what a
search checks a design against the user's constraints with (``evo_design.constraints``) and
the plausibility figures are computed from (``evo_design.report.plausibility``).

Height is the T-pose's top above the sole (``BodyGeometry.height``); mass is each segment's
hull volume (SciPy's Qhull on the segment's points, the hull MuJoCo makes of them) times its
density and the design's weight scale, as MuJoCo computes it: the same to ~1e-8 relative
(``tests/bodies/test_measures.py``), in ~20-40 ms against the ~46 ms of a build. Height is
linear in the design's ``height`` scale and mass in ``weight`` x ``height``^3, which is how a
constraint is met by changing those two fields alone.
"""
from __future__ import annotations

from dataclasses import dataclass

from scipy.spatial import ConvexHull

from bodies.design import Design
from bodies.geometry import BodyGeometry, design_geometry
from bodies.skeleton import ACTUATED_JOINTS, JOINTS, hinge_names
from bodies.strength import torque_limits


@dataclass(frozen=True)
class BodyMeasures:
    height_m: float   # standing height in the T-pose, m
    mass_kg: float    # total mass, kg
    torque_nm: float  # the sum of the motors' torque limits, N*m (each hinge's gear x |ctrl| <= 1)

    @property
    def bmi(self) -> float:
        """Body-mass index, kg/m^2."""
        return self.mass_kg / self.height_m ** 2


def measure(design: Design) -> BodyMeasures:
    """The height, mass and torque sum of ``design``'s humanoid (see the module docstring)."""
    geometry = design_geometry(design)
    density = design.group("density")
    mass = sum(ConvexHull(p).volume * density[name] for p, name in zip(geometry.points, JOINTS))
    return BodyMeasures(height_m=geometry.height, mass_kg=float(mass * design.weight),
                        torque_nm=torque_sum(design, geometry))


def torque_sum(design: Design, geometry: BodyGeometry | None = None) -> float:
    """The sum of the motors' torque limits of ``design``, N*m: every hinge of a joint has a
    motor of the joint's limit (``bodies.strength.torque_limits``, as ``bodies.mjcf`` writes)."""
    limits = torque_limits(design, geometry)
    return float(sum(len(hinge_names(j)) * limits[j] for j in ACTUATED_JOINTS))
