"""The design search's own input error: a setting it cannot run with."""
from __future__ import annotations

from bodies.errors import InputError


class SettingError(InputError):
    """A search or evaluation setting out of range, or settings that do not fit together (a
    budget too small for the clips, an objective or method that does not exist, an rfc mode the
    controller cannot act in); the message names the setting and what was expected."""
