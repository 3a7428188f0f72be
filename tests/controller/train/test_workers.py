"""loky keeps a training worker whose memory grows by design (``keep_loky_worker``)."""
from __future__ import annotations

import os
import time

import numpy as np
import pytest

pytest.importorskip("psutil", reason="loky checks worker memory only with psutil")

_HELD: list = []


def _grow(keep: bool) -> int:
    """Hold 400 MB more than at the worker's first task, then report the worker's pid."""
    from controller.train.experience import keep_loky_worker
    if keep:
        keep_loky_worker()
    _HELD.append(np.ones(50_000_000))          # 400 MB, touched
    time.sleep(1.2)                             # past loky's 1 s between memory checks
    return os.getpid()


@pytest.mark.parametrize("keep", [False, True])
def test_worker_that_grows_is_kept_only_when_asked(keep):
    from joblib.externals.loky import get_reusable_executor
    pids = []
    for k in range(3):
        ex = get_reusable_executor(max_workers=1, reuse=k > 0)   # a fresh worker to start with
        pids.append(ex.submit(_grow, keep).result())
    ex.shutdown(wait=True, kill_workers=True)
    if keep:
        assert len(set(pids)) == 1, pids
    else:
        assert len(set(pids)) > 1, pids        # loky took the growth for a leak
