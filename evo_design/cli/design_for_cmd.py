"""``evo-design design-for``: bodies for clips from the amortised design model, without a search.

The model (``evo_design.amortised``) maps the target clips' features to a mixture over the
search space; ``--samples K`` designs are taken from it (the components' means first, most
probable first, then draws, seeded by ``--seed``), projected onto the preset's and the user's
constraints as a search would (``--fix`` fields set), scored by the frozen controller on the
targets (K evaluations, nothing trained), and the best is written like a search's answer.
Scores stored in the folder (``evaluations.jsonl``) are reused only under the same judge
(``evo_design.judge``; ``--rescore`` sets the old folder aside), and a model trained against
another controller than ``--checkpoint`` is refused unless ``--allow-other-controller``.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from bodies import FIELDS, Design, build_humanoid
from evo_design import report as reports
from evo_design.errors import OptionError
from evo_design.cli.search_cmd import (check_test_clips, evaluator_config, start_over,
                                       targets_and_tests)

DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "data" / "design_model" / "model.pt"
"""The shipped design model."""


def model_space(model, *, fix, constrain):
    """(the space the model proposes in, the space designs are resolved in: the model's with
    ``--fix`` fields set and ``--constrain`` ranges merged over the preset's, the indices of
    the second's coordinates among the first's)."""
    from bodies.design import parse_assignments
    from evo_design.constraints import parse_constraints
    from evo_design.presets import preset_named
    from evo_design.search.common import SearchSpace, check_constraints, check_fixed
    saved = dict(model.spec.space)
    own = SearchSpace(symmetric=bool(saved.get("symmetric", True)),
                      preset=saved.get("preset", "human"),
                      constraints=tuple(tuple(c) for c in saved.get("constraints", ())))
    fixed = check_fixed(tuple(parse_assignments(fix, option="--fix").items()))
    constraints = check_constraints(preset_named(own.preset).merged(
        parse_constraints(constrain) or own.constraints))
    used = SearchSpace(symmetric=own.symmetric, preset=own.preset, fixed=fixed,
                       constraints=constraints)
    index = np.array([own.keys.index(k) for k in used.keys], dtype=int)
    return own, used, index


def check_model_controller(model_path: str, info: dict, checkpoint: str, *,
                           allow: bool) -> str | None:
    """The SHA-256 of the controller the design model was trained against (its ``info``),
    checked against ``checkpoint``'s: another controller is an ``OptionError`` naming both
    unless ``allow`` (then a warning); a model that records none is a warning (None)."""
    from evo_design.judge import file_digest
    trained = info.get("checkpoint_sha256")
    if trained is None:
        print(f"warning: {model_path} records no controller it was trained against; its "
              f"designs are scored by {checkpoint} unchecked", file=sys.stderr)
        return None
    if not Path(checkpoint).is_file():
        return trained                 # the evaluator names the missing checkpoint
    now = file_digest(checkpoint)
    if trained != now:
        what = (f"{model_path} was trained against controller sha256 {trained[:16]}... "
                f"({info.get('checkpoint', 'path not recorded')}), this run scores with "
                f"{now[:16]}... ({checkpoint})")
        if not allow:
            raise OptionError(f"{what}: its designs were chosen for another judge; retrain it "
                              "(scripts/train_design_model.py) or pass --allow-other-controller "
                              "to go on")
        print(f"warning: {what}; going on (--allow-other-controller)", file=sys.stderr)
    return trained


def write_designs_csv(path: Path, rows: list[dict]) -> None:
    """One row per sampled design: its index, component, score, body figures, every field."""
    keys = [f.key for f in FIELDS]
    head = ["index", "component", "objective", "success_rate", "mpjpe", "mpjpe_g", "accel",
            "height_m", "mass_kg", "bmi", "error"]
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head + keys)
        for r in rows:
            flat = r["design"].as_flat()
            w.writerow([r["index"], r["component"], f"{r['objective']:.6g}",
                        f"{r['success_rate']:.4g}", f"{r['mpjpe']:.4g}", f"{r['mpjpe_g']:.4g}",
                        f"{r['accel']:.4g}", f"{r['height_m']:.4f}", f"{r['mass_kg']:.3f}",
                        f"{r['bmi']:.3f}", r["error"]] + [f"{flat[k]:.6g}" for k in keys])
    tmp.replace(path)


def cmd_design_for(args: argparse.Namespace) -> int:
    from bodies.measures import measure
    from evo_design.amortised.encoding import clips_features
    from evo_design.amortised.model import load_model
    from evo_design.evaluator import Evaluator, ResultStore, summarize_pairs
    from evo_design.objectives import check_objective
    from evo_design.search.common import resolve_all

    if args.samples < 1:
        raise OptionError(f"--samples must be >= 1, got {args.samples}")
    check_test_clips(args)
    check_objective(args.objective)
    t0 = time.perf_counter()
    model, info = load_model(args.model)
    own, space, index = model_space(model, fix=args.fix, constrain=args.constrain)
    trained = check_model_controller(args.model, info, args.checkpoint,
                                     allow=args.allow_other_controller)
    out = Path(args.out)
    start_over(out, args.rescore)
    out.mkdir(parents=True, exist_ok=True)
    with Evaluator(evaluator_config(args), store=ResultStore(out / "evaluations.jsonl")) as ev:
        targets, tests = targets_and_tests(args, ev.controller_info)
        features = clips_features(targets)
        xs, comps = model.sample(features, args.samples, seed=args.seed, means_first=True)
        resolved = resolve_all(space, [x[index] for x in xs], ev)
        feasible = [d for d, why in resolved if not why]
        print(f"design-for: {len(xs)} designs from {args.model} for {len(targets)} clip(s): "
              f"{', '.join(c.name for c in targets[:6])}{' ...' if len(targets) > 6 else ''}"
              f" ({len(xs) - len(feasible)} infeasible)", file=sys.stderr)
        grid = iter(ev.evaluate(feasible, targets) if feasible else [])
        rows = []
        for i, ((design, why), k) in enumerate(zip(resolved, comps.tolist())):
            m = measure(design)
            row = {"index": i, "component": int(k), "design": design, "error": why,
                   "height_m": m.height_m, "mass_kg": m.mass_kg, "bmi": m.bmi}
            if why:
                row.update(objective=float("nan"), success_rate=0.0, mpjpe=float("nan"),
                           mpjpe_g=float("nan"), accel=float("nan"))
            else:
                s = summarize_pairs(next(grid), objective=args.objective)
                row.update(objective=s["objective"], success_rate=s["success_rate"],
                           mpjpe=s["mpjpe"], mpjpe_g=s["mpjpe_g"], accel=s["accel"])
            rows.append(row)
        scored = [r for r in rows if not r["error"]]
        if not scored:
            raise OptionError("no design the model proposed meets the constraints; widen them")
        best_row = max(scored, key=lambda r: (r["objective"], -r["index"]))
        best = best_row["design"]
        base = Design.default()
        report = reports.before_after(ev, base, best, targets, tests, objective=args.objective)
        judge = ev.judge.record()
    write_designs_csv(out / "designs.csv", rows)
    best.save(out / "best_design.json")
    humanoid = build_humanoid(best)
    humanoid.export(out)
    base_body = build_humanoid(base)
    pictures = {}
    try:
        from evo_design.plots import save_bodies
        save_bodies(out / "bodies.png", [("base", base_body), ("designed", humanoid)],
                    clip=targets[0])
        pictures["bodies"] = str(out / "bodies.png")
    except Exception as err:  # noqa: BLE001 - no OpenGL must not lose the answer
        print(f"warning: bodies.png not rendered ({err})", file=sys.stderr)
    bodies = {label: reports.plausibility(d, base, preset=own.preset)
              for label, d in (("base", base), ("best", best))}
    seconds = time.perf_counter() - t0
    document = {**report,
                "design_for": {"model": str(args.model), "model_trained_on": len(info.get("trained_on", [])),
                               "targets_trained_on": [c.name for c in targets
                                                      if c.name in set(info.get("trained_on", []))],
                               "model_updates": info.get("updates"), "clips": [c.name for c in targets],
                               "samples": len(xs), "feasible": len(feasible),
                               "succeeding": sum(1 for r in scored if r["success_rate"] >= 1.0),
                               "best_index": best_row["index"], "best_component": best_row["component"],
                               "seed": args.seed, "objective": args.objective,
                               "preset": own.preset, "fixed": dict(space.fixed),
                               "constraints": {p: [lo, hi] for p, lo, hi in space.constraints},
                               "checkpoint": str(args.checkpoint), "judge": judge,
                               "model_checkpoint_sha256": trained, "seconds": seconds,
                               "test_clips": [c.name for c in tests]},
                "checks": reports.search_checks(report), "bodies": bodies,
                "best_design": best.as_flat()}
    reports.write_json(out / "result.json", document)
    print(reports.before_after_table(report, bodies))
    metrics = {label: {p: {k: report[label][p][k] for k in reports.METRICS}
                       for p in ("target", "test_split")} for label in ("base", "best")}
    print(json.dumps(reports.finite({"out": str(out), "samples": len(xs),
                                     "succeeding": document["design_for"]["succeeding"],
                                     "best_objective": best_row["objective"], "seconds": seconds,
                                     **metrics, "designs": str(out / "designs.csv"), **pictures})))
    return 0
