"""Controllers, training states and design models are tensors and plain data, read with torch's
weights-only loader (``controller.files``): a crafted file that would run a command is refused
without running it, wherever such a file is opened (``controller eval``, ``design-for``, a
training resume); a file of the old format is refused with the command that converts it, and
the converted controller acts bit for bit as the old one."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cli_runner import run

ROOT = Path(__file__).resolve().parents[2]


class _RunsACommand:
    """Unpickling this runs ``touch MARKER`` (through ``os.system``)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def _crafted(path: Path, marker: Path, **entries) -> Path:
    """A torch file that looks like ``entries`` and carries a command that touches ``marker``."""
    torch.save({**entries, "payload": _RunsACommand(marker)}, path)
    return path


def _sha256(path: Path) -> str:
    import hashlib
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _old_format(ctrl_path: Path, out: Path) -> Path:
    """``ctrl_path`` (a converted controller) written as the old ``Controller.save`` wrote it:
    the observation statistics as numpy arrays, the rest as it is."""
    st = torch.load(ctrl_path, weights_only=True)
    st["info"] = {k: v for k, v in st["info"].items() if k != "converted_from_sha256"}
    st["obs_norm"] = {**st["obs_norm"], "mean": st["obs_norm"]["mean"].numpy().copy(),
                      "var": st["obs_norm"]["var"].numpy().copy()}
    torch.save(st, out)
    return out


def test_to_plain_keeps_every_value_and_refuses_objects():
    from controller.files import to_plain
    a = np.random.default_rng(0).standard_normal((3, 4))
    plain = to_plain({"a": a, "n": np.float64(0.1), "i": np.int64(3), "l": [np.float32(2.5), (1, "x")],
                      "t": torch.ones(2)})
    assert isinstance(plain["a"], torch.Tensor) and plain["a"].dtype == torch.float64
    assert np.array_equal(np.asarray(plain["a"]), a)
    assert type(plain["n"]) is float and plain["n"] == 0.1 and type(plain["i"]) is int
    assert plain["l"] == [2.5, (1, "x")] and torch.equal(plain["t"], torch.ones(2))
    with pytest.raises(TypeError, match=r"state\['d'\]\[0\]: pathlib.*PosixPath is not plain data"):
        to_plain({"d": [Path("x")]}, where="state")
    with pytest.raises(TypeError, match="Python objects"):
        to_plain(np.array([None]))


def test_the_shipped_files_are_tensors_and_plain_data():
    from controller.checkpoint import SHIPPED
    from evo_design.cli.design_for_cmd import DEFAULT_MODEL
    for path in (SHIPPED, DEFAULT_MODEL):
        assert torch.serialization.get_unsafe_globals_in_checkpoint(path) == [], path
        torch.load(path, weights_only=True)


def test_a_crafted_controller_is_refused_without_running(tmp_path):
    marker = tmp_path / "ran"
    evil = _crafted(tmp_path / "evil.pt", marker, kind="evo-design controller")
    proc = run("controller", "eval", "--checkpoint", str(evil), "--clips", str(tmp_path),
               check=False)
    assert proc.returncode == 2, proc.stderr
    assert not marker.exists()
    assert f"error: {evil}: refused" in proc.stderr and "posix.system" in proc.stderr, proc.stderr


def test_a_crafted_design_model_is_refused_without_running(tmp_path):
    marker = tmp_path / "ran"
    evil = _crafted(tmp_path / "model.pt", marker, format="evo-design design model 1")
    proc = run("design-for", "--clip", "humanoid3d_walk", "--model", str(evil), "--jobs", "1",
               "--test-clips", "0", "--out", str(tmp_path / "out"), check=False)
    assert proc.returncode == 2, proc.stderr
    assert not marker.exists()
    assert f"{evil}: refused: not a design model" in proc.stderr and "posix.system" in proc.stderr


def test_a_crafted_training_state_is_refused_on_resume_without_running(tmp_path):
    marker = tmp_path / "ran"
    out = tmp_path / "run"
    out.mkdir()
    _crafted(out / "checkpoint.pt", marker, net={}, describe={}, config={})
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "train_controller.py"), "--out",
                           str(out), "--resume", "--max-iterations", "1"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert not marker.exists()
    assert f"error: {out / 'checkpoint.pt'}: refused" in proc.stderr and "posix.system" in proc.stderr


def test_a_crafted_design_model_training_state_is_refused_on_resume(tmp_path):
    from evo_design.amortised.train import DesignModelConfig, ModelTrainer
    from evo_design.errors import SettingError
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    marker = tmp_path / "ran"
    _crafted(tmp_path / "state.pt", marker, format="evo-design design-model state 1")
    with pytest.raises(SettingError, match=r"state\.pt: refused.*posix\.system"):
        ModelTrainer([lib["humanoid3d_walk"]], evaluator=None, config=DesignModelConfig(),
                     out=tmp_path, resume=True)
    assert not marker.exists()


def test_an_old_controller_is_refused_until_converted_and_then_acts_bit_for_bit(tmp_path):
    from controller.checkpoint import SHIPPED, ActorCritic, Controller, ObsNormalizer
    old = _old_format(SHIPPED, tmp_path / "old.pt")
    proc = run("controller", "eval", "--checkpoint", str(old), "--clips", str(tmp_path), check=False)
    assert proc.returncode == 2
    assert "old file format" in proc.stderr and f"evo-design controller convert {old}" in proc.stderr
    assert "runs any code" in proc.stderr                      # converting trusts the file

    new = tmp_path / "new.pt"
    proc = run("controller", "convert", str(old), str(new))
    assert '"kind": "controller"' in proc.stdout and "weights_only=False" in proc.stderr
    assert run("controller", "convert", str(old), str(new), check=False).returncode == 2  # kept

    st = torch.load(old, weights_only=False)                   # the old file, as it was read
    net = ActorCritic.from_description(st["describe"])
    net.load_state_dict(st["actor"], strict=False)
    norm = ObsNormalizer(net.obs_dim)
    norm.load_state_dict(st["obs_norm"])
    before = Controller(net=net, norm=norm, env=Controller.env_from_dict(st["env"]), info=st["info"])
    after = Controller.load(new)
    obs = norm.mean + norm.std * 1.5 * np.random.default_rng(0).standard_normal((64, net.obs_dim))
    a, b = before.act(obs), after.act(obs)
    assert a.shape == (64, net.act_dim) and np.array_equal(a, b)
    assert np.array_equal(Controller.load(SHIPPED).act(obs), b)
    assert after.env == before.env
    assert after.info == {**before.info, "converted_from_sha256": _sha256(old)}
    assert after.norm.mean.dtype == np.float64 and np.array_equal(after.norm.var, norm.var)


def test_convert_refuses_what_is_not_a_project_file(tmp_path):
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pt")
    proc = run("controller", "convert", str(tmp_path / "other.pt"), str(tmp_path / "new.pt"),
               check=False)
    assert proc.returncode == 2 and "not an evo-design controller" in proc.stderr
    assert not (tmp_path / "new.pt").exists()


def test_an_old_training_state_is_converted_and_resumes_as_it_was(tiny_controller, tmp_path):
    """The trainer's checkpoint of the old format (statistics and hard-negative scores as numpy
    arrays) is refused on resume, and once converted holds the same values as plain data."""
    from controller.checkpoint import CheckpointError, read_checkpoint
    from controller.files import convert_old_file
    st = torch.load(tiny_controller.parent / "checkpoint.pt", weights_only=True)
    old = dict(st)
    old["obs_norm"] = {**st["obs_norm"], "mean": st["obs_norm"]["mean"].numpy()}
    old["hard"] = {**st["hard"], "s": st["hard"]["s"].numpy()}
    torch.save(old, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match="old file format.*controller convert"):
        read_checkpoint(tmp_path / "old.pt")
    assert convert_old_file(tmp_path / "old.pt", tmp_path / "new.pt") == "controller training state"
    new = read_checkpoint(tmp_path / "new.pt")
    assert new.keys() == st.keys() and new["iteration"] == st["iteration"]
    for part in ("obs_norm", "hard"):
        for k, v in st[part].items():
            assert torch.equal(torch.as_tensor(new[part][k]), torch.as_tensor(v)), (part, k)
    assert all(torch.equal(new["net"][k], v) for k, v in st["net"].items())
