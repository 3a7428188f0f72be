"""The evo-design command line, called the way a user calls it."""
import json
import subprocess
import sys

import mujoco
import pytest

from bodies import Design


def run(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "evo_design.cli", *args], capture_output=True,
                          text=True, timeout=300)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def test_body_writes_model_meshes_design_and_summary(tmp_path):
    out = tmp_path / "body"
    proc = run("body", "--out", str(out), "--set", "weight=1.2", "--set", "gear.all=2",
               "--set", "beta.gender=0", "--set", "length.L_Knee=1.1")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["nbody"] == 25 and summary["nu"] == 69
    m = mujoco.MjModel.from_xml_path(str(out / "humanoid.xml"))
    assert m.body_mass.sum() == pytest.approx(summary["mass_kg"], rel=1e-4)
    assert summary["height_m"] > 1.7
    d = Design.load(out / "design.json")
    assert d["weight"] == 1.2 and d.group("gear")["Head"] == 2.0 and d["length.Knee"] == 1.1
    # the written design rebuilds the same body
    proc2 = run("body", "--out", str(tmp_path / "again"), "--design", str(out / "design.json"))
    assert json.loads(proc2.stdout.strip().splitlines()[-1])["mass_kg"] == summary["mass_kg"]


@pytest.mark.parametrize("setting,message", [
    ("gear.L_Tail=2", "unknown design field 'gear.L_Tail'"),
    ("weight=9", "'weight' = 9.0 is outside its bounds [0.6, 1.6]"),
    ("density.L_Hand=abc", "'abc' is not a number"),
    ("height", "expected KEY=VALUE"),
])
def test_body_rejects_bad_settings(tmp_path, setting, message):
    proc = run("body", "--out", str(tmp_path / "x"), "--set", setting, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert not (tmp_path / "x" / "humanoid.xml").exists()


def test_design_default_and_random_print_designs():
    default = Design.from_json(run("design", "default").stdout)
    assert default == Design.default()
    a = Design.from_json(run("design", "random", "--seed", "7").stdout)
    b = Design.from_json(run("design", "random", "--seed", "7").stdout)
    c = Design.from_json(run("design", "random", "--seed", "8").stdout)
    assert a == b != c
    sym = Design.from_json(run("design", "random", "--seed", "7", "--symmetric").stdout)
    assert sym.is_symmetric()


def test_help_says_what_and_defaults():
    for cmd in (["--help"], ["body", "--help"], ["design", "--help"]):
        text = run(*cmd).stdout
        assert "usage: evo-design" in text
    assert "default: the base design" in run("body", "--help").stdout
