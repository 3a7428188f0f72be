"""Print the retargeting-quality table for every clip: ../shared/motions and the built-in ones.

Per clip, on the default body: fraction of frames with every hinge inside its limits (and the
hinges that leave them), what projecting the raw retarget onto the limits cost (frames
changed by ``controller.motion.joint_limits``, and the largest root-relative joint move between the
raw retarget and the imported clip, after the ankles are put back and the standing legs bent
by ``controller.motion.foot_ik``), stance frames and the highest lowest-foot point among them, the lowest
point of the body, mean pelvis speed and height range, airborne frames; the deepest
self-interpenetration as imported and after the import's cleaning step (mm,
``controller.sim.reference_check``), how far cleaning moved the joints (mm, mean over frames)
and whether the clip is a scene clip (``controller.motion.scene``); then, for clips that fail
the limits, the importer's report of impossible source angles (e.g. a knee past 180 deg).
Also writes the rows as JSON lines to ``--jsonl`` if given.

    python scripts/motion_table.py [PATH ...] [--jsonl out/motion_table.jsonl] [--jobs 2]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from controller.motion.importing import ImportOptions, read_source  # noqa: E402
from controller.motion.joint_limits import project_to_limits  # noqa: E402
from controller.motion.kinematics import joint_positions  # noqa: E402
from controller.motion.library import builtin_motion_files, import_paths  # noqa: E402
from controller.motion.clip_checks import check_clip  # noqa: E402
from controller.motion.retarget import default_body  # noqa: E402
from controller.motion.scene import is_scene  # noqa: E402
from controller.sim.reference_check import check_reference  # noqa: E402
from controller.motion.source import MotionFormatError, NotMotionFile  # noqa: E402


def source_problems(clip) -> list[str]:
    """The importer's warnings about impossible source data for ``clip`` (re-read from its
    source file: cached clips do not keep warnings)."""
    try:
        motion = read_source(clip.source)
    except (MotionFormatError, NotMotionFile, OSError):
        return []
    return [w for w in motion.warnings if w.startswith("impossible source angles")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="*", default=None)
    parser.add_argument("--jsonl", default=None)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    shared = ROOT.parent / "shared" / "motions"
    paths = args.paths or ([shared] if shared.is_dir() else []) + builtin_motion_files()
    report = import_paths(paths, jobs=args.jobs)
    raw = {c.source: c for c in import_paths(paths, jobs=args.jobs,
                                             options=ImportOptions(project_limits=False)).clips}
    cleaned = {c.source: c for c in import_paths(paths, jobs=args.jobs,
                                                 options=ImportOptions(clean_contacts=True)).clips}
    body = default_body()
    rows = []
    for clip in report.clips:
        row = check_clip(clip, body).row()
        source = raw[clip.source]
        row["raw_within_limits"] = check_clip(source, body).within_limits
        row["projected_frames"] = project_to_limits(source, body)[1].frames_changed
        before, after = joint_positions(source, body), joint_positions(clip, body)
        move = np.linalg.norm((after - after[:, :1]) - (before - before[:, :1]), axis=-1)
        row["projection_max_move_m"] = float(move.max())
        contact = check_reference(cleaned[clip.source], body, before=clip)
        row["penetration_mm"] = contact.before["max_penetration_mm"]
        row["cleaned_penetration_mm"] = contact.max_penetration_mm
        row["moved_mm"], row["moved_max_mm"] = contact.moved_mm, contact.moved_max_mm
        row["scene"] = is_scene(clip)
        rows.append(row)
    print(f"{'clip':44s} {'cat':10s} {'T':>5s} {'in-lim':>6s} {'stance':>6s} {'foot<=':>7s} "
          f"{'lowest':>7s} {'v m/s':>6s} {'pelvis':>11s} {'air':>4s} {'raw-in':>6s} {'proj':>4s} "
          f"{'move':>5s} {'pen':>5s} {'pen-c':>5s} {'moved':>5s} {'scene':>5s}  hinges out of range (frames)")
    for r in sorted(rows, key=lambda r: r["name"]):
        print(f"{r['name'][:44]:44s} {r['category'][:10]:10s} {r['frames']:5d} {r['within_limits']:6.3f} "
              f"{r['stance_frames']:6d} {r['stance_foot_max_m']:7.3f} {r['lowest_point_m']:7.3f} "
              f"{r['root_speed_m_s']:6.2f} {r['pelvis_min_m']:5.2f}-{r['pelvis_max_m']:4.2f} "
              f"{r['airborne_frames']:4d} {r['raw_within_limits']:6.3f} {r['projected_frames']:4d} "
              f"{r['projection_max_move_m']:5.2f} {r['penetration_mm']:5.1f} "
              f"{r['cleaned_penetration_mm']:5.1f} {r['moved_mm']:5.1f} {'yes' if r['scene'] else '':>5s}  "
              f"{r['worst_hinges']}")
    ok_limits = sum(r["within_limits"] >= 0.99 for r in rows)
    ok_feet = sum(r["stance_frames"] > 0 and r["stance_foot_max_m"] <= 0.03 for r in rows)
    with_stance = sum(r["stance_frames"] > 0 for r in rows)
    print(f"\n{len(rows)} clips imported, {len(report.failed)} failed, {len(report.skipped)} skipped")
    print(f"joint limits held in >= 99% of frames: {ok_limits}/{len(rows)} "
          f"(the raw retarget before projection: "
          f"{sum(r['raw_within_limits'] >= 0.99 for r in rows)}/{len(rows)})")
    moves = np.array([r["projection_max_move_m"] for r in rows])
    print(f"largest joint move, raw retarget -> imported, per clip: median {np.median(moves) * 100:.1f} cm, "
          f"> 5 cm in {int((moves > 0.05).sum())} clips, > 20 cm in {int((moves > 0.2).sum())}")
    print(f"stance foot within 3 cm of the ground: {ok_feet}/{with_stance} clips with stance frames")
    pen, pen_c = (np.array([r[k] for r in rows]) for k in ("penetration_mm", "cleaned_penetration_mm"))
    moved = np.array([r["moved_mm"] for r in rows])
    most = max(rows, key=lambda r: r["moved_mm"])
    print(f"deepest self-interpenetration per clip, as imported: median {np.median(pen):.1f} mm, "
          f"95th percentile {np.percentile(pen, 95):.1f}; cleaned: median {np.median(pen_c):.2f} mm, "
          f"95th percentile {np.percentile(pen_c, 95):.2f}, worst {pen_c.max():.1f}")
    print(f"joints moved by cleaning (mean over frames): median {np.median(moved):.1f} mm, worst "
          f"{most['name']} {most['moved_mm']:.1f} mm ({most['moved_max_mm']:.0f} mm in its worst frame)")
    print(f"scene clips (out of the splits): {', '.join(r['name'] for r in rows if r['scene']) or 'none'}")
    for _path, message in report.failed:
        print(f"failed: {message}")
    for r, clip in sorted(zip(rows, report.clips), key=lambda rc: rc[0]["name"]):
        if r["raw_within_limits"] < 0.99:
            for w in source_problems(clip):
                print(f"{r['name']}: {w}")
    if args.jsonl:
        Path(args.jsonl).parent.mkdir(parents=True, exist_ok=True)
        with open(args.jsonl, "w") as fh:
            for r in rows:
                fh.write(json.dumps(r) + "\n")


if __name__ == "__main__":
    main()
