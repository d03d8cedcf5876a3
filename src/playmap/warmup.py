"""Worker start-up: load playmap's compiled code in the background (a ``distributed`` preload).

A fresh worker process spends about half a second before its first cell: importing playmap
(numba, and the part of scipy it brings) and loading the kernels' machine code from numba's
cache. The local clusters of :func:`playmap.executor.open_client` name this module as
their workers' preload, so that time passes while the driver is still writing the store's
template. The work runs in a thread: the worker registers at once (a cold cache, which
compiles for about a minute, would otherwise hold up its start), and a task that arrives
early waits on the same import and compiler locks.
"""

from __future__ import annotations

import contextlib
import threading
from typing import Any


def warm() -> None:
    """Import what a cell needs and simulate and classify a 10 ms run (kernels loaded)."""
    from playmap.classify.regimes import classify_run
    from playmap.config import load_config
    from playmap.simulate import simulate

    classify_run(simulate(load_config(overrides=["gesture.duration_s=0.01"]), record="bridge"))


def _warm_quietly() -> None:
    # only a head start: a failure here shows up again, and is reported, in the first task
    with contextlib.suppress(Exception):
        warm()


def dask_setup(worker: Any) -> None:
    """``distributed``'s preload hook: start :func:`warm` in a daemon thread."""
    threading.Thread(target=_warm_quietly, name="playmap-warmup", daemon=True).start()
