"""The command line's own input error: an option out of range or options that do not fit
together, or an output folder that does not fit ``--resume``."""
from __future__ import annotations

from bodies.errors import InputError


class OptionError(InputError):
    """A command-line option the command cannot run with; the message names the option."""
