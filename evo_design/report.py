"""A finished search's before/after report: the base and found body on the target clips and on
the checkpoint's test split, the checks of what those numbers say, the before/after table, and
the ``result.json`` document.

The searched objective is the imitation return until the first failure, so a body can score
higher by getting further into a clip it still fails, and a body that is good at one clip may
have lost ordinary motion. Two checks catch these cases:

- kept: the found body's test-split success as a fraction of the base body's; the paper's
  Table 3 asks for >= 90%.
- tracks closer: the found body's target MPJPE is below the base body's.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any, Sequence

import numpy as np

KEEP_BAR = 0.9
"""Least fraction of the base body's test-split success a found body should keep (Table 3)."""

METRICS = ("success_rate", "mpjpe", "mpjpe_g", "accel")
"""The imitation metrics a report shows: success rate (0..1), MPJPE and MPJPE-g (mm),
acceleration error (mm/frame^2)."""

_UNITS = {"success_rate": "", "mpjpe": " mm", "mpjpe_g": " mm", "accel": " mm/fr^2"}


def _ratio(num: float, den: float) -> float:
    return num / den if den and math.isfinite(den) and math.isfinite(num) else float("nan")


def search_checks(report: dict, *, keep_bar: float = KEEP_BAR) -> dict:
    """``report``: {"base"|"best": {"target"|"test_split": {"success_rate", "mpjpe", ...}}}.
    Returns the MPJPE drop on the targets (1 - found/base), the test-split success kept
    (found/base), whether each check passes, and a warning sentence for each that fails."""
    if not 0.0 < keep_bar <= 1.0:
        raise ValueError(f"keep_bar must be in (0, 1], got {keep_bar}")
    try:
        bt, ft = report["base"]["target"], report["best"]["target"]
        bs, fs = report["base"]["test_split"], report["best"]["test_split"]
    except KeyError as err:
        raise ValueError(f"report: expected base/best x target/test_split, missing {err}") from None
    drop = 1.0 - _ratio(ft["mpjpe"], bt["mpjpe"])
    kept = _ratio(fs["success_rate"], bs["success_rate"])
    keeps = bool(kept >= keep_bar) if math.isfinite(kept) else bool(fs["success_rate"] >= bs["success_rate"])
    closer = bool(ft["mpjpe"] < bt["mpjpe"]) if math.isfinite(drop) else False
    warnings = []
    if not keeps:
        warnings.append(
            f"the found body keeps {fs['success_rate']:.0%} test-split success against the base body's "
            f"{bs['success_rate']:.0%} (below {keep_bar:.0%} of it): it lost general motion; search "
            f"again with --keep-weight (e.g. 0.05) to score general clips too")
    if not closer:
        warnings.append(
            f"the found body follows the targets less closely (MPJPE {bt['mpjpe']:.1f} -> "
            f"{ft['mpjpe']:.1f} mm): its higher return comes from getting further before failing, "
            f"not from tracking")
    return {"mpjpe_drop": drop, "test_kept": kept, "keeps_general_motion": keeps,
            "tracks_closer": closer, "keep_bar": keep_bar, "warnings": warnings}


MOVED_BAR = 0.05
"""A field has moved when its normalised value (each field spans [-1, 1]) is this far from the
base design's."""


def searched_out(fixed, *, symmetric: bool) -> tuple[str, ...]:
    """The design fields a search with ``fixed`` ((key, value) pairs or keys, ``--fix``) never
    moved: their keys expanded, with their R_ twins in a symmetric search."""
    from bodies.design import expand_key
    keys = {k for key in fixed for k in expand_key(key if isinstance(key, str) else key[0])}
    if symmetric:
        keys |= {k.replace(".L_", ".R_") for k in keys}
    return tuple(sorted(keys))


def plausibility(design, base=None, *, preset: str = "human", fixed=()) -> dict:
    """The figures a person checks first on a body (a ``bodies.Design``; computed without a
    build, ``bodies.measures``): ``height_m`` and ``mass_kg``, ``bmi`` (kg/m^2),
    ``asymmetry`` (the largest relative left/right difference over paired fields,
    |L - R| / max(|L|, |R|); 0 for a symmetric design) with the field it comes from
    (``asymmetry_field``), ``fields_moved`` (how many of the design's ``fields`` moved more
    than ``MOVED_BAR`` from the base design, normalised, leaving out the ``fixed`` keys: a
    search's ``--fix`` fields, ``searched_out``, are the user's, not the search's), ``strength_per_kg`` (the sum of
    torque limits per kg relative to the ``base`` design's, default the base design: 1 for
    the base body) and ``density_min``/``density_max`` (the segments' tissue densities, kg/m^3,
    the weight scale included), and ``outside_preset``: why the body is not one of
    ``preset`` (``evo_design.presets``: its fields, tissue densities, stature and BMI; "" for
    a body inside it)."""
    from bodies import Design
    from bodies.measures import measure
    from evo_design.presets import preset_named
    flat = design.as_flat()
    worst, where = 0.0, ""
    for key, left in flat.items():
        if ".L_" not in key:
            continue
        right = flat[key.replace(".L_", ".R_")]
        scale = max(abs(left), abs(right))
        d = abs(left - right) / scale if scale > 0 else 0.0
        if d > worst:
            worst, where = d, key.replace(".L_", ".{L,R}_")
    moved = np.abs(design.normalized() - Design.default().normalized()) > MOVED_BAR
    if fixed:
        from bodies import FIELDS
        moved &= np.array([f.key not in set(fixed) for f in FIELDS])
    m = measure(design)
    b = measure(Design.default() if base is None else base)
    density = np.array(list(design.group("density").values())) * design.weight
    p = preset_named(preset)
    outside = p.outside(design)
    values = {"height_m": m.height_m, "mass_kg": m.mass_kg, "bmi": m.bmi}
    outside += [f"{prop} {values[prop]:.4g} outside {lo:g}:{hi:g}" for prop, lo, hi in p.constraints
                if not lo * (1 - 1e-6) <= values[prop] <= hi * (1 + 1e-6)]
    return {"height_m": m.height_m, "mass_kg": m.mass_kg, "bmi": m.bmi, "asymmetry": worst,
            "asymmetry_field": where, "fields_moved": int(moved.sum()), "fields": int(moved.size),
            "strength_per_kg": (m.torque_nm / m.mass_kg) / (b.torque_nm / b.mass_kg),
            "density_min": float(density.min()), "density_max": float(density.max()),
            "preset": preset, "outside_preset": "; ".join(outside)}


BODY_ROWS = (("height_m", "height (m)", "{:.2f}"), ("mass_kg", "mass (kg)", "{:.1f}"),
             ("bmi", "BMI (kg/m^2)", "{:.1f}"),
             ("asymmetry", "left/right difference", "{:.0%}"),
             ("fields_moved", "fields moved", "{:d}"),
             ("strength_per_kg", "strength per kg", "{:.2f}"),
             ("density_min", "density min (kg/m^3)", "{:.0f}"),
             ("density_max", "density max (kg/m^3)", "{:.0f}"))
"""(key, label, format) of the plausibility figures the before -> after tables show."""


def finite(obj: Any) -> Any:
    """``obj`` with NaN and infinities as None (strict JSON), through dicts, lists and tuples."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def before_after(evaluator, base, best, targets: Sequence, tests: Sequence, *,
                 objective: str) -> dict:
    """Base and found design scored on the targets and the test split in one evaluation grid:
    {"base"|"best": {"target"|"test_split": ``summarize_pairs`` of those clips}}."""
    from evo_design.evaluator import summarize_pairs
    names = {c.name for c in targets}
    extra = [c for c in tests if c.name not in names]
    grid = evaluator.evaluate([base, best], list(targets) + extra)
    report: dict = {}
    for label, row in zip(("base", "best"), grid):
        rows = {r.clip: r for r in row}
        report[label] = {
            "target": summarize_pairs([rows[c.name] for c in targets], objective=objective),
            "test_split": summarize_pairs([rows[c.name] for c in tests], objective=objective),
        }
    return report


def before_after_table(report: dict, bodies: dict | None = None) -> str:
    """The report as a text table: each metric (and the return, and the objective where it
    differs from the return), base -> found, on the targets and on the test split; then, given
    ``bodies`` ({"base"|"best": ``plausibility``}), the bodies' figures base -> found."""

    def fmt(key: str, v: float | None) -> str:
        if v is None or not math.isfinite(v):
            return "-"
        return f"{v:.3f}" if key == "success_rate" else f"{v:.1f}"

    lines = [f"{'':22s} {'target: base -> found':>26s}   {'test split: base -> found':>26s}"]
    scored = any(report[b][p].get("objective", report[b][p]["return"]) != report[b][p]["return"]
                 for b in ("base", "best") for p in ("target", "test_split"))
    for key in METRICS + ("return",) + (("objective",) if scored else ()):
        cells = []
        for part in ("target", "test_split"):
            a, b = report["base"][part].get(key), report["best"][part].get(key)
            cells.append(f"{fmt(key, a):>11s} -> {fmt(key, b):<11s}")
        lines.append(f"{key + _UNITS.get(key, ''):22s} {cells[0]:>26s}   {cells[1]:>26s}")
    n_t, n_s = report["base"]["target"]["clips"], report["base"]["test_split"]["clips"]
    lines.append(f"({n_t} target clip{'s' if n_t != 1 else ''}, {n_s} test-split clips)")
    if bodies:
        lines.append(f"{'body':22s} {'base -> found':>26s}")
        for key, label, form in BODY_ROWS:
            a, b = bodies["base"][key], bodies["best"][key]
            cell = f"{form.format(a):>11s} -> {form.format(b):<11s}"
            where = bodies["best"].get("asymmetry_field") if key == "asymmetry" else ""
            lines.append(f"{label:22s} {cell:>26s}" + (f"  ({where})" if where else ""))
        name = bodies["best"].get("preset")
        if name and name != "free":
            inside = ["yes" if not bodies[b]["outside_preset"] else "no" for b in ("base", "best")]
            cell = f"{inside[0]:>11s} -> {inside[1]:<11s}"
            why = bodies["best"]["outside_preset"]
            lines.append(f"{'in the ' + name + ' preset':22s} {cell:>26s}" + (f"  ({why})" if why else ""))
    return "\n".join(lines)


def write_updates_csv(path: str | Path, updates: Sequence[dict]) -> None:
    """PPO's per-update statistics (losses, KL, clip fraction, sigma, mean shift), one row per
    update; nothing is written for no updates."""
    if not updates:
        return
    keys = list(updates[0])
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for u in updates:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in u.items()})


def result_document(report: dict, *, method: str, config, result, targets: Sequence,
                    tests: Sequence, keep: Sequence, checkpoint: str, base_body,
                    found_body) -> dict:
    """The ``result.json`` document of a finished search: ``report`` (:func:`before_after`),
    the search's settings and spend, :func:`search_checks`, both bodies' :func:`plausibility`
    figures, the found design, and for the PPO design policy its final mean design."""
    search_info = {"method": method, "clips": [c.name for c in targets], "budget": config.budget,
                   "steps": result.steps, "evaluations": len(result.history),
                   "generations": result.generations, "popsize": result.popsize,
                   "dimension": result.dimension, "symmetric": config.symmetric,
                   "preset": getattr(config, "preset", "free"),
                   "init": dict(getattr(config, "init", ())) or None,
                   "fixed": dict(getattr(config, "fixed", ())),
                   "constraints": {p: [lo, hi] for p, lo, hi in getattr(config, "constraints", ())},
                   "sigma0": config.sigma0, "seed": config.seed, "objective": config.objective,
                   "stop": result.stop, "search_seconds": result.seconds,
                   "base_objective": result.base_objective, "best_objective": result.best_objective,
                   "checkpoint": str(checkpoint),
                   "test_clips": [c.name for c in tests], "keep_clips": [c.name for c in keep],
                   "keep_weight": config.keep_weight, "config": asdict(config)}
    name = getattr(config, "preset", "free")
    fixed = searched_out(getattr(config, "fixed", ()), symmetric=config.symmetric)
    bodies = {label: plausibility(h.design, base_body.design, preset="human" if name == "free" else name,
                                  fixed=fixed)
              for label, h in (("base", base_body), ("best", found_body))}
    document = {**report, "search": search_info, "checks": search_checks(report),
                "bodies": bodies, "best_design": result.best.as_flat()}
    if hasattr(result, "mean_design"):            # the PPO design policy's result
        document["policy_mean_design"] = result.mean_design.as_flat()
    return document


def write_json(path: str | Path, document: Any) -> None:
    """``document`` as strict, indented JSON (NaN and infinities as null)."""
    Path(path).write_text(json.dumps(finite(document), indent=2) + "\n")
