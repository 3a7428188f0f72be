import os
import sys

# The physics helpers live beside the tests.
sys.path.insert(0, os.path.dirname(__file__))

# MuJoCo picks its OpenGL back end when it is first imported, and ``bodies`` sets MUJOCO_GL=egl
# (on a machine without a display) before it imports MuJoCo; a test module that imports
# ``mujoco`` before ``bodies`` (tests/evo_design/test_cli.py) would otherwise leave every
# in-process render of the run without a context (tests/evo_design/test_plots.py in CI).
import bodies  # noqa: E402,F401

import pytest


@pytest.fixture(scope="session")
def tiny_controller(tmp_path_factory):
    """A one-iteration controller (small net) on the built-in walk and run: real, if untrained."""
    from controller.train.export import export_controller
    from controller.motion.library import builtin_motion_files
    from controller.train.config import TrainConfig
    from controller.train.ppo import Trainer
    out = tmp_path_factory.mktemp("ctrl")
    walk = [str(p) for p in builtin_motion_files() if p.name in ("humanoid3d_walk.txt", "humanoid3d_run.txt")]
    trainer = Trainer(TrainConfig(out=str(out), motions=walk, mirrored=False, n_workers=1,
                                  envs_per_worker=4, steps_per_env=32, stages="foot:1e6",
                                  hidden=[32, 32], torch_threads=1))
    trainer.run(max_iterations=1)
    return export_controller(trainer.ckpt_path, out / "controller.pt")
