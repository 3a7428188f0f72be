"""A process-wide cache of things computed from a clip object (and optionally a design):
keyed by the clip's identity, holding the clip itself so its id cannot be reused while the
entry lives. Clips are shared by every environment of a worker, so one entry serves all."""
from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable, Hashable


class PerClip:
    """``get(clip, extra, compute)``: ``compute()`` once per (clip object, ``extra``); the
    ``maxsize`` most recently used entries kept (``None``: all)."""

    def __init__(self, maxsize: int | None = None) -> None:
        self.maxsize = maxsize
        self._entries: OrderedDict[tuple[int, Hashable], tuple[Any, Any]] = OrderedDict()

    def get(self, clip: Any, extra: Hashable, compute: Callable[[], Any]) -> Any:
        key = (id(clip), extra)
        hit = self._entries.get(key)
        if hit is not None and hit[0] is clip:
            self._entries.move_to_end(key)
            return hit[1]
        value = compute()
        self._entries[key] = (clip, value)
        if self.maxsize is not None:
            while len(self._entries) > self.maxsize:
                self._entries.popitem(last=False)
        return value

    def __len__(self) -> int:
        return len(self._entries)
