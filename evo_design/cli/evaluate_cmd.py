"""``evo-design evaluate`` (a CSV of designs scored on clips) and ``evo-design categories``
(the categories of the library a search looks clips up in).

``evaluate`` streams: design rows are read and scored a block at a time (``BLOCK_ROWS``), each
pair's result is appended to ``--out`` (and flushed) as it finishes, and a row's summary line is
printed once all its clips are done, so memory stays flat for any number of rows and a killed
run loses only the pairs in flight. ``--resume`` reads ``--out`` back (a last line cut short by
the kill is dropped), skips every finished (row, clip) pair and appends the rest.

Every row records the judge that scored it (``evo_design.judge``: the controller's SHA-256, the
rfc mode, the references, the position units), the SHA-256 of the designs file and its design's
id (``design_id``: the start of the SHA-256 of ``design_key``). ``--resume`` goes on only
under the same judge and from the same designs file (the message names what differs, and the
first line whose design changed); an output written before rows recorded them is refused.
``--rescore`` sets an existing ``--out`` aside (``NAME.rescored-<UTC time>.csv``) and starts
over; without ``--resume`` or ``--rescore`` an existing one is refused, never overwritten.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Iterable, Iterator

from bodies import DesignError
from evo_design import targets as clip_choice
from evo_design.errors import OptionError
from evo_design.cli.search_cmd import evaluator_config
from evo_design.report import METRICS, finite

BODY_COLUMNS = ("height_m", "mass_kg", "bmi", "asymmetry", "fields_moved", "strength_per_kg",
                "density_min", "density_max", "outside_preset")
"""The design's plausibility figures (``evo_design.report.plausibility``), on each of its rows."""

JUDGE_COLUMNS = ("controller_sha256", "rfc", "references", "positions", "importer")
"""The judge that scored a row (``evo_design.judge.Judge``'s fields)."""

RECORD_COLUMNS = JUDGE_COLUMNS + ("designs_sha256", "design_id")
"""What a resume checks a row against: its judge, the designs file's SHA-256, the design's id
(empty on a bad row's)."""

PAIR_COLUMNS = ("line", "clip", "category", "frames", "success", "mpjpe", "mpjpe_g", "accel",
                "resets", "first_failure", "ret", "episode_return", "diverged",
                "error") + BODY_COLUMNS + RECORD_COLUMNS
"""The columns of ``evaluate --out``: one row per (design, clip) pair; a bad design row is one
row with its error and no clip."""

_OLDER_LAYOUTS = (PAIR_COLUMNS[:-len(BODY_COLUMNS + RECORD_COLUMNS)],
                  PAIR_COLUMNS[:-len(RECORD_COLUMNS) - 1], PAIR_COLUMNS[:-len(RECORD_COLUMNS)])
"""Earlier ``--out`` layouts (before the body columns, before ``outside_preset``, before the
record columns): written before rows recorded their judge, so a resume refuses them."""

DESIGN_ID_CHARS = 16
"""Hex digits of a design's id (of the SHA-256 of its ``design_key``)."""

_PAIR_FIELDS = PAIR_COLUMNS[1:PAIR_COLUMNS.index("error") + 1]
"""The columns a pair result fills (``PairResult``'s fields of the same names)."""

BLOCK_ROWS = 64
"""Design rows read and handed to the evaluator at a time (a few tasks per worker)."""


def _cell(v) -> str:
    """A CSV cell: floats in full precision (``repr``), so a resumed run reads back exactly
    what a fresh one holds; booleans as True/False."""
    return repr(v) if isinstance(v, float) else str(v)


def _finished_pairs(path: Path) -> tuple[dict[int, dict[str, dict]], tuple[str, ...]]:
    """({line: {clip: row}} of an existing ``--out`` (the error row of a bad design under clip
    ""), its columns), truncating a last line that a kill cut short."""
    raw = path.read_bytes()
    cut = len(raw) if raw.endswith(b"\n") or not raw else raw.rfind(b"\n") + 1
    if cut < len(raw):
        with open(path, "r+b") as fh:
            fh.truncate(cut)
    text = raw[:cut].decode("utf-8", errors="replace")
    reader = csv.DictReader(text.splitlines())
    if reader.fieldnames is None:
        return {}, PAIR_COLUMNS
    columns = tuple(reader.fieldnames)
    if columns in _OLDER_LAYOUTS:
        from evo_design.judge import unjudged
        raise OptionError(unjudged(str(path)))
    if columns != PAIR_COLUMNS:
        raise OptionError(f"{path}: not an `evaluate --out` file (columns {reader.fieldnames[:4]}"
                          f"...); --resume appends only to one")
    done: dict[int, dict[str, dict]] = {}
    for number, row in enumerate(reader, start=2):
        try:
            line = int(row["line"])
        except (TypeError, ValueError):
            raise OptionError(f"{path}, line {number}: 'line' is not a row number") from None
        done.setdefault(line, {})[row["clip"] or ""] = row
    return done, columns


def design_id(design) -> str:
    """A design's id in ``--out``: the first ``DESIGN_ID_CHARS`` hex digits of the SHA-256 of
    its key (``design_key``)."""
    import hashlib
    from evo_design.evaluator import design_key
    return hashlib.sha256(design_key(design).encode()).hexdigest()[:DESIGN_ID_CHARS]


def _check_record(path: Path, done: dict[int, dict[str, dict]], *, judge, designs: Path,
                  designs_sha256: str) -> None:
    """``OptionError`` when a finished row of ``path`` was scored by another judge (naming
    the row and each field, stored vs now) or from another designs file (naming both digests
    and the first line whose design is not the one scored there)."""
    from bodies import read_designs_csv
    from evo_design.judge import Judge, JudgeError, judge_mismatch
    for line in sorted(done):
        for clip, row in done[line].items():
            try:
                stored = Judge.from_record({k: row[k] for k in JUDGE_COLUMNS},
                                           source=f"{path}, row of line {line}")
            except JudgeError as err:
                raise OptionError(str(err)) from None
            message = judge_mismatch(f"{path}, row of designs line {line}"
                                     + (f" on {clip}" if clip else ""), stored, judge)
            if message:
                raise OptionError(message)
    stored = {row["designs_sha256"] for rows in done.values() for row in rows.values()}
    if not stored or stored == {designs_sha256}:
        return
    ids = {line: {row["design_id"] for row in rows.values()} for line, rows in done.items()}
    changed = "the rows scored so far are the same: rows were added or removed after them"
    seen = set()
    for r in read_designs_csv(designs):
        seen.add(r.line)
        if r.line in ids and ids[r.line] != {design_id(r.design) if r.design is not None else ""}:
            changed = f"line {r.line} holds another design than the one scored there"
            break
    else:
        missing = sorted(set(ids) - seen)
        if missing:
            changed = f"line {missing[0]}, scored, is gone"
    raise OptionError(f"{path}: scored from another designs file than {designs} (designs_sha256 "
                      f"{sorted(stored)[0][:16]}... stored vs {designs_sha256[:16]}... now: "
                      f"{changed}); resume with the same designs file, or --rescore to score "
                      "afresh (the old output is kept aside)")


def _pair(row: dict):
    """A ``PairResult`` from its ``--out`` row (the design key, which the file names by line,
    left empty), so fresh and resumed pairs are summarised by one function."""
    from evo_design.evaluator import PairResult
    num = lambda k, t: t(row[k]) if row.get(k, "") != "" else t("nan")
    return PairResult(design="", clip=row["clip"], category=row["category"],
                      frames=int(row["frames"]), steps=int(row["frames"]) - 1,
                      success=row["success"] == "True", mpjpe=num("mpjpe", float),
                      mpjpe_g=num("mpjpe_g", float), accel=num("accel", float),
                      resets=int(row["resets"]), first_failure=int(row["first_failure"]),
                      ret=num("ret", float), episode_return=num("episode_return", float),
                      diverged=row["diverged"] == "True", error=row["error"])


def _summary(rows: Iterable[dict]) -> dict:
    """A design row's numbers over its clips (``summarize_pairs``): success rate, mean MPJPE,
    MPJPE-g and acceleration error (mm), the summed episode return, and how many pairs failed
    to run or diverged."""
    from evo_design.evaluator import summarize_pairs
    s = summarize_pairs([_pair(r) for r in rows])
    return {**{k: s[k] for k in METRICS + ("return",)}, "errors": s["errors"] + s["diverged"]}


def _print_row(line: int, s: dict) -> None:
    if "error" in s:
        print(f"{line:5d}  error: {s['error']}", flush=True)
    else:
        print(f"{line:5d} {s['success_rate']:8.3f} {s['mpjpe']:7.1f} {s['mpjpe_g']:8.1f} "
              f"{s['accel']:6.1f} {s['return']:8.2f}"
              + (f"  ({s['errors']} failed pairs)" if s["errors"] else ""), flush=True)


def _blocks(rows: Iterator, size: int) -> Iterator[list]:
    block = []
    for row in rows:
        block.append(row)
        if len(block) == size:
            yield block
            block = []
    if block:
        yield block


def _count_rows(path: Path) -> int | None:
    """Data rows of the CSV for the progress bar (its lines less the header; None if unreadable)."""
    try:
        with open(path, "rb") as fh:
            return max(sum(1 for _ in fh) - 1, 0)
    except OSError:
        return None


def cmd_evaluate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from bodies import read_designs_csv
    from evo_design.evaluator import Evaluator, design_key

    from evo_design.cli.search_cmd import start_over
    from evo_design.judge import file_digest

    if (args.resume or args.rescore) and not args.out:
        raise OptionError(f"{'--resume' if args.resume else '--rescore'} needs --out (the "
                          "results to go on from, or to start over)")
    out = Path(args.out) if args.out else None
    if out is not None and args.rescore and out.exists() and out.stat().st_size:
        start_over(out, True)
    resume = args.resume and not args.rescore
    used = out is not None and out.exists() and out.stat().st_size > 0
    if used and not resume:
        raise OptionError(f"{out} holds results already; pass --resume to go on with them, "
                          "--rescore to start over (they are kept aside), or choose another --out")
    done, columns = _finished_pairs(out) if used else ({}, PAIR_COLUMNS)
    rows = read_designs_csv(args.designs)               # a bad header raises, naming the file
    first = next(rows, None)
    if first is None:
        raise DesignError(f"{args.designs}: no design rows")
    rows = (r for part in ([first], rows) for r in part)
    designs_sha256 = file_digest(args.designs)
    with Evaluator(evaluator_config(args)) as ev:
        if done:
            _check_record(out, done, judge=ev.judge, designs=Path(args.designs),
                          designs_sha256=designs_sha256)
        record = {**ev.judge.record(), "designs_sha256": designs_sha256}
        info = ev.controller_info
        if args.clips:
            library = clip_choice.lazy_library(info, args.library, include_scene=args.include_scene)
            from controller.checkpoint import reference_options
            clips = clip_choice.clip_specs(args.clips, lambda name: clip_choice.named_clip(
                info, name, library_dir=args.library, library=library),
                options=reference_options(info))           # files as the judge's references
        else:
            clips = clip_choice.test_split(info, None, include_scene=args.include_scene)
        if not clips:
            raise OptionError("no clips to evaluate on (the checkpoint records no test split: "
                              "give --clips)")
        names = [c.name for c in clips]
        fh = None
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
            fresh = not used or out.stat().st_size == 0    # a header cut short: dropped
            fh = open(out, "w" if fresh else "a", newline="")
            writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
            if fresh:
                writer.writeheader()
                fh.flush()
        summaries: list[dict] = []
        n_rows = n_bad = 0
        bar = tqdm(total=_count_rows(Path(args.designs)), unit="design", file=sys.stderr,
                   dynamic_ncols=True, disable=args.no_progress, desc="evaluate")
        print(f"{'line':>5s} {'success':>8s} {'mpjpe':>7s} {'mpjpe_g':>8s} {'accel':>6s} {'return':>8s}",
              flush=True)
        try:
            for block in _blocks(rows, BLOCK_ROWS):
                pending: dict[int, dict[str, dict]] = {}     # line -> {clip: output row}
                todo: dict[int, tuple] = {}                  # line -> (design, missing clips)
                for r in block:
                    n_rows += 1
                    have = done.get(r.line, {})
                    if r.design is None:
                        n_bad += 1
                        print(f"line {r.line}: error: {r.error}", file=sys.stderr)
                        if "" not in have and fh is not None:
                            writer.writerow({"line": r.line, "error": r.error, **record,
                                             "design_id": ""})
                        summaries.append({"line": r.line, "error": r.error})
                        _print_row(r.line, summaries[-1])
                        bar.update(1)
                        continue
                    pending[r.line] = {c: have[c] for c in names if c in have}
                    missing = [c for c in clips if c.name not in have]
                    if missing:
                        todo[r.line] = (r.design, missing)
                    else:
                        _finish(r.line, pending, summaries, bar)
                if fh is not None:
                    fh.flush()
                groups: dict[tuple[str, ...], list[int]] = {}  # same missing clips together
                for line, (_, missing) in todo.items():
                    groups.setdefault(tuple(c.name for c in missing), []).append(line)
                for group, lines in groups.items():
                    by_key: dict[str, list[int]] = {}        # design key -> its lines here
                    for line in lines:
                        by_key.setdefault(design_key(todo[line][0]), []).append(line)
                    group_clips = [c for c in clips if c.name in group]

                    body = {key: {**_body_cells(todo[ls[0]][0], args.preset), **record,
                                  "design_id": design_id(todo[ls[0]][0])}
                            for key, ls in by_key.items()}

                    def on_result(p, by_key=by_key, body=body):   # (bound now: the loop rebinds)
                        for line in by_key.get(p.design, ()):
                            row = {"line": line, **{k: getattr(p, k) for k in _PAIR_FIELDS},
                                   **body[p.design]}
                            row = {k: _cell(v) for k, v in row.items()}
                            if fh is not None:
                                writer.writerow(row)
                                fh.flush()
                            pending[line][p.clip] = row
                            if len(pending[line]) == len(names):
                                _finish(line, pending, summaries, bar)

                    ev.evaluate([todo[line][0] for line in lines], group_clips, on_result=on_result)
        finally:
            bar.close()
            if fh is not None:
                fh.close()
    if out is not None:
        print(f"wrote {out}", file=sys.stderr)
    summaries.sort(key=lambda s: s["line"])
    print(json.dumps(finite({"designs": n_rows, "bad_rows": n_bad, "clips": names,
                             "pairs": (n_rows - n_bad) * len(names), "out": args.out,
                             "rows": summaries})))
    return 0


def _body_cells(design, preset: str) -> dict:
    """The design's ``BODY_COLUMNS`` (computed without a build: ``bodies.measures``;
    ``outside_preset`` against ``--preset``); empty for a design whose hulls cannot be made
    (its pairs say why)."""
    from evo_design.report import plausibility
    try:
        figures = plausibility(design, preset=preset)
    except (ValueError, RuntimeError):     # SciPy's QhullError is a RuntimeError
        return {}
    return {k: figures[k] for k in BODY_COLUMNS}


def _finish(line: int, pending: dict, summaries: list, bar) -> None:
    """A design row whose clips are all done: its summary, printed and kept."""
    s = {"line": line, **_summary(pending.pop(line).values())}
    summaries.append(s)
    _print_row(line, s)
    bar.update(1)


def cmd_categories(args: argparse.Namespace) -> int:
    from controller.checkpoint import Controller
    info = Controller.load(args.checkpoint).info if args.library is None else {}
    library = clip_choice.search_library(info, args.library)
    cats = {}
    for name, members in library.categories().items():
        members = [n for n in members if args.mirrored or not library[n].mirrored]
        if members:
            cats[name] = members
    for name, members in cats.items():
        shown = ", ".join(members[:8]) + (f" ... (+{len(members) - 8})" if len(members) > 8 else "")
        print(f"{name:12s} {len(members):4d}  {shown}")
    print(json.dumps(cats))
    return 0
