"""What the import reads and says (issue 40): the rate is the file's own unless it is the cgspeed
CMU conversions' known wrong header; a rig whose zero pose does not stand gets our T-pose laid
out on its bones, and where the rest is still a guess the clip says so; two files with one name
get two clip names and nothing is overwritten."""
from __future__ import annotations

import functools
import json
import shutil
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from cli_runner import run
from evo_design.cli.motion_cmd import _clash, _rest_label
from controller.motion import rest_pose
from controller.motion.categories import cmu_fps
from controller.motion.formats.bvh import parse_bvh, read_bvh
from controller.motion.importing import ImportOptions, import_clip, not_motion_reason
from controller.motion.library import (MotionLibrary, builtin_motion_files, expand_paths,
                                       import_paths, rest_guessed, unique_names)
from controller.motion.rate import capture_rate, is_cgspeed_rig
from controller.motion.retarget import default_body
from controller.motion.rest_pose import pose_angles
from rig_bvh_files import RIGS, cgspeed, write_rig_bvh
from shared_data import SHARED_MOTIONS, requires_shared
from test_bvh_rigs import SAME_CLIP_MM, _difference_mm

MOTIONS_MORE = SHARED_MOTIONS.parent / "motions_more"


@functools.lru_cache(maxsize=None)
def _builtin(name):
    return import_clip(next(p for p in builtin_motion_files() if p.stem == name))


def _bvh(tmp_path, stem, rig, *, clip="humanoid3d_walk", fps=None, **kw):
    """``clip`` written through ``rig`` as ``stem.bvh``, its header saying ``fps`` (default the
    clip's own 30) over the same frames."""
    source = _builtin(clip)
    if fps is not None:
        source = replace(source, fps=float(fps))
    (tmp_path / stem).parent.mkdir(parents=True, exist_ok=True)
    return write_rig_bvh(tmp_path / f"{stem}.bvh", rig, source, default_body(), **kw)


# ------------------------------------------------------------------------------------- rate

def test_cgspeed_header_of_120_for_a_trial_captured_at_60_takes_the_table(tmp_path):
    """The same cgspeed-rig frames with a 120 Hz header: named 60_01 (CMU: 60) they play at
    60, named 02_01 (CMU: 120) at the header's 120; with a 60 Hz header the header stands."""
    rig = cgspeed(default_body())
    assert is_cgspeed_rig(rig.names())
    salsa = import_clip(_bvh(tmp_path, "60_01", rig, fps=120))
    walk = import_clip(_bvh(tmp_path, "02_01", rig, fps=120))
    n = _builtin("humanoid3d_walk").n_frames
    assert (cmu_fps("60_01"), cmu_fps("02_01")) == (60.0, 120.0)
    assert salsa.source_fps == 60.0 and salsa.meta["fps_source"].startswith("cmu-table: header says 120")
    assert salsa.n_frames == (n - 1) // 2 + 1                      # 30 Hz from 60: every 2nd frame
    assert walk.source_fps == 120.0 and walk.meta["fps_source"] == "header"
    assert walk.n_frames == (n - 1) // 4 + 1
    assert any("known error" in w for w in salsa.meta["warnings"])
    report = import_paths([tmp_path / "60_01.bvh"], cache=None)
    assert report.summary()["fps_corrected"] == {"60_01": salsa.meta["fps_source"]}
    resampled = import_clip(_bvh(tmp_path / "sixty", "60_01", rig, fps=60))
    assert resampled.source_fps == 60.0 and resampled.meta["fps_source"] == "header"


def test_a_name_alone_decides_nothing(tmp_path):
    """Another rig named like a CMU trial keeps its header, 60 or 120, and is warned; --fps
    overrides everything."""
    rig = RIGS["mixamo"](default_body())
    assert not is_cgspeed_rig(rig.names())
    iclone = import_clip(_bvh(tmp_path, "02_01", rig, fps=60))       # a re-export at 60
    assert iclone.source_fps == 60.0 and iclone.meta["fps_source"] == "header"
    assert any("named like CMU trial 02_01" in w for w in iclone.meta["warnings"])
    other = import_clip(_bvh(tmp_path, "60_01", rig, fps=120))
    assert other.source_fps == 120.0 and other.meta["fps_source"] == "header"
    forced = import_clip(tmp_path / "60_01.bvh", options=ImportOptions(fps=90.0))
    assert forced.source_fps == 90.0 and forced.meta["fps_source"] == "option"
    with pytest.raises(Exception, match="not positive"):
        import_clip(tmp_path / "60_01.bvh", options=ImportOptions(fps=-1.0))


def test_deepmimic_frame_durations_win_over_a_cmu_name(tmp_path):
    """DeepMimic JSON of CMU 88_06 at 30 fps (CMU: 60): its frame durations, not the table."""
    src = next(p for p in builtin_motion_files() if p.stem == "humanoid3d_walk")
    clip = import_clip(shutil.copy(src, tmp_path / "88_06.txt"))
    assert clip.source_fps == pytest.approx(_builtin("humanoid3d_walk").source_fps)
    assert clip.meta["fps_source"] == "frame durations"
    assert clip.n_frames == _builtin("humanoid3d_walk").n_frames


def test_amc_rates():
    """An AMC's :SAMPLES-PER-SECOND is its rate; one without takes the CMU table for a CMU
    trial name, else 120 with a warning."""
    def motion(name, fps, fps_from):
        return SimpleNamespace(name=name, fmt="amc", fps=fps, fps_from=fps_from, joint_names=["root"])
    assert capture_rate(motion("throw_1", 30.0, "header")) == (30.0, "header", [])
    fps, why, warns = capture_rate(motion("88_01", 30.0, "header"))   # resampled: kept, warned
    assert (fps, why) == (30.0, "header") and "named like CMU trial 88_01" in warns[0]
    fps, why, warns = capture_rate(motion("88_01", 120.0, "default"))
    assert fps == 60.0 and why.startswith("cmu-table: an AMC states no rate") and not warns
    fps, why, warns = capture_rate(motion("throw_1", 120.0, "default"))
    assert fps == 120.0 and why.startswith("default") and "states no frame rate" in warns[0]
    assert capture_rate(motion("HDM_bd_hop_001_120", 120.0, "name"))[:2] == (120.0, "name")


# -------------------------------------------------------------------------------- rest pose

def _angles(positions, joint_map, names):
    index = {n: k for k, n in enumerate(names)}
    return pose_angles(positions[None], {s: index[j] for s, j in joint_map.items()})


def test_turned_rest_frames_get_our_t_pose_laid_on_their_bones(tmp_path):
    """A rig whose rest frames are turned onto its bones (CC_Base, no T-pose frame): the rest
    is our T-pose's shape (legs, knees, torso, arms to within 0.5 deg), not the walk's most
    standing frame (knees bent), and the clip says so, unflagged."""
    path = _bvh(tmp_path, "cc_walk", RIGS["cc"](default_body()))
    m = read_bvh(path)
    assert m.rest_pose["source"] == "offsets" and m.rest_pose["frame_stands"]
    assert not m.rest_pose["guessed"] and m.rest_pose["bones_turned_deg"] > 30
    rest = _angles(m.rest_positions, m.joint_map, m.joint_names)
    body = default_body().geometry.joints
    from bodies.skeleton import JOINTS
    ours = pose_angles(body[None], {n: k for k, n in enumerate(JOINTS)})
    for field in ("legs", "knees", "torso", "arms", "elbows"):
        assert getattr(rest, field)[0] == pytest.approx(getattr(ours, field)[0], abs=0.5), field
    clip = import_clip(path)
    assert clip.meta["rest_pose"] == m.rest_pose and not rest_guessed(clip)


@pytest.mark.parametrize("name, bound_mm", [("humanoid3d_backflip", 1.0), ("humanoid3d_dance_a", SAME_CLIP_MM)])
def test_offsets_rest_imports_the_same_motion(tmp_path, name, bound_mm):
    """Through CC_Base's turned rig and through Mixamo's world-aligned one, the same clip.
    Measured (mean / max mm): backflip 0.19 / 0.30 (2.64 / 4.10 with the most standing frame
    as the rest, before issue 40), dance_a 6.09 / 14.8 (6.13 / 20.6)."""
    body = default_body()
    ref = import_clip(_bvh(tmp_path, f"{name}_mixamo", RIGS["mixamo"](body), clip=name))
    clip = import_clip(_bvh(tmp_path, f"{name}_cc", RIGS["cc"](body), clip=name, turned_frames=True, seed=3))
    assert clip.meta["rest_pose"]["source"] == "offsets"
    mean, worst = _difference_mm(clip, ref)
    assert mean < bound_mm and worst < bound_mm, (mean, worst)


def test_a_rest_from_a_pose_that_does_not_stand_is_flagged(tmp_path):
    """A crawl on the turned rig has no standing frame: the rest is laid out from one that does
    not stand, guessed, in the warnings, the meta and ``rest_guessed``."""
    path = _bvh(tmp_path, "cc_crawl", RIGS["cc"](default_body()), clip="humanoid3d_crawl")
    m = read_bvh(path)
    assert m.rest_pose["source"] == "offsets" and m.rest_pose["guessed"]
    assert not m.rest_pose["frame_stands"] and m.rest_pose["deg_from_standing"] > 30
    assert any("GUESSED" in w for w in m.warnings)


def test_where_the_offsets_do_not_stand_the_motion_frame_is_a_guess_said_so(tmp_path, monkeypatch):
    """Offsets that give no standing rest (forced here: the frame's own pose) leave the most
    standing frame as the rest, recorded as a guess with its distance from standing."""
    path = _bvh(tmp_path, "cc_crawl", RIGS["cc"](default_body()), clip="humanoid3d_crawl")
    monkeypatch.setattr(rest_pose, "standing_from_offsets",
                        lambda motion, frame: (motion.global_rotations[frame], 0.0))
    m = read_bvh(path)
    assert m.rest_pose["source"] == "motion frame" and m.rest_pose["guessed"]
    assert m.rest_pose["deg_from_standing"] > 30 and "knees bent" in m.rest_pose["pose"]
    assert any(w.startswith("rest pose GUESSED from frame") for w in m.warnings)


def test_zero_pose_and_t_pose_frame_are_recorded(tmp_path):
    m = read_bvh(_bvh(tmp_path, "mixamo", RIGS["mixamo"](default_body())))
    assert m.rest_pose == {"source": "zero pose"}
    m = read_bvh(_bvh(tmp_path, "cc_t", RIGS["cc"](default_body()), t_pose_frame=True))
    assert m.rest_pose == {"source": "t-pose frame", "frame": 0}


# ------------------------------------------------------------------------------------ names

def test_unique_names_qualify_only_what_clashes():
    assert unique_names(["m/indian/04.bvh", "m/martial/04.bvh", "m/x/05.bvh"]) == [
        "indian_04", "martial_04", "05"]
    assert unique_names(["a/x/06.bvh", "b/x/06.bvh"]) == ["a_x_06", "b_x_06"]
    assert unique_names(["indian/04.bvh", "martial/04.bvh", "indian_04.bvh"]) == [
        "indian_04", "martial_04", "indian_04_2"]
    assert unique_names(["a/04.bvh", "a/04.amc"]) == ["a_04", "a_04_2"]


def test_two_files_with_one_name_give_two_clips_and_nothing_is_overwritten(tmp_path):
    body = default_body()
    src = tmp_path / "in"
    _bvh(src, "indian/04", RIGS["mixamo"](body))
    _bvh(src, "martial/04", RIGS["rokoko"](body), clip="humanoid3d_dance_a")
    _bvh(src, "05", RIGS["mixamo"](body), clip="humanoid3d_backflip")
    cache = str(tmp_path / "cache")         # the CLI runs below find the clips imported here
    report = import_paths([src], cache=cache)
    assert sorted(c.name for c in report.clips) == ["05", "indian_04", "martial_04"]
    assert sorted(report.renamed) == [(str(src / "indian" / "04.bvh"), "indian_04"),
                                      (str(src / "martial" / "04.bvh"), "martial_04")]
    assert MotionLibrary(report.clips).names() == ["05", "indian_04", "martial_04"]

    out = tmp_path / "out"
    proc = run("motion", "import", str(src), "--out", str(out), "--cache", cache, "--jobs", "1")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["written"] == 3 == len(list(out.glob("*.npz")))
    assert summary["renamed"] == {str(src / "indian" / "04.bvh"): "indian_04",
                                  str(src / "martial" / "04.bvh"): "martial_04"}
    assert "renamed: " + str(src / "martial" / "04.bvh") in proc.stderr
    assert summary["fps_sources"] == {"header": 3} and summary["fps_corrected"] == {}
    assert summary["rest_pose_sources"] == {"zero pose": 3} and summary["rest_guessed"] == []
    # the same folder again would replace its own clips; nothing else is replaced
    clip = next(c for c in report.clips if c.name == "05")
    assert _clash(out / "05.npz", clip, []) is None
    assert "written by another clip" in _clash(out / "05.npz", clip, [out / "05.npz"])
    (out / "notes.npz").write_text("mine")
    assert "is not a clip file" in _clash(out / "notes.npz", clip, [])
    # another file that would give one of those names: refused, the old clip kept
    before = (out / "05.npz").read_bytes()
    other = tmp_path / "other"
    _bvh(other, "05", RIGS["mixamo"](body))
    proc = run("motion", "import", str(other), "--out", str(out), "--cache", cache, "--jobs", "1", check=False)
    assert proc.returncode == 1
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["written"] == 0 and summary["failed"] == 1
    assert f"{out / '05.npz'} exists and holds a clip from {src / '05.bvh'}" in proc.stderr
    assert (out / "05.npz").read_bytes() == before


def test_motion_check_flags_a_guessed_rest(tmp_path):
    crawl = _bvh(tmp_path, "cc_crawl", RIGS["cc"](default_body()), clip="humanoid3d_crawl")
    proc = run("motion", "check", str(crawl), "humanoid3d_walk", "--json")
    records, summary = (json.loads(x) for x in proc.stdout.strip().splitlines()[-2:])
    assert summary["rest_guessed"] == ["cc_crawl"]
    assert records[0]["rest_pose"]["guessed"] and records[1]["rest_pose"] == {"source": "zero pose"}
    assert records[1]["fps_source"] == "frame durations" and records[0]["source_fps"] == 30.0
    assert "rest pose guessed: cc_crawl" in proc.stderr
    assert _rest_label(records[0]["rest_pose"]).startswith("GUESSED offsets")
    assert _rest_label({"source": "motion frame", "frame": 7, "deg_from_standing": 41.2}) == (
        "GUESSED frame 7 (41 deg)")
    assert _rest_label(records[1]["rest_pose"]) == "zero pose"


# ------------------------------------------------------------------------------ shared data

def _motion_files(root):
    return [f for f in expand_paths([root]) if not_motion_reason(f) is None]


@requires_shared
def test_the_shared_librarys_names_do_not_change():
    """Splits and the shipped controller's records name ../shared/motions' clips by stem."""
    files = _motion_files(SHARED_MOTIONS)
    assert len(files) > 250
    assert unique_names(files) == [f.stem for f in files]


@requires_shared
def test_the_shared_librarys_rates_do_not_change():
    """Every CMU-named file in ../shared/motions keeps the rate the old rule gave (the CMU
    table's): the salsa's 120 Hz header is the cgspeed error, the samples' 120 is right."""
    for path in sorted((SHARED_MOTIONS / "cmu_bvh").rglob("*.bvh")):
        data = parse_bvh(path)
        motion = SimpleNamespace(name=path.stem, fmt="bvh", fps=data.fps, fps_from="header",
                                 joint_names=data.joint_names)
        fps, why, _ = capture_rate(motion)
        assert fps == cmu_fps(path.stem), (path, fps, why)
        assert why.startswith("cmu-table") == path.stem.startswith("60_"), (path, why)


@pytest.mark.skipif(not MOTIONS_MORE.is_dir(), reason=f"needs {MOTIONS_MORE}")
def test_motions_more_names_are_unique_and_only_clashes_are_qualified():
    files = _motion_files(MOTIONS_MORE)
    names = unique_names(files)
    assert len(set(names)) == len(names)
    renamed = {f.relative_to(MOTIONS_MORE).as_posix(): n for f, n in zip(files, names) if n != f.stem}
    indian = {k: v for k, v in renamed.items() if k.startswith("papagina_acLSTM/")}
    assert indian["papagina_acLSTM/train_data_bvh/indian/04.bvh"] == "indian_04"
    assert indian["papagina_acLSTM/train_data_bvh/martial/04.bvh"] == "martial_04"
    assert len(indian) == 8                                 # four pairs
