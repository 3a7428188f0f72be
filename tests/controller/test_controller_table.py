"""scripts/controller_table.py: controllers compared on the clips every row of a split holds."""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from controller.rollouts import ClipResult, summarize


def _script():
    spec = importlib.util.spec_from_file_location(
        "controller_table", Path(__file__).resolve().parents[2] / "scripts" / "controller_table.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module            # its dataclass looks its module up
    spec.loader.exec_module(module)
    return module


def _result(clip, category, success, mpjpe, residual):
    return ClipResult(clip=clip, category=category, frames=60, success=success, mpjpe=mpjpe,
                      mpjpe_g=2 * mpjpe, accel=5.0, resets=0 if success else 1,
                      first_failure=-1 if success else 30, residual_bw=residual,
                      success_max=success, residual_action_bw=3 * residual, residual_steps=0.9)


def _write(path, results):
    path.write_text("clip table ...\n" + json.dumps(summarize(results)) + "\n")   # as --json prints
    return path


def test_rows_are_compared_on_the_clips_both_hold_and_bad_files_are_named(tiny_controller, tmp_path, capsys):
    table = _script()
    wide = [_result("walk_1", "walk", True, 30.0, 0.2), _result("flip_1", "flip", False, 120.0, 0.1),
            _result("val_only", "walk", False, 90.0, 0.3)]      # a clip the other row lacks
    narrow = [_result("walk_1", "walk", True, 20.0, 0.1), _result("flip_1", "flip", True, 60.0, 0.05)]
    a, b = _write(tmp_path / "a.txt", wide), _write(tmp_path / "b.txt", narrow)
    rows = [table.read_row("old", str(tiny_controller), [f"train={a}"]),
            table.read_row("new", str(tiny_controller), [f"train={b}"])]
    assert [r.clip for r in rows[0].evals["train"]] == ["walk_1", "flip_1", "val_only"]
    s = table.summaries(rows)
    assert s[("old", "train")]["clips"] == 2 and s[("old", "train")]["success_rate"] == 0.5
    assert s[("old", "train")]["mpjpe"] == pytest.approx(75.0)
    assert s[("new", "train")]["success_rate"] == 1.0
    assert s[("new", "train")]["residual_bw"] == pytest.approx(0.075)
    assert table.summaries(rows, all_clips=True)[("old", "train")]["clips"] == 3
    text = table.tables(rows, clips=["flip_1", "nowhere"])
    assert "| old | foot |" in text and "train (2) | 50.0% | 50.0% | 75.0 / 150.0 | 5.0 | 0.150 (90%) |" in text
    assert "| flip | 0/1 / 0.100 | 1/1 / 0.050 |" in text
    assert "| flip_1 | fail 120.0 (train) | ok 60.0 (train) |" in text and "| nowhere | - | - |" in text
    (tmp_path / "bad.txt").write_text("not json\n")
    code = table.main(["--row", "x", str(tiny_controller), f"train={tmp_path / 'bad.txt'}"])
    assert code == 2 and f"{tmp_path / 'bad.txt'}: not a `controller eval --json` output" in capsys.readouterr().err
    code = table.main(["--row", "x", str(tiny_controller), str(a)])
    assert code == 2 and "is not SPLIT=FILE" in capsys.readouterr().err
