"""``evo-design motion check`` as a user runs it: per-clip records, the summary line, and a
broken file that fails on its own while the batch goes on (exit 1)."""
import json

from cli_runner import run
from motion_files import walk_bvh


def test_motion_check_reports_every_clip_and_goes_on_past_a_broken_file(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    walk_bvh(folder / "walkbvh.bvh")
    (folder / "broken.bvh").write_text("garbage")
    proc = run("motion", "check", str(folder), "humanoid3d_backflip", "humanoid3d_nothing",
               "--json", check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    lines = proc.stdout.strip().splitlines()
    records, summary = json.loads(lines[-2]), json.loads(lines[-1])
    assert [r["name"] for r in records] == ["walkbvh", "humanoid3d_backflip"]
    for r in records:
        assert r["cleaned"] is False and r["moved_mm"] == 0.0
        assert r["rest_pose"] == {"source": "zero pose"} and r["source_fps"] > 0
        assert r["before"]["max_penetration_mm"] == r["max_penetration_mm"]
        assert r["p95_penetration_mm"] <= r["max_penetration_mm"]
        assert r["frames"] > 30 and r["scene"] is False
    flip = records[1]
    assert flip["max_penetration_mm"] > 10.0 and "-" in flip["worst_pair"]   # knees meet hands
    assert summary["clips"] == 2 and summary["cleaned"] is False and summary["scene"] == []
    assert summary["rest_guessed"] == []
    assert [r["fps_source"] for r in records] == ["header", "frame durations"]
    failed = {f["spec"]: f["error"] for f in summary["failed"]}
    assert set(failed) == {str(folder), "humanoid3d_nothing"}
    assert str(folder / "broken.bvh") in failed[str(folder)]
    assert "no clip named 'humanoid3d_nothing'" in failed["humanoid3d_nothing"]
    assert summary["worst"][0]["clip"] == "humanoid3d_backflip"
    assert summary["worst"][0]["pair"] == flip["worst_pair"]
    assert summary["median_max_penetration_mm"] > 0.0
    assert summary["max_joint_limit_excess_deg"] < 0.5     # the import projects into the limits
    assert proc.stderr.strip().splitlines()[-1].startswith("evo-design motion check: 2 failed")


def test_motion_check_of_good_clips_exits_0_with_a_table():
    proc = run("motion", "check", "humanoid3d_walk")
    lines = proc.stdout.strip().splitlines()
    assert lines[0].split()[:4] == ["clip", "frames", "max", "mm"]
    assert lines[1].startswith("humanoid3d_walk")
    assert "rate from" in lines[0] and "rest pose" in lines[0]
    assert lines[1].split()[-3:] == ["durations", "zero", "pose"]   # "frame durations", "zero pose"
    summary = json.loads(lines[-1])
    assert summary["clips"] == 1 and summary["failed"] == []
    assert summary["rest_guessed"] == [] and summary["fps_sources"] == {"frame durations": 1}
    assert "cleaning" in run("motion", "check", "--help").stdout


def test_motion_check_clean_contacts_measures_the_cleaned_clip_beside_the_imported():
    proc = run("motion", "check", "humanoid3d_backflip", "humanoid3d_walk", "--clean-contacts",
               "--json")
    lines = proc.stdout.strip().splitlines()
    records, summary = json.loads(lines[-2]), json.loads(lines[-1])
    flip = next(r for r in records if r["name"] == "humanoid3d_backflip")
    assert flip["cleaned"] is True and flip["before"]["max_penetration_mm"] > 10.0
    assert flip["max_penetration_mm"] < 0.2 * flip["before"]["max_penetration_mm"]
    assert 0.0 < flip["moved_mm"] <= flip["moved_max_mm"]
    assert summary["cleaned"] is True
    assert summary["before"]["median_max_penetration_mm"] >= summary["median_max_penetration_mm"]
    assert summary["worst_moved"]["clip"] in ("humanoid3d_backflip", "humanoid3d_walk")
