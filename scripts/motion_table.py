"""Print the retargeting-quality table for every clip: ../shared/motions and the built-in ones.

Per clip, on the default body: fraction of frames with every hinge inside its limits (and the
hinges that leave them), stance frames and the highest lowest-foot point among them, the lowest
point of the body, mean pelvis speed and height range, airborne frames; then, for clips that
fail the limits, the importer's report of impossible source angles (e.g. a knee past 180 deg).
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

from controller.importers import read_source  # noqa: E402
from controller.library import builtin_motion_files, import_paths  # noqa: E402
from controller.motion_checks import check_clip  # noqa: E402
from controller.retarget import default_body  # noqa: E402
from controller.source import MotionFormatError, NotMotionFile  # noqa: E402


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
    body = default_body()
    rows = [check_clip(c, body).row() for c in report.clips]
    print(f"{'clip':44s} {'cat':10s} {'T':>5s} {'in-lim':>6s} {'stance':>6s} {'foot<=':>7s} "
          f"{'lowest':>7s} {'v m/s':>6s} {'pelvis':>11s} {'air':>4s}  hinges out of range (frames)")
    for r in sorted(rows, key=lambda r: r["name"]):
        print(f"{r['name'][:44]:44s} {r['category'][:10]:10s} {r['frames']:5d} {r['within_limits']:6.3f} "
              f"{r['stance_frames']:6d} {r['stance_foot_max_m']:7.3f} {r['lowest_point_m']:7.3f} "
              f"{r['root_speed_m_s']:6.2f} {r['pelvis_min_m']:5.2f}-{r['pelvis_max_m']:4.2f} "
              f"{r['airborne_frames']:4d}  {r['worst_hinges']}")
    ok_limits = sum(r["within_limits"] >= 0.99 for r in rows)
    ok_feet = sum(r["stance_frames"] > 0 and r["stance_foot_max_m"] <= 0.03 for r in rows)
    with_stance = sum(r["stance_frames"] > 0 for r in rows)
    print(f"\n{len(rows)} clips imported, {len(report.failed)} failed, {len(report.skipped)} skipped")
    print(f"joint limits held in >= 99% of frames: {ok_limits}/{len(rows)}")
    print(f"stance foot within 3 cm of the ground: {ok_feet}/{with_stance} clips with stance frames")
    for _path, message in report.failed:
        print(f"failed: {message}")
    for r, clip in sorted(zip(rows, report.clips), key=lambda rc: rc[0]["name"]):
        if r["within_limits"] < 0.99:
            for w in source_problems(clip):
                print(f"{r['name']}: {w}")
    if args.jsonl:
        Path(args.jsonl).parent.mkdir(parents=True, exist_ok=True)
        with open(args.jsonl, "w") as fh:
            for r in rows:
                fh.write(json.dumps(r) + "\n")


if __name__ == "__main__":
    main()
