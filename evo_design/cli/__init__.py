"""The ``evo-design`` command line: one entry point, one sub-command per job.

Results go to stdout (the last line of a command that reports numbers is one JSON object);
progress and errors go to stderr. Bad input (an ``InputError``: a design out of bounds, a
motion file or checkpoint that cannot be read, an option out of range) exits with status 2 and
a message naming the file or field; a usage error is argparse's status 2. Anything else is a
bug and propagates with its traceback.

The parser lives in ``parser.py``; each command group in its own module (``design_cmd``,
``motion_cmd``, ``controller_cmd``, ``search_cmd``, ``design_for_cmd``, ``compare_cmd``,
``evaluate_cmd``, ``export_cmd``).
"""
from __future__ import annotations

import sys
from typing import Sequence

from bodies.errors import InputError
from evo_design.errors import OptionError
from evo_design.cli.parser import build_parser

__all__ = ["main", "build_parser", "OptionError", "error_message"]


def error_message(err: InputError) -> str:
    """The message of an input error as the user should read it: a ``KeyError``'s ``str`` is
    the repr of its argument (quoted), so such an error shows its first argument instead."""
    if isinstance(err, KeyError) and err.args and type(err).__str__ is KeyError.__str__:
        return str(err.args[0])
    return str(err)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evo-design ARGV`` (default: ``sys.argv[1:]``) and return its exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as err:
        print(f"evo-design {args.command}: error: {error_message(err)}", file=sys.stderr)
        return 2
