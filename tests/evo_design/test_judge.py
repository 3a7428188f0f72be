"""The judge travels with every score (``evo_design.judge``): a search's state and result store,
a ``design-for`` folder and an ``evaluate --out`` file record the controller's SHA-256, the rfc
mode, the references and the position units; resuming or reusing them under another judge
(or from another designs file) exits 2 naming what differs, stores that record no judge are
refused, and ``--rescore`` starts over in place with the old files kept aside."""
import contextlib
import csv
import io
import json
import pickle

import pytest

from bodies import Design, write_designs_csv

WALK_STEPS = 37          # the built-in walk: 38 frames


def _cli(*args: str) -> tuple[int, str, str]:
    """``evo-design ARGS`` in this process: (exit status, stdout, stderr)."""
    from evo_design.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def other_controller(tiny_controller, tmp_path_factory):
    """The tiny controller with one actor weight changed: a valid controller, another judge."""
    import torch
    from controller.checkpoint import Controller
    ctrl = Controller.load(tiny_controller)
    with torch.no_grad():
        next(ctrl.net.actor.parameters()).view(-1)[0] += 0.25
    path = tmp_path_factory.mktemp("other") / "other.pt"
    ctrl.save(path)
    return path


def _jsonl(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_a_judge_names_each_field_that_differs_and_refuses_a_bad_record(tmp_path):
    from evo_design.judge import Judge, JudgeError, judge_mismatch, set_aside
    a = Judge(controller_sha256="a" * 64, rfc="foot", references="imported",
              positions="relative", importer="21")
    b = Judge(controller_sha256="b" * 64, rfc="foot", references="cleaned",
              positions="relative", importer="21")
    assert a.differences(a) == [] and judge_mismatch("x", a, a) is None
    assert a.differences(b) == ["controller_sha256: 'aaaaaaaaaaaaaaaa...' stored vs "
                                "'bbbbbbbbbbbbbbbb...' now",
                                "references: 'imported' stored vs 'cleaned' now"]
    message = judge_mismatch("store.jsonl, line 3", a, b)
    assert message.startswith("store.jsonl, line 3: scored by another judge") and "--rescore" in message
    assert Judge.from_record(a.record(), source="s") == a
    for bad in ({**a.record(), "rfc": 3}, {"rfc": "foot"}, [1], {**a.record(), "extra": "x"}):
        with pytest.raises(JudgeError, match="s: not a judge record"):
            Judge.from_record(bad, source="s")
    with pytest.raises(JudgeError, match="positions must be"):
        Judge(controller_sha256="a" * 64, rfc="foot", references="imported", positions="mm",
              importer="21")
    # references made by another importer (a rate or rest-pose rule changed) are another judge
    from dataclasses import replace
    from controller.motion.importing import IMPORTER_VERSION
    ck = tmp_path / "ck.pt"
    ck.write_bytes(b"weights")
    now = Judge.of(checkpoint=ck, rfc="foot", clean_contacts=False, relative_positions=True)
    assert now.importer == str(IMPORTER_VERSION)
    assert replace(now, importer="20").differences(now) == [
        f"importer: '20' stored vs '{IMPORTER_VERSION}' now"]
    # set aside: renamed beside, suffix kept, a second one numbered, nothing deleted
    f = tmp_path / "results.csv"
    f.write_text("old")
    first = set_aside(f)
    f.write_text("older")
    second = set_aside(f)
    assert not f.exists() and first.read_text() == "old" and second.read_text() == "older"
    assert first.name.startswith("results.rescored-") and first.suffix == ".csv"
    assert second.name.endswith("-2.csv") and set_aside(f) is None


def test_a_result_store_is_refused_under_another_judge_or_without_one(tiny_controller, tmp_path):
    from controller.motion.library import MotionLibrary
    from evo_design.evaluator import Evaluator, EvaluatorConfig, ResultStore, ResultStoreError
    walk = MotionLibrary.load(None)[0]["humanoid3d_walk"]
    path = tmp_path / "pairs.jsonl"
    config = EvaluatorConfig(checkpoint=str(tiny_controller), jobs=1)
    with Evaluator(config, store=ResultStore(path)) as ev:
        ev.evaluate([Design.default()], [walk])
        judge = ev.judge
    (row,) = _jsonl(path)
    assert row["judge"] == judge.record() and judge.positions == "relative"
    assert judge.references == "imported" and judge.rfc == ev.rfc
    for other, field in ((dict(relative_positions=False), "positions: 'relative' stored vs 'absolute' now"),
                         (dict(references="cleaned"), "references: 'imported' stored vs 'cleaned' now")):
        with pytest.raises(ResultStoreError, match=f"pairs.jsonl, line 1: scored by another judge .*{field}"):
            Evaluator(EvaluatorConfig(checkpoint=str(tiny_controller), jobs=1, **other),
                      store=ResultStore(path))
    # the references the judge records are the ones the targets are imported as
    from evo_design.targets import target_clips
    with Evaluator(EvaluatorConfig(checkpoint=str(tiny_controller), jobs=1,
                                   references="cleaned")) as ev:
        assert ev.judge.references == "cleaned" and ev.controller_info["clean_contacts"] is True
        (clip,) = target_clips(ev.controller_info, specs=["humanoid3d_walk"], category=None,
                               library_dir=None, mirrored=False)
        assert "self_contact" in clip.meta                 # cleaned by the import
    with Evaluator(config, store=ResultStore(path)) as ev:     # the same judge: reused
        ev.evaluate([Design.default()], [walk])
        assert ev.evaluations == 0
    # a store written before pairs recorded their judge
    old = tmp_path / "old.jsonl"
    old.write_text("".join(json.dumps({k: v for k, v in r.items() if k != "judge"}) + "\n"
                           for r in _jsonl(path)))
    with pytest.raises(ResultStoreError, match="old.jsonl, line 1: written before scores "
                                               "recorded their judge .*--rescore"):
        Evaluator(config, store=ResultStore(old))


def test_search_resume_under_another_judge_exits_2_naming_it_and_rescore_starts_over(
        tiny_controller, other_controller, tmp_path):
    out = tmp_path / "s"
    common = ["search", "--clip", "humanoid3d_walk", "--budget", str(WALK_STEPS * 5), "--popsize",
              "4", "--jobs", "1", "--test-clips", "0", "--no-progress", "--out", str(out)]
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller))
    assert code == 0, err
    state = out / "cma_state.pkl"
    with open(state, "rb") as fh:
        judge = pickle.load(fh)["judge"]
    assert judge["positions"] == "relative" and judge["references"] == "imported"
    before = (out / "evaluations.jsonl").read_text()
    cases = [(["--checkpoint", str(other_controller)], "controller_sha256: '"),
             (["--checkpoint", str(tiny_controller), "--references", "cleaned"],
              "references: 'imported' stored vs 'cleaned' now"),
             (["--checkpoint", str(tiny_controller), "--absolute-positions"],
              "positions: 'relative' stored vs 'absolute' now")]
    for extra, field in cases:
        code, _, err = _cli(*common, *extra, "--resume")
        assert code == 2, err
        assert "scored by another judge" in err and field in err, err
        assert (out / "evaluations.jsonl").read_text() == before          # nothing appended
    # the state checks the judge too (its store set aside, the state alone speaks)
    (out / "evaluations.jsonl").rename(tmp_path / "pairs.jsonl")
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller), "--absolute-positions",
                        "--resume")
    assert code == 2 and "cma_state.pkl (the saved search): scored by another judge" in err, err
    assert "positions: 'relative' stored vs 'absolute' now" in err
    # a state saved before states recorded their judge
    with open(state, "rb") as fh:
        saved = pickle.load(fh)
    del saved["judge"]
    with open(state, "wb") as fh:
        pickle.dump(saved, fh)
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller), "--resume")
    assert code == 2 and "cma_state.pkl: written before scores recorded their judge" in err, err
    (tmp_path / "pairs.jsonl").rename(out / "evaluations.jsonl")
    # --rescore: the old folder kept aside whole, a new search scored by the new judge
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller), "--absolute-positions",
                        "--resume", "--rescore")
    assert code == 0, err
    (aside,) = tmp_path.glob("s.rescored-*")
    assert f"set the old {out} aside as {aside}" in err
    assert (aside / "evaluations.jsonl").read_text() == before and (aside / "cma_state.pkl").exists()
    rows = _jsonl(out / "evaluations.jsonl")
    pass_designs = json.loads((out / "result.json").read_text())["parsimony"]["evaluations"]
    assert len(rows) == 5 + pass_designs           # the search's 5 and the parsimony pass's
    assert {r["judge"]["positions"] for r in rows} == {"absolute"}
    with open(state, "rb") as fh:
        assert pickle.load(fh)["judge"]["positions"] == "absolute"
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller), "--absolute-positions",
                        "--resume")                       # and it resumes under that judge
    assert code == 0, err


def _designs(path, designs):
    write_designs_csv(path, designs)
    return path


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_evaluate_resume_checks_the_judge_and_the_designs_file(tiny_controller, other_controller,
                                                               tmp_path):
    from evo_design.cli.evaluate_cmd import RECORD_COLUMNS, design_id
    from evo_design.judge import file_digest
    designs = [Design.default(), Design({"weight": 1.2, "height": 1.1})]
    path = _designs(tmp_path / "designs.csv", designs)
    out = tmp_path / "results.csv"
    common = ["evaluate", str(path), "--clips", "humanoid3d_walk", "--jobs", "1", "--no-progress",
              "--out", str(out)]
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller))
    assert code == 0, err
    rows = _rows(out)
    assert [r["design_id"] for r in rows] == [design_id(d) for d in designs]
    assert {r["designs_sha256"] for r in rows} == {file_digest(path)}
    assert {r["positions"] for r in rows} == {"relative"} and {r["references"] for r in rows} == {"imported"}
    written = out.read_text()
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller))        # never overwritten
    assert code == 2 and "holds results already; pass --resume" in err and "--rescore" in err
    for extra, field in ((["--checkpoint", str(other_controller)], "controller_sha256: '"),
                         (["--checkpoint", str(tiny_controller), "--absolute-positions"],
                          "positions: 'relative' stored vs 'absolute' now"),
                         (["--checkpoint", str(tiny_controller), "--references", "cleaned"],
                          "references: 'imported' stored vs 'cleaned' now")):
        code, _, err = _cli(*common, *extra, "--resume")
        assert code == 2, err
        assert "results.csv, row of designs line 2 on humanoid3d_walk: scored by another judge" in err
        assert field in err and out.read_text() == written
    code, stdout, err = _cli(*common, "--checkpoint", str(tiny_controller), "--resume")
    assert code == 0 and out.read_text() == written                     # all done: nothing added
    # another designs file: its second design changed, or a row added after the scored ones
    _designs(path, [designs[0], Design({"weight": 1.3})])
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller), "--resume")
    assert code == 2 and "scored from another designs file" in err
    assert "line 3 holds another design than the one scored there" in err
    _designs(path, designs + [Design({"weight": 0.9})])
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller), "--resume")
    assert code == 2 and "rows were added or removed after them" in err and out.read_text() == written
    # --rescore: the old output kept aside, every row scored again from this designs file
    code, _, err = _cli(*common, "--checkpoint", str(other_controller), "--rescore")
    assert code == 0, err
    (aside,) = tmp_path.glob("results.rescored-*.csv")
    assert aside.read_text() == written and f"aside as {aside}" in err
    rows = _rows(out)
    assert len(rows) == 3 and {r["designs_sha256"] for r in rows} == {file_digest(path)}
    assert {r["controller_sha256"] for r in rows} == {file_digest(other_controller)}
    # an output written before rows recorded their judge
    old = tmp_path / "old.csv"
    columns = [c for c in rows[0] if c not in RECORD_COLUMNS]
    with open(old, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerow(rows[0])
    code, _, err = _cli(*common[:-1], str(old), "--checkpoint", str(other_controller), "--resume")
    assert code == 2 and "old.csv: written before scores recorded their judge" in err
    code, _, err = _cli(*common[:-1], str(old), "--checkpoint", str(other_controller), "--rescore")
    assert code == 0 and len(_rows(old)) == 3 and next(tmp_path.glob("old.rescored-*.csv"))


def test_design_for_checks_the_models_controller_and_the_folders_judge(
        tiny_controller, other_controller, tmp_path):
    from controller.motion.library import MotionLibrary
    from evo_design.amortised.model import load_model
    from evo_design.amortised.train import DesignModelConfig, ModelTrainer
    from evo_design.evaluator import Evaluator, EvaluatorConfig
    from evo_design.judge import file_digest
    lib = MotionLibrary.load(None)[0]
    with Evaluator(EvaluatorConfig(checkpoint=str(tiny_controller), jobs=1)) as ev:
        ModelTrainer([lib["humanoid3d_walk"]], evaluator=ev, config=DesignModelConfig(
            updates=1, clips_per_update=1, designs_per_clip=2, epochs=1, components=2,
            hidden=[8]), out=tmp_path / "model", log=lambda s: None).run()
    model = tmp_path / "model" / "model.pt"
    info = load_model(model)[1]
    assert info["checkpoint_sha256"] == file_digest(tiny_controller)      # the trainer records it
    assert info["judge"]["controller_sha256"] == info["checkpoint_sha256"]
    out = tmp_path / "walk"
    common = ["design-for", "--clip", "humanoid3d_walk", "--model", str(model), "--jobs", "1",
              "--test-clips", "0", "--samples", "2", "--out", str(out)]
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller))
    assert code == 0, err
    result = json.loads((out / "result.json").read_text())["design_for"]
    assert result["judge"]["controller_sha256"] == file_digest(tiny_controller)
    assert result["model_checkpoint_sha256"] == file_digest(tiny_controller)
    stored = (out / "evaluations.jsonl").read_text()
    # a model trained against another controller: refused unless told to go on
    code, _, err = _cli(*common, "--checkpoint", str(other_controller))
    assert code == 2 and "was trained against controller sha256" in err
    assert "--allow-other-controller" in err
    # told to go on, into the used folder: its scores were another judge's
    code, _, err = _cli(*common, "--checkpoint", str(other_controller), "--allow-other-controller")
    assert code == 2 and "evaluations.jsonl, line 1: scored by another judge" in err
    assert "controller_sha256: '" in err and (out / "evaluations.jsonl").read_text() == stored
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller), "--absolute-positions")
    assert code == 2 and "positions: 'relative' stored vs 'absolute' now" in err
    # the same judge reuses the folder's scores: nothing is simulated again
    code, _, err = _cli(*common, "--checkpoint", str(tiny_controller))
    assert code == 0 and (out / "evaluations.jsonl").read_text() == stored
    code, _, err = _cli(*common, "--checkpoint", str(other_controller), "--allow-other-controller",
                        "--rescore")
    assert code == 0, err
    assert "going on (--allow-other-controller)" in err
    (aside,) = tmp_path.glob("walk.rescored-*")
    assert (aside / "evaluations.jsonl").read_text() == stored
    rows = _jsonl(out / "evaluations.jsonl")
    assert rows and {r["judge"]["controller_sha256"] for r in rows} == {file_digest(other_controller)}


def test_evaluate_imports_clip_files_as_the_references_its_judge_records(tiny_controller, tmp_path):
    """``--references cleaned``: a clip given as a file is cleaned as one given by name is
    (the numbers agree), and cleaning changes them (the judge's field is not a label)."""
    from controller.motion.library import builtin_motion_files
    walk = next(p for p in builtin_motion_files() if p.stem == "humanoid3d_walk")
    path = _designs(tmp_path / "designs.csv", [Design.default()])
    got = {}
    for spec in (str(walk), "humanoid3d_walk"):
        for references in ("imported", "cleaned"):
            out = tmp_path / f"{references}_{len(got)}.csv"
            code, _, err = _cli("evaluate", str(path), "--clips", spec, "--jobs", "1",
                                "--no-progress", "--checkpoint", str(tiny_controller),
                                "--references", references, "--out", str(out))
            assert code == 0, err
            (row,) = _rows(out)
            assert row["references"] == references
            got[(spec, references)] = float(row["mpjpe"])
    assert got[(str(walk), "cleaned")] == got[("humanoid3d_walk", "cleaned")]
    assert got[(str(walk), "imported")] == got[("humanoid3d_walk", "imported")]
    assert got[("humanoid3d_walk", "cleaned")] != got[("humanoid3d_walk", "imported")]
