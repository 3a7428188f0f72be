"""``search --report``: the page built in a process of its own under a time limit, beside a
search that ran with two loky workers; a report that fails or runs out of time is a warning and
the finished search still exits 0 with its JSON line."""
import json
import sys
import time
from pathlib import Path

import psutil
import pytest

from cli_runner import run
from evo_design.cli.search_cmd import run_limited

CLIP = "humanoid3d_jump"      # built in, 53 frames: 52 control steps a design


def _builtin() -> str:
    """The built-in clips' folder (the tiny controller's own library holds the walk and run)."""
    from controller.motion.library import builtin_motion_files
    return str(builtin_motion_files()[0].parent)


def _last_json(stdout: str) -> dict:
    return json.loads(stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def searched(tiny_controller, tmp_path_factory):
    """The issue's command (``search --clip humanoid3d_jump --test-clips 2 --jobs 2 --report``)
    with the tiny controller and a budget of the base body and two generations of 4."""
    out = tmp_path_factory.mktemp("report") / "jump"
    proc = run("search", "--clip", CLIP, "--budget", str(52 * 9), "--popsize", "4",
               "--test-clips", "2", "--jobs", "2", "--report", "--checkpoint",
               str(tiny_controller), "--library", _builtin(), "--parsimony-steps", "0",
               "--no-progress", "--out", str(out))
    return out, proc


def test_search_report_with_two_workers_writes_the_page(searched):
    out, proc = searched
    line = _last_json(proc.stdout)
    assert line["evaluations"] == 9 and line["steps"] == 52 * 9
    assert line["report"] == str(out / "report.html") and line["report_status"] == "written"
    assert 0 < line["report_seconds"] < line["seconds"]
    assert f"report: {out / 'report.html'}" in proc.stdout.splitlines()
    page = (out / "report.html").read_text(encoding="utf-8")
    assert CLIP in page and (out / "character.glb").stat().st_size > 0
    assert "warning: the search is finished" not in proc.stderr


def test_a_report_past_its_time_limit_is_a_warning_and_the_search_exits_0(searched,
                                                                          tiny_controller):
    out, _ = searched
    (out / "report.html").unlink()
    # the same search resumed (every design is in its store: nothing runs again), its page
    # given half a second: the report's process is killed while it is still starting
    proc = run("search", "--clip", CLIP, "--budget", str(52 * 9), "--popsize", "4",
               "--test-clips", "2", "--jobs", "2", "--report", "--report-timeout", "0.5",
               "--checkpoint", str(tiny_controller), "--library", _builtin(),
               "--parsimony-steps", "0", "--no-progress", "--out", str(out), "--resume")
    line = _last_json(proc.stdout)                  # exit 0 (run checks it), the line printed
    assert line["report"] is None and line["report_status"] == "timed out"
    assert 0.5 <= line["report_seconds"] < 10
    assert line["evaluations"] == 9 and (out / "result.json").is_file()
    assert (f"warning: the search is finished and saved, but its report page is not: not "
            f"written within --report-timeout 0.5 s (its process was killed); "
            f"`evo-design report {out}` builds it later") in proc.stderr
    assert not (out / "report.html").exists() and "report: " not in proc.stdout
    bad = run("search", "--clip", CLIP, "--budget", "100", "--report", "--report-timeout", "0",
              "--checkpoint", str(tiny_controller), "--out", str(out.parent / "bad"), check=False)
    assert bad.returncode == 2 and "--report-timeout must be > 0 seconds, got 0" in bad.stderr
    assert not (out.parent / "bad").exists()        # refused before anything ran


def test_run_limited_kills_the_whole_group_past_the_limit(tmp_path):
    pid_file = tmp_path / "pid"
    script = (f"import subprocess, sys, time; p = subprocess.Popen(['sleep', '60']); "
              f"open({str(pid_file)!r}, 'w').write(str(p.pid)); time.sleep(60)")
    t0 = time.perf_counter()
    code, stdout, seconds = run_limited([sys.executable, "-c", script], timeout=2.0)
    assert code is None and stdout == "" and 2.0 <= seconds < 10
    assert time.perf_counter() - t0 < 10
    grandchild = int(pid_file.read_text())
    deadline = time.time() + 5                      # reparented, then reaped by init
    while time.time() < deadline:
        try:
            if psutil.Process(grandchild).status() == psutil.STATUS_ZOMBIE:
                break
        except psutil.NoSuchProcess:
            break
        time.sleep(0.05)
    else:
        raise AssertionError(f"the report's own child {grandchild} outlived the limit")


def test_run_limited_passes_a_failure_through(tmp_path):
    code, stdout, _ = run_limited([sys.executable, "-c", "print('partial'); raise SystemExit(3)"],
                                  timeout=30.0)
    assert code == 3 and stdout == "partial\n"
    code, stdout, _ = run_limited([sys.executable, "-c", "print('{\"report\": \"x\"}')"],
                                  timeout=30.0)
    assert code == 0 and json.loads(stdout) == {"report": "x"}


def test_a_failed_report_is_a_warning_naming_how_to_build_it(tmp_path, capsys):
    from evo_design.cli.search_cmd import write_report_apart
    empty = tmp_path / "not_a_search"
    empty.mkdir()
    outcome = write_report_apart(empty, library=None, timeout=120.0)
    assert outcome.status == "failed" and outcome.path is None
    assert outcome.entry() == {"report": None, "report_status": "failed",
                               "report_seconds": round(outcome.seconds, 3)}
    err = capsys.readouterr().err
    assert (f"warning: the search is finished and saved, but its report page is not: "
            f"`evo-design report {empty}` exited 2; `evo-design report {empty}` builds it "
            f"later") in err
