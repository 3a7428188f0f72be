"""``evo-design body`` and ``evo-design design``: build a design's humanoid, print designs."""
from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

import numpy as np

from bodies import Design, FIELDS, build_humanoid
from bodies.design import parse_assignments


def load_design(path: str | None, assignments: Sequence[str]) -> Design:
    """The design in ``path`` (default: the base design) with ``KEY=VALUE`` changes applied."""
    design = Design.load(path) if path else Design.default()
    return design.with_values(parse_assignments(assignments)) if assignments else design


def cmd_body(args: argparse.Namespace) -> int:
    design = load_design(args.design, args.set or [])
    humanoid = build_humanoid(design)
    path = humanoid.export(args.out)
    print(f"wrote {path} (+ {len(humanoid.assets)} OBJ meshes) and {args.out}/design.json",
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
