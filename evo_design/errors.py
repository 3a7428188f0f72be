"""The input errors of the design search and its command line: a setting or an option it
cannot run with."""
from __future__ import annotations

from bodies.errors import InputError


class SettingError(InputError):
    """A search or evaluation setting out of range, or settings that do not fit together (a
    budget too small for the clips, an objective or method that does not exist, an rfc mode the
    controller cannot act in); the message names the setting and what was expected."""


class OptionError(InputError):
    """A command-line option the command cannot run with (out of range, options that do not fit
    together, an output folder that does not fit ``--resume``); the message names the option."""
