"""The controller table (the paper's Table 2 analogue) from ``controller eval --json`` outputs.

Each ``--row LABEL CHECKPOINT SPLIT=FILE...`` is one controller: its checkpoint (for the samples
of its own run and of its whole lineage, ``info["samples"]`` / ``info["samples_total"]``, and
its RFC mode) and one ``controller eval --json`` output per split (the JSON is the output's last
line). Rows are re-summarised with ``controller.rollouts.summarize`` over the clips that every
row's file of that split holds (``--all-clips``: each file's own), so a checkpoint whose
training split is larger (one from before the validation split) is compared on the same clips.
Prints the overall table (success by the mean-distance rule and by UHC's largest-distance rule,
MPJPE / MPJPE-g and acceleration error in mm, ``residual_bw`` in body weights with the fraction
of steps it acts), then per category of ``--category-split`` the success and ``residual_bw`` of
every row, then, with ``--clips``, each named clip's success and MPJPE per row.

    python scripts/controller_table.py \\
        --row shipped data/controller/controller.pt train=out/shipped_train.txt val=out/shipped_val.txt \\
        --row "stage A" out/ckA.pt train=out/ckA_train.txt val=out/ckA_val.txt --clips 88_01 90_11
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, fields
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from controller.rollouts import ClipResult, summarize  # noqa: E402

_KNOWN = {f.name for f in fields(ClipResult)}


@dataclass
class Row:
    label: str
    rfc: str
    samples: int          # this run's samples
    samples_total: int    # the lineage's
    evals: dict[str, list[ClipResult]]   # split -> its clips' results


def read_eval(path: str | Path) -> list[ClipResult]:
    """The per-clip results of a ``controller eval --json`` output (its last line); a
    ValueError naming the file when it is not one."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text().strip().splitlines()[-1])
        return [ClipResult(**{k: v for k, v in c.items() if k in _KNOWN}) for c in doc["per_clip"]]
    except (OSError, IndexError, json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a `controller eval --json` output ({err})") from None


def read_row(label: str, checkpoint: str, specs: list[str]) -> Row:
    from controller.checkpoint import Controller
    controller = Controller.load(checkpoint)
    evals = {}
    for spec in specs:
        split, sep, path = spec.partition("=")
        if not sep or not split or not path:
            raise ValueError(f"--row {label}: {spec!r} is not SPLIT=FILE")
        evals[split] = read_eval(path)
    samples = int(controller.info.get("samples", 0))
    return Row(label, controller.rfc, samples, int(controller.info.get("samples_total", samples)),
               evals)


def common_clips(rows: list[Row], split: str) -> set[str] | None:
    """The clips of ``split`` that every row evaluated on it holds (None: no row has it)."""
    sets = [{r.clip for r in row.evals[split]} for row in rows if split in row.evals]
    return set.intersection(*sets) if sets else None


def summaries(rows: list[Row], *, all_clips: bool = False) -> dict[tuple[str, str], dict]:
    """(row label, split) -> ``summarize`` of that row's results on the compared clips."""
    out = {}
    for split in dict.fromkeys(s for row in rows for s in row.evals):
        keep = common_clips(rows, split)
        for row in rows:
            if split in row.evals:
                results = [r for r in row.evals[split] if all_clips or r.clip in keep]
                out[(row.label, split)] = summarize(results)
    return out


def _m(millions: int) -> str:
    return f"{millions / 1e6:.2f} M"


def tables(rows: list[Row], *, category_split: str = "train", clips: list[str] = (),
           all_clips: bool = False) -> str:
    s = summaries(rows, all_clips=all_clips)
    lines = ["| controller | rfc | samples (run / lineage) | split (clips) | success | success (max rule) "
             "| MPJPE / MPJPE-g (mm) | accel | residual_bw (steps with any) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (label, split), d in s.items():
        row = next(r for r in rows if r.label == label)
        lines.append(f"| {label} | {row.rfc} | {_m(row.samples)} / {_m(row.samples_total)} | "
                     f"{split} ({d['clips']}) | {100 * d['success_rate']:.1f}% | "
                     f"{100 * d['success_rate_max']:.1f}% | {d['mpjpe']:.1f} / {d['mpjpe_g']:.1f} | "
                     f"{d['accel']:.1f} | {d['residual_bw']:.3f} ({100 * d['residual_steps']:.0f}%) |")
    have = [r for r in rows if (r.label, category_split) in s]
    if have:
        cats = sorted({c for r in have for c in s[(r.label, category_split)]["per_category"]})
        lines += ["", f"Per category ({category_split}): success / residual_bw", "",
                  "| category | " + " | ".join(r.label for r in have) + " |",
                  "|---|" + "---|" * len(have)]
        for cat in cats:
            cells = []
            for r in have:
                c = s[(r.label, category_split)]["per_category"].get(cat)
                cells.append(f"{c['clips'] * c['success_rate']:.0f}/{c['clips']} / "
                             f"{c['residual_bw']:.3f}" if c else "-")
            lines.append(f"| {cat} | " + " | ".join(cells) + " |")
    if clips:
        lines += ["", "Named clips: success, MPJPE (mm), the split it was evaluated in", "",
                  "| clip | " + " | ".join(r.label for r in rows) + " |", "|---|" + "---|" * len(rows)]
        for name in clips:
            cells = []
            for r in rows:
                found = [(split, x) for split, res in r.evals.items() for x in res if x.clip == name]
                cells.append(f"{'ok' if found[0][1].success else 'fail'} {found[0][1].mpjpe:.1f} "
                             f"({found[0][0]})" if found else "-")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--row", nargs="+", action="append", required=True,
                   metavar="LABEL CHECKPOINT SPLIT=FILE",
                   help="a controller: label, checkpoint, one eval output per split")
    p.add_argument("--category-split", default="train", help="the split of the per-category table")
    p.add_argument("--clips", nargs="*", default=[], metavar="NAME", help="clips to list per row")
    p.add_argument("--all-clips", action="store_true",
                   help="summarise each file's own clips (default: those every row of the split has)")
    args = p.parse_args(argv)
    try:
        rows = []
        for spec in args.row:
            if len(spec) < 3:
                raise ValueError(f"--row {' '.join(spec)}: LABEL CHECKPOINT SPLIT=FILE... expected")
            rows.append(read_row(spec[0], spec[1], spec[2:]))
    except (ValueError, OSError) as err:
        print(f"controller_table: {err}", file=sys.stderr)
        return 2
    print(tables(rows, category_split=args.category_split, clips=args.clips, all_clips=args.all_clips))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
