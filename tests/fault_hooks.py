"""Fault injection for the tests (importable by worker processes: loky and Dask workers get
this process's ``sys.path``)."""
from __future__ import annotations

import os
from collections.abc import Mapping


class ExitInWorker(Mapping):
    """A design as a ``{key: value}`` mapping that ends any process but the one that made it
    the moment it is read (``os._exit``): a worker crashing under one task, every time."""

    def __init__(self, values: Mapping[str, float], *, code: int = 13) -> None:
        self._values = dict(values)
        self._home = os.getpid()
        self._code = code

    def _check(self) -> None:
        if os.getpid() != self._home:
            os._exit(self._code)

    def __getitem__(self, key: str) -> float:
        self._check()
        return self._values[key]

    def __iter__(self):
        self._check()
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)


def loky_workers() -> list[int]:
    """Pids of this process's loky worker processes (its own children, nothing else)."""
    import psutil
    pids = []
    for child in psutil.Process().children(recursive=False):
        try:
            if any("popen_loky_posix" in part for part in child.cmdline()):
                pids.append(child.pid)
        except psutil.NoSuchProcess:
            pass
    return sorted(pids)


class Kill(Exception):
    """Raised by ``kill_after``'s hook: a search stopped as a kill would stop it."""


def kill_after(n: int | None):
    """(results seen, an ``on_result`` hook that raises ``Kill`` at the n-th result; None:
    never)."""
    seen: list = []

    def on_result(result) -> None:
        seen.append(result)
        if n is not None and len(seen) >= n:
            raise Kill()

    return seen, on_result
