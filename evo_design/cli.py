"""The ``evo-design`` command line: one entry point, one sub-command per job.

Results go to stdout (the last line of a command that reports numbers is one JSON object);
progress and errors go to stderr. Bad input exits with status 2 and a message naming the field.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

import numpy as np

from bodies import BodyBuildError, Design, DesignError, FIELDS, build_humanoid
from bodies.design import parse_assignments


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    pass


def _load_design(path: str | None, assignments: Sequence[str]) -> Design:
    design = Design.load(path) if path else Design.default()
    return design.with_values(parse_assignments(assignments)) if assignments else design


def cmd_body(args: argparse.Namespace) -> int:
    design = _load_design(args.design, args.set or [])
    humanoid = build_humanoid(design)
    path = humanoid.export(args.out)
    print(f"wrote {path} (+ {len(humanoid.assets)} STL meshes) and {args.out}/design.json",
          file=sys.stderr)
    print(json.dumps({**humanoid.summary(), "xml": str(path)}))
    return 0


def cmd_design(args: argparse.Namespace) -> int:
    if args.action == "default":
        design = Design.default()
    elif args.action == "random":
        design = Design.random(np.random.default_rng(args.seed), symmetric=args.symmetric)
    else:  # bounds
        for f in FIELDS:
            print(f"{f.key:24s} base {f.base:<8g} bounds [{f.low:g}, {f.high:g}] {f.unit}")
        return 0
    print(design.to_json())
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evo-design", formatter_class=_Formatter,
        description="Physically valid character creation: build humanoid bodies from designs "
                    "(and, as the project grows, imitate motions with them and search for the "
                    "body that performs them best).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    body = sub.add_parser(
        "body", formatter_class=_Formatter, help="build a design's humanoid and export it",
        description="Build the MuJoCo humanoid of a design and write DIR/humanoid.xml with its "
                    "STL hull meshes beside it and DIR/design.json. The last stdout line is a "
                    "JSON object with mass_kg, height_m, nbody, njnt, nu, ngeom.")
    body.add_argument("--out", required=True, metavar="DIR", help="output folder")
    body.add_argument("--design", metavar="FILE.json", default=None,
                      help="design to start from (default: the base design)")
    body.add_argument("--set", action="append", metavar="KEY=VALUE",
                      help="change one field, repeatable: weight (total-mass scale), height "
                           "(global scale), beta.<phenotype>, length.<segment>, size.<segment>, "
                           "density.<segment> (kg/m^3), friction.<joint> (N*m), gear.<joint>; "
                           "<group>.all sets a whole group; `evo-design design bounds` lists them")
    body.set_defaults(func=cmd_body)

    design = sub.add_parser(
        "design", formatter_class=_Formatter, help="print a design as JSON, or the bounds table",
        description="default: the base design; random: uniform inside the bounds; bounds: every "
                    "field with its base value and bounds.")
    design.add_argument("action", choices=("default", "random", "bounds"))
    design.add_argument("--seed", type=int, default=0, help="seed for `random`")
    design.add_argument("--symmetric", action="store_true",
                        help="for `random`: tie every right-side field to its left twin")
    design.set_defaults(func=cmd_design)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (DesignError, BodyBuildError) as err:
        print(f"evo-design {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
