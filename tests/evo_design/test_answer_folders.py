"""evo_design.amortised.folders on a search folder: first success and the best-so-far MPJPE
track read off history.csv (design-for folders: test_design_model.py, on a real one)."""
import csv
import json

import pytest

from evo_design.amortised.folders import read_search, target_clip


def _search_folder(path, rows, clips=("walk",)):
    path.mkdir()
    (path / "result.json").write_text(json.dumps({
        "search": {"clips": list(clips), "steps": rows[-1][0] if rows else 0},
        "best": {"target": {"success_rate": 1.0, "mpjpe": 20.0}}}))
    with open(path / "history.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["index", "steps", "objective", "success_rate", "mpjpe", "error"])
        for i, (steps, objective, success, mpjpe, error) in enumerate(rows):
            w.writerow([i, steps, objective, success, mpjpe, error])
    return path


def test_a_search_folder_gives_its_first_success_and_best_so_far_mpjpe(tmp_path):
    rows = [(100, 5.0, 0.0, 80.0, ""),
            (200, 7.0, 0.0, 60.0, ""),
            (300, 9.0, 0.0, float("nan"), "diverged"),   # never best: it failed to run
            (400, 6.0, 1.0, 30.0, ""),                   # succeeds, but scores below the best
            (500, 8.0, 1.0, 40.0, "")]                   # the new best by score
    a = read_search(_search_folder(tmp_path / "s", rows))
    assert a.clip == "walk" and a.steps == 500 and a.first_success_steps == 400
    assert a.history == ((100, False), (200, False), (300, False), (400, True), (500, True))
    assert a.best_mpjpe == ((100, 80.0), (200, 60.0), (500, 40.0))
    never = read_search(_search_folder(tmp_path / "n", [(100, 1.0, 0.0, 90.0, "")]))
    assert never.first_success_steps is None


def test_a_folder_that_is_not_one_clips_answer_is_refused_naming_it(tmp_path):
    with pytest.raises(ValueError, match="missing"):
        read_search(tmp_path)
    two = _search_folder(tmp_path / "two", [(100, 1.0, 1.0, 9.0, "")], clips=("a", "b"))
    with pytest.raises(ValueError, match="2 target clips"):
        target_clip(two)
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "result.json").write_text("{")
    with pytest.raises(ValueError, match="not JSON"):
        read_search(tmp_path / "bad")
