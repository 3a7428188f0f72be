"""The evo-design command line, called the way a user calls it."""
import json
import re

import mujoco
import numpy as np
import pytest

from bodies import Design
from cli_runner import run
from motion_files import walk_bvh


def _xml_gears(path) -> np.ndarray:
    return np.array([float(g) for g in re.findall(r'<motor name="[^"]+" joint="[^"]+" gear="([^"]+)"',
                                                  path.read_text())])


def test_body_cmd_scaled_to_0_8_has_every_limit_at_0_512(tmp_path):
    run("body", "--out", str(tmp_path / "base"))
    run("body", "--out", str(tmp_path / "small"), "--set", "height=0.8")
    run("body", "--out", str(tmp_path / "heavy"), "--set", "weight=1.2")
    base = _xml_gears(tmp_path / "base" / "humanoid.xml")
    assert len(base) == 69
    np.testing.assert_allclose(_xml_gears(tmp_path / "small" / "humanoid.xml") / base, 0.512,
                               rtol=1e-9)
    np.testing.assert_array_equal(_xml_gears(tmp_path / "heavy" / "humanoid.xml"), base)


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


def test_motion_import_list_and_preview(tmp_path):
    from controller.motion.library import builtin_motion_files
    walk = next(p for p in builtin_motion_files() if p.stem == "humanoid3d_walk")
    bad = tmp_path / "humanoid3d_bad.txt"
    bad.write_text('{"Frames": [[1, 2]]}')
    out = tmp_path / "clips"
    proc = run("motion", "import", str(walk), str(bad), "--out", str(out), "--mirror", "--no-cache",
               check=False)
    assert proc.returncode == 1                     # one file failed: the good one is imported
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert (summary["imported"], summary["failed"], summary["skipped"]) == (1, 1, 0)
    assert summary["categories"] == {"walk": 1}
    assert "humanoid3d_bad.txt, frame 0" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["humanoid3d_walk.npz", "humanoid3d_walk_mirror.npz"]
    listing = run("motion", "list", str(out)).stdout
    assert "humanoid3d_walk_mirror" in listing and "walk" in listing
    from dataclasses import replace
    from controller.motion.clip import Clip
    walked = Clip.load(out / "humanoid3d_walk.npz")
    assert walked.meta["scene"] is False and walked.meta["format"] == "deepmimic"   # kept in the file
    replace(walked, name="walk_on_a_box", root_pos=walked.root_pos + [0.0, 0.0, 0.5],
            meta={}).save(out / "walk_on_a_box.npz")
    listing = run("motion", "list", str(out)).stdout.splitlines()
    assert re.fullmatch(r"walk_on_a_box\s+walk\s+38\s+1\.23\s+scene", listing[-3])
    assert listing[-2].startswith("scene clips (they stand on something that is not the floor; "
                                  "out of the splits") and listing[-2].endswith(": walk_on_a_box")
    assert json.loads(listing[-1])["scene"] == ["walk_on_a_box"]
    kept = run("motion", "list", str(out), "--include-scene").stdout.splitlines()
    assert re.fullmatch(r"walk_on_a_box\s+walk\s+38\s+1\.23\s+(train|val|test)", kept[-3])
    png = tmp_path / "walk.png"
    proc = run("motion", "preview", "humanoid3d_walk", "--out", str(png))
    import imageio.v3 as iio
    img = iio.imread(png)
    assert img.shape[0] == 480 and img.shape[1] == 6 * 480
    assert img.std() > 10  # a picture, not a blank frame
    assert run("motion", "preview", "humanoid3d_nothing", "--out", str(png), check=False).returncode == 2


def test_motion_commands_report_missing_inputs(tmp_path):
    proc = run("motion", "import", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o"), "--no-cache",
               check=False)
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["failed"] == 1 and "no such file or folder" in proc.stderr
    assert proc.returncode == 1 and f"1 file failed: {tmp_path / 'nowhere'}" in proc.stderr
    proc = run("motion", "preview", str(tmp_path / "gone.bvh"), "--out", str(tmp_path / "x.png"), check=False)
    assert proc.returncode == 2 and "gone.bvh: no such file" in proc.stderr
    proc = run("motion", "preview", "humanoid3d_walk", "--out", str(tmp_path / "x.gif"), check=False)
    assert proc.returncode == 2 and "must be a .png or an .mp4" in proc.stderr


def test_motion_import_exits_1_when_every_file_fails(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "broken.bvh").write_text("garbage")
    proc = run("motion", "import", str(folder), "--out", str(tmp_path / "out"), "--no-cache",
               check=False)
    assert proc.returncode == 1
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert (summary["imported"], summary["failed"], summary["written"]) == (0, 1, 0)
    assert f"1 file failed: {folder / 'broken.bvh'}" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_motion_import_of_a_mixed_folder_imports_the_good_file_and_exits_1(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    walk_bvh(folder / "walk.bvh")
    (folder / "broken.bvh").write_text("garbage")
    out = tmp_path / "out"
    proc = run("motion", "import", str(folder), "--out", str(out), "--no-cache", check=False)
    assert proc.returncode == 1
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert (summary["imported"], summary["failed"], summary["written"]) == (1, 1, 1)
    assert sorted(p.name for p in out.iterdir()) == ["walk.npz"]
    last = proc.stderr.strip().splitlines()[-1]
    assert last == f"evo-design motion import: 1 file failed: {folder / 'broken.bvh'}"
    assert "walk.bvh" not in last


def _main(*argv):
    """``evo-design ARGV`` in this process: (exit status, stderr)."""
    import contextlib
    import io
    from evo_design.cli import main
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(list(argv))
    return code, err.getvalue()


def _raising(monkeypatch, error):
    """``Design.default`` (what ``design default`` calls) raises ``error``."""
    def default(cls):
        raise error
    monkeypatch.setattr(Design, "default", classmethod(default))


@pytest.mark.parametrize("error", [RuntimeError("a bug"), ValueError("a bug"), KeyError("a bug")])
def test_an_error_that_is_not_bad_input_propagates(monkeypatch, error):
    _raising(monkeypatch, error)
    with pytest.raises(type(error), match="a bug"):
        _main("design", "default")


def test_bad_input_is_status_2_with_its_message(monkeypatch):
    from bodies.errors import InputError
    from controller.motion.library import ClipNotFound
    from evo_design.cli import OptionError

    class LookupInputError(InputError, KeyError):
        pass

    for error, message in ((InputError("design.json: no such field"), "design.json: no such field"),
                           (OptionError("--jobs must be >= 1, got 0"), "--jobs must be >= 1, got 0"),
                           (ClipNotFound("no clip 'x' in the library"), "no clip 'x' in the library"),
                           (LookupInputError("no clip 'y'"), "no clip 'y'")):
        _raising(monkeypatch, error)
        code, err = _main("design", "default")
        assert code == 2 and err == f"evo-design design: error: {message}\n"


def test_option_errors_are_status_2(tmp_path):
    code, err = _main("compare", "--clip", "humanoid3d_walk", "--budget", "10", "--seeds", "0",
                      "--out", str(tmp_path / "c"))
    assert code == 2 and err == "evo-design compare: error: --seeds must be >= 1, got 0\n"
    code, err = _main("search", "--clip", "humanoid3d_walk", "--test-clips", "-1",
                      "--out", str(tmp_path / "s"))
    assert code == 2 and "--test-clips must be >= 0, got -1" in err


def test_controller_eval_and_play(tiny_controller, tmp_path):
    from controller.motion.library import builtin_motion_files
    walk = next(p for p in builtin_motion_files() if p.name == "humanoid3d_walk.txt")
    proc = run("controller", "eval", "--checkpoint", str(tiny_controller), "--clips", str(walk),
               "--json", "--jobs", "1")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(summary) >= {"success_rate", "mpjpe", "mpjpe_g", "accel", "per_clip"}
    assert summary["clips"] == 1 and summary["per_clip"][0]["clip"] == "humanoid3d_walk"
    assert summary["mpjpe"] > 0 and 0.0 <= summary["success_rate"] <= 1.0
    # a small body: --relative-positions judges it as the search does (errors in base heights)
    from controller.checkpoint import Controller
    from controller.motion.library import MotionLibrary
    from evo_design.evaluator import evaluate_pair
    small = Design.default().with_values({"height": 0.8})
    small.save(tmp_path / "small.json")
    clip = MotionLibrary.load([str(walk)])[0]["humanoid3d_walk"]
    judged = evaluate_pair(Controller.load(tiny_controller), small, clip)
    got = {}
    for flag in ([], ["--relative-positions"]):
        proc = run("controller", "eval", "--checkpoint", str(tiny_controller), "--clips", str(walk),
                   "--design", str(tmp_path / "small.json"), "--json", "--jobs", "1", *flag)
        got[bool(flag)] = json.loads(proc.stdout.strip().splitlines()[-1])["mpjpe"]
    assert got[True] == pytest.approx(judged.mpjpe, rel=1e-9) and got[False] != got[True]
    # the split the checkpoint recorded (built-in walk and run, mirrored: one test clip or none)
    proc = run("controller", "eval", "--checkpoint", str(tiny_controller), "--split", "train",
               "--json", "--jobs", "2", "--mirrored")
    assert json.loads(proc.stdout.strip().splitlines()[-1])["clips"] >= 1
    # a controller trained on the cleaned references is judged on them (the walk's swinging
    # feet lifted off the floor: another reference, another score)
    from controller.checkpoint import Controller as _C
    cleaned = _C.load(tiny_controller)
    cleaned.info["clean_contacts"] = True
    cleaned.save(tmp_path / "cleaned.pt")
    scores = {}
    for ckpt in (tiny_controller, tmp_path / "cleaned.pt"):
        proc = run("controller", "eval", "--checkpoint", str(ckpt), "--split", "train", "--json",
                   "--jobs", "1")
        scores[ckpt] = {c["clip"]: c["mpjpe"] for c in json.loads(proc.stdout.strip().splitlines()[-1])["per_clip"]}
    assert scores[tiny_controller].keys() == scores[tmp_path / "cleaned.pt"].keys()
    assert scores[tiny_controller] != scores[tmp_path / "cleaned.pt"]
    # --references judges a controller on the other references: the same scores as the other's
    for ckpt, refs, same in ((tiny_controller, "cleaned", tmp_path / "cleaned.pt"),
                             (tmp_path / "cleaned.pt", "imported", tiny_controller)):
        proc = run("controller", "eval", "--checkpoint", str(ckpt), "--split", "train", "--json",
                   "--jobs", "1", "--references", refs)
        got = {c["clip"]: c["mpjpe"] for c in json.loads(proc.stdout.strip().splitlines()[-1])["per_clip"]}
        assert got == pytest.approx(scores[same], rel=1e-9)
    walk_mpjpe = {}                        # files too are imported as it trained on them
    for ckpt, flag in ((tmp_path / "cleaned.pt", []), (tiny_controller, ["--references", "cleaned"])):
        proc = run("controller", "eval", "--checkpoint", str(ckpt), "--clips", str(walk), "--json",
                   "--jobs", "1", *flag)
        walk_mpjpe[ckpt] = json.loads(proc.stdout.strip().splitlines()[-1])["mpjpe"]
    assert walk_mpjpe[tiny_controller] == pytest.approx(walk_mpjpe[tmp_path / "cleaned.pt"], rel=1e-9)
    assert walk_mpjpe[tiny_controller] != pytest.approx(summary["mpjpe"], rel=1e-6)
    proc = run("controller", "eval", "--checkpoint", str(tiny_controller), "--split", "val",
               "--jobs", "1", check=False)           # one clip per category: no validation clip
    assert proc.returncode == 2 and "no clips of the val split" in proc.stderr
    png = tmp_path / "walk.png"
    proc = run("controller", "play", "humanoid3d_walk", "--checkpoint", str(tiny_controller),
               "--out", str(png))
    assert png.stat().st_size > 10_000 and "mpjpe" in json.loads(proc.stdout.strip().splitlines()[-1])


def test_controller_commands_report_bad_input(tiny_controller, tmp_path):
    from controller.motion.library import builtin_motion_files
    bad = tmp_path / "bad.pt"
    bad.write_text("nope")
    proc = run("controller", "eval", "--checkpoint", str(bad), "--clips", "x.bvh", check=False)
    assert proc.returncode == 2 and "bad.pt" in proc.stderr
    proc = run("controller", "eval", "--checkpoint", str(tiny_controller), "--rfc", "root",
               "--clips", str(builtin_motion_files()[0]),
               "--json", "--jobs", "1", check=False)
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["errors"] == 1 and "needs 121" in summary["per_clip"][0]["error"]


def test_controller_eval_exits_1_naming_the_clips_that_did_not_import(tiny_controller, tmp_path):
    from controller.motion.library import builtin_motion_files
    walk = next(p for p in builtin_motion_files() if p.name == "humanoid3d_walk.txt")
    broken = tmp_path / "broken.bvh"
    broken.write_text("HIERARCHY\nROOT Hips\n{\n")         # cut short: no MOTION section
    proc = run("controller", "eval", "--checkpoint", str(tiny_controller), "--clips", str(walk),
               str(broken), "--json", "--jobs", "1", check=False)
    assert proc.returncode == 1
    summary = json.loads(proc.stdout.strip().splitlines()[-1])     # the good clip is scored
    assert summary["clips"] == 1 and summary["per_clip"][0]["clip"] == "humanoid3d_walk"
    assert summary["mpjpe"] > 0
    assert (f"evo-design controller eval: 1 file failed to import, not scored: {broken}"
            in proc.stderr.splitlines())
    assert "broken.bvh" in next(line for line in proc.stderr.splitlines()
                                if line.startswith("failed: "))
    alone = run("controller", "eval", "--checkpoint", str(tiny_controller), "--clips", str(broken),
                "--jobs", "1", check=False)
    assert alone.returncode == 1 and alone.stdout == ""
    assert f"1 file failed to import, not scored: {broken}" in alone.stderr
