"""bodies: a design D -> a physically valid MuJoCo humanoid on the 24-joint SMPL skeleton.

Anny's skinned mesh (the shape beta) is cut into the 24 SMPL segments, each a convex hull, posed
into a T-pose with every body frame aligned with the world; the design then scales, weighs and
motorises it (see ``bodies.design``). Imports nothing from ``controller`` or ``evo_design``.
"""
import os as _os

# MuJoCo picks its OpenGL back end when it is first imported, and this package imports it
# first: on a machine without a display, offscreen rendering goes through EGL.
if not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

from bodies.design import FIELDS, Design, DesignError, read_designs_csv, write_designs_csv
from bodies.humanoid import BodyBuildError, Humanoid, build_humanoid
from bodies.skeleton import ACTUATED_JOINTS, JOINTS, PARENTS

__all__ = [
    "ACTUATED_JOINTS", "FIELDS", "JOINTS", "PARENTS", "BodyBuildError", "Design", "DesignError",
    "Humanoid", "build_humanoid", "read_designs_csv", "write_designs_csv",
]
