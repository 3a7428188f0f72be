"""The one base class of every error that bad input causes, in every package.

A design out of its bounds, a motion file that cannot be read, a checkpoint that is not one, a
saved search that does not fit its settings, a command-line option out of range: each is an
``InputError`` whose message names the file, line or field, and the ``evo-design`` CLI turns
exactly these into ``error: ...`` with exit status 2. Anything else that escapes is a bug, and the
CLI lets it crash with its traceback. It lives in ``bodies``, the package every other imports.
"""
from __future__ import annotations


class InputError(ValueError):
    """Bad input the user can fix; the message names the file, row or field and what was expected.
    A ``ValueError``, so code that checked for ``ValueError`` before still catches it."""
