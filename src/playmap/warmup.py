"""Worker start-up: load playmap's compiled code in the background (a ``distributed`` preload),
and leave stopping to the driver.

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
import logging
import signal
import threading
from typing import Any

#: The progress bars' notice when nothing has finished after a while (``ProgressBar``'s
#: ``idle_notice``): warm, a task of a sweep takes about 1.5 s and a diagnosis's first
#: simulations well under a second, so 20 s without any result is almost always the first run
#: on a machine compiling the kernels (1-3 minutes on 2 cores, once: numba caches them).
IDLE_NOTICE_S = 20.0
IDLE_NOTICE: tuple[float, str] = (
    IDLE_NOTICE_S,
    f"playmap: nothing has finished after {IDLE_NOTICE_S:g} s. The first run on a machine "
    "compiles the kernels (1-3 minutes, once; later runs load them from numba's cache).",
)


def warm() -> None:
    """Import what a cell needs and simulate and classify a 70 ms run (kernels loaded; the
    shortest the config allows: 10 periods of the default cello D)."""
    from playmap.classify.regimes import classify_run
    from playmap.config import load_config
    from playmap.simulate import simulate

    classify_run(simulate(load_config(overrides=["gesture.duration_s=0.07"]), record="bridge"))


def _warm_quietly() -> None:
    # only a head start: a failure here shows up again, and is reported, in the first task
    with contextlib.suppress(Exception):
        warm()


def _not_a_cancelled_task(record: logging.LogRecord) -> bool:
    # A task cancelled because the driver stops (Ctrl-C, an error) is logged as a WARNING
    # with its coroutine's repr; the driver has already said why it stops.
    return "ended with CancelledError" not in record.getMessage()


def _not_a_lost_heartbeat(record: logging.LogRecord) -> bool:
    # A local worker's scheduler runs in the driver. When the driver stops (Ctrl-C, an
    # error) the scheduler closes first, and a heartbeat already on its way fails with an
    # ERROR and a traceback; the driver has already said why it stops. A worker that really
    # loses its scheduler is closed by distributed and reported by the driver as lost.
    return not record.getMessage().startswith(
        "Failed to communicate with scheduler during heartbeat"
    )


def dask_setup(worker: Any) -> threading.Thread:
    """``distributed``'s preload hook: start :func:`warm` in a daemon thread (returned; the
    hook's caller ignores it), and make the worker ignore SIGINT.

    Ctrl-C at a terminal reaches the whole process group, local workers included. The driver
    stops the sweep and closes the cluster; a worker that took the signal itself would only
    print its own KeyboardInterrupt traceback on the way out.
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed.worker.state_machine").addFilter(_not_a_cancelled_task)
    logging.getLogger("distributed.worker").addFilter(_not_a_lost_heartbeat)
    thread = threading.Thread(target=_warm_quietly, name="playmap-warmup", daemon=True)
    thread.start()
    return thread
