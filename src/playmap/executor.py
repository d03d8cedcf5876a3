"""The Dask adapter: the only module that imports ``dask``/``distributed`` (lazily).

``open_client`` gives a client of a local process cluster (one thread per worker process, since
the kernels hold the GIL-free numba loop and each task is CPU bound) or of an existing
scheduler. ``map_unordered`` submits tasks from a lazy iterable (the first ones at once, so
they run while the caller gets on with other work), keeps a bounded number in flight, and
yields results as they finish. Without a client it runs the tasks one by one in
this process (the serial fallback used by tests and by ``--workers 0``).

A small text progress renderer lives here too, so the library can draw progress without the
CLI.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import IO, Any, TypeVar

from playmap.errors import PlaymapError

T = TypeVar("T")
R = TypeVar("R")


#: Set by :func:`interrupt_guard`'s SIGINT handler; cleared when the guard ends.
_INTERRUPTED = threading.Event()
#: Set with it when the signal was SIGTERM.
_TERMINATED = threading.Event()


class Terminated(KeyboardInterrupt):
    """SIGTERM (a batch system's time limit, ``kill``) inside :func:`interrupt_guard`: it
    stops the work the way Ctrl-C does, so a sweep's store says what is on disk."""


@contextlib.contextmanager
def interrupt_guard() -> Iterator[None]:
    """Make Ctrl-C stop the work even where another library swallows it.

    Python raises KeyboardInterrupt in whatever code the main thread runs. When that is a
    callback whose exceptions are ignored (distributed's garbage-collection hook, whose
    scheduler runs in this process for a local cluster), the interrupt is lost and the work
    goes on. The handler installed here also records it, and :func:`map_unordered` raises it
    again at the next finished task. SIGTERM, whose default kills the process where it stands
    (leaving a store's counts stale), raises :class:`Terminated` the same way. Each signal is
    left alone where its handler is not the default (SIGINT is ignored in a background job,
    such as a batch system's, where SIGTERM still comes; or an application set its own), and
    the whole guard is a no-op off the main thread.
    """
    import signal

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    catch_int = previous is signal.default_int_handler
    previous_term = signal.getsignal(signal.SIGTERM)
    catch_term = previous_term == signal.SIG_DFL
    if not (catch_int or catch_term):
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        if signum == signal.SIGTERM:
            _TERMINATED.set()
        _INTERRUPTED.set()
        raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt

    unraisable = sys.unraisablehook

    def quiet_unraisable(info: Any) -> None:
        # the swallowed interrupt (recorded above), and what it leaves broken in callbacks
        # on the way out, print no "Exception ignored" tracebacks: the user asked to stop
        if not (_INTERRUPTED.is_set() or isinstance(info.exc_value, KeyboardInterrupt)):
            unraisable(info)

    if catch_int:
        signal.signal(signal.SIGINT, handler)
    if catch_term:
        signal.signal(signal.SIGTERM, handler)
    sys.unraisablehook = quiet_unraisable
    try:
        yield
    finally:
        if catch_int:
            signal.signal(signal.SIGINT, previous)
        if catch_term:
            signal.signal(signal.SIGTERM, previous_term)
        sys.unraisablehook = unraisable
        _INTERRUPTED.clear()
        _TERMINATED.clear()


def _raise_if_interrupted() -> None:
    if _INTERRUPTED.is_set():
        raise Terminated if _TERMINATED.is_set() else KeyboardInterrupt


def default_workers() -> int:
    """Number of worker processes of a local cluster: the CPU cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def open_client(
    workers: int | None = None, scheduler: str | None = None, *, wait: bool = True
) -> Iterator[Any]:
    """A ``distributed.Client``; closed (and a local cluster shut down) on exit.

    Parameters
    ----------
    workers
        Worker processes of a new ``LocalCluster`` (one thread each); default
        :func:`default_workers`. Ignored when ``scheduler`` is given.
    scheduler
        Address of a running scheduler (``tcp://host:8786``): connect to that cluster instead.
        Its workers must have playmap installed; they need not see this machine's disk.
    wait
        Return once the local workers are up (True), or as soon as the scheduler is, with the
        workers still starting (False: the caller does other work meanwhile and calls
        :func:`wait_for_workers` before it counts them). Local workers load playmap's compiled
        code as they start (:mod:`playmap.warmup`).
    """
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler)
        except (OSError, ValueError) as exc:  # unreachable (TimeoutError) or malformed address
            from playmap.errors import InputError

            raise InputError(
                "scheduler (--scheduler)", f"cannot connect to {scheduler!r}: {exc}"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    check_not_starting_as_a_worker()
    import dask

    n = workers if workers is not None else default_workers()
    with (
        dask.config.set(
            {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in MALLOC_ENV.items()}
        ),
        LocalCluster(
            n_workers=0,  # started below, without waiting, by scale()
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # random port: never clash with another cluster
            preload=[WARMUP_PRELOAD],
        ) as cluster,
        Client(cluster) as client,
    ):
        cluster.scale(n)
        if wait:
            wait_for_workers(client)
        yield client


#: The module each local worker imports as it starts (``distributed``'s preload).
WARMUP_PRELOAD = "playmap.warmup"


#: How long local workers may take to start before :func:`wait_for_workers` gives up, s (they
#: take about 1 s; the warm-up, even a cold numba compile, does not hold them up).
WORKER_START_TIMEOUT_S = 300.0


#: The hint for a script that starts a local cluster at import time: each spawned worker
#: imports the script again, runs its work, and never starts.
GUARD_HINT = (
    'a script that runs playmap with local workers needs its work under if __name__ == "__main__":'
)


class WorkerStartError(PlaymapError):
    """Local Dask workers failed to start (CLI exit code 1)."""


def check_not_starting_as_a_worker() -> None:
    """Refuse to start a local cluster from a process that is itself still starting.

    A worker process is spawned: it imports the main script again, as ``__mp_main__``.
    Without the ``__main__`` guard the script's sweep then runs again inside every worker
    while it starts (``multiprocessing`` marks that phase with ``_inheriting``), and the
    workers never come up. Raise :class:`WorkerStartError` there, so the worker fails at once
    with the reason and the parent's :func:`wait_for_workers` stops waiting.
    """
    import multiprocessing

    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise WorkerStartError(
            f"this process is a local worker still starting, not the main script: {GUARD_HINT}"
        )


def wait_for_workers(client: Any | None) -> None:
    """Block until a local cluster's requested workers are up (no-op for the serial fallback
    and for an existing cluster, whose workers may come and go).

    Raises :class:`WorkerStartError` as soon as a worker process has failed to start, and
    ``distributed``'s ``WorkerStartTimeoutError`` after :data:`WORKER_START_TIMEOUT_S`.
    """
    cluster = getattr(client, "cluster", None)
    if cluster is None or not getattr(cluster, "worker_spec", None):
        return
    deadline = time.monotonic() + WORKER_START_TIMEOUT_S
    while True:
        try:
            client.wait_for_workers(len(cluster.worker_spec), timeout=WORKER_POLL_S)
            return
        except TimeoutError:
            failed = [
                name
                for name, worker in list(cluster.workers.items())
                if getattr(getattr(worker, "status", None), "name", "") == "failed"
            ]
            if failed:
                raise WorkerStartError(
                    f"{len(failed)} of {len(cluster.worker_spec)} local Dask workers failed "
                    f"to start (their error is above); {GUARD_HINT}"
                ) from None
            if time.monotonic() > deadline:
                raise


#: How often :func:`wait_for_workers` looks for a worker that failed to start, s.
WORKER_POLL_S = 0.5


#: glibc allocator settings of the local workers (set before they spawn). distributed's default
#: ``MALLOC_TRIM_THRESHOLD_`` of 64 KiB also fixes the mmap threshold at 128 KiB, so every
#: per-cell array (0.2-1.4 MB of waveform) became a fresh mmap whose pages fault in zeroed and
#: go back on free: 6.5 s of system time per 1000 cells of 2 s at 88.2 kHz, a third of a
#: 1-worker sweep's wall time. With these the arrays are reused from the heap (0.8 s).
MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": 64 * 2**20, "MALLOC_TRIM_THRESHOLD_": 128 * 2**20}


def worker_threads(client: Any | None) -> int:
    """Total worker threads of ``client`` (1 for the serial fallback). For a local cluster,
    the threads of the workers it asked for, even those still starting, so that work handed out
    early is cut and queued for all of them."""
    if client is None:
        return 1
    threads = sum(client.nthreads().values())
    spec = getattr(getattr(client, "cluster", None), "worker_spec", None)
    if spec:
        asked = sum(int(s.get("options", {}).get("nthreads", 1)) for s in spec.values())
        threads = max(threads, asked)
    return max(1, threads)


def map_unordered(
    fn: Callable[[T], R],
    batches: Iterable[T],
    client: Any | None = None,
    progress: Callable[[R], None] | None = None,
    *,
    in_flight_per_thread: int = 2,
) -> Iterator[R]:
    """Apply ``fn`` to each batch; yield the results in the order they finish.

    With a client, the first tasks are submitted before this returns: they run (or wait for
    workers that are still starting) while the caller does other work, such as writing the
    store the results go to. ``close()`` on the returned iterator cancels what is still in
    flight; so does an error, or the consumer stopping early.

    Parameters
    ----------
    fn
        A picklable, module-level function (it runs on the workers).
    batches
        Task inputs. The iterable is consumed lazily, only as slots free up, so a generator may
        size later batches from the timings of earlier results.
    client
        A ``distributed.Client``; None runs every task here, one after another, as the
        iterator is consumed.
    progress
        Called with each result before it is yielded.
    in_flight_per_thread
        Tasks kept submitted per worker thread (2: a worker never waits for the driver). The
        thread count is read again as results arrive, so workers that join later (an adaptive
        or still-queued batch-job cluster) get work too.

    Raises
    ------
    Exception
        The first exception a task raises; the tasks still in flight are cancelled.
    """
    if client is None:
        return _map_serial(fn, batches, progress)

    from distributed import as_completed

    source = iter(batches)
    pending = as_completed()

    def top_up() -> None:
        wanted = in_flight_per_thread * worker_threads(client) - pending.count()
        if pending.count() == 0:
            wanted = max(wanted, 1)
        for batch in itertools.islice(source, max(0, wanted)):
            pending.add(client.submit(fn, batch, pure=False))

    def stream() -> Iterator[R]:
        try:
            top_up()
            yield None  # type: ignore[misc]  # primed: the first tasks are in flight
            for fut in pending:
                _raise_if_interrupted()  # a Ctrl-C that was swallowed meanwhile
                result = fut.result()
                fut.release()
                top_up()
                if progress is not None:
                    progress(result)
                yield result
        finally:
            # on an error, close() or when the consumer stops early: drop what is still queued
            remaining = list(pending.futures) if hasattr(pending, "futures") else []
            if remaining:
                client.cancel(remaining)

    results = stream()
    next(results)
    return results


def _map_serial(
    fn: Callable[[T], R], batches: Iterable[T], progress: Callable[[R], None] | None
) -> Iterator[R]:
    for batch in batches:
        _raise_if_interrupted()
        result = fn(batch)
        if progress is not None:
            progress(result)
        yield result


class ProgressBar:
    """A one-line text progress bar: items done/total, rate, ETA (redrawn at most 10 times/s).

    Parameters
    ----------
    total
        Items (cells by default) to compute in this run.
    stream
        Where to draw (stderr by default). Nothing is drawn when ``enabled`` is False.
    label
        Text in front of the bar.
    unit
        What is counted.
    idle_notice
        ``(seconds, text)``: if nothing is done ``seconds`` after the bar starts, print
        ``text`` once above it (a first run compiles the kernels for a minute or more, and a
        bar standing at 0 would look like a hang).
    """

    def __init__(
        self,
        total: int,
        *,
        stream: IO[str] | None = None,
        enabled: bool = True,
        label: str = "sweep",
        unit: str = "cells",
        idle_notice: tuple[float, str] | None = None,
    ) -> None:
        self.total = max(0, int(total))
        self.unit = unit
        self.done = 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.label = label
        self._start = time.perf_counter()
        self._last = 0.0
        self._lock = threading.Lock()  # the idle notice draws from a timer thread
        self._timer: threading.Timer | None = None
        if enabled and self.total:
            self.update(0)  # the bar at 0 at once: the work has started
            if idle_notice is not None:
                seconds, text = idle_notice
                self._timer = threading.Timer(seconds, self._notice_if_idle, args=(text,))
                self._timer.daemon = True
                self._timer.start()

    def _notice_if_idle(self, text: str) -> None:
        if self.done == 0:
            self.message(text)

    def update(self, n: int) -> None:
        """Count ``n`` more items as done and redraw if due."""
        with self._lock:
            self.done = min(self.total, self.done + n)
            now = time.perf_counter()
            if self.enabled and (now - self._last >= 0.1 or self.done >= self.total):
                self._last = now
                self.stream.write("\r" + self.render(now - self._start))
                self.stream.flush()

    def render(self, elapsed_s: float) -> str:
        """The bar's text after ``elapsed_s`` seconds."""
        width = 24
        frac = self.done / self.total if self.total else 1.0
        filled = round(width * frac)
        rate = self.done / elapsed_s if elapsed_s > 0 else 0.0
        if rate > 0 and self.done < self.total:
            eta = _clock((self.total - self.done) / rate)
        else:
            eta = "--:--" if self.done < self.total else _clock(0)
        return (
            f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} "
            f"{self.unit} {100 * frac:3.0f}%  {rate:.1f} {self.unit}/s  ETA {eta}"
        )

    def message(self, text: str) -> None:
        """Print a line of text above the bar (the bar is redrawn under it)."""
        if self.enabled:
            with self._lock:
                now = time.perf_counter()
                blank = " " * len(self.render(now - self._start))
                self.stream.write(f"\r{blank}\r{text}\n" + self.render(now - self._start))
                self.stream.flush()

    def finish(self) -> None:
        """Count everything as done (work estimated from above needed less) and end the line."""
        self.update(self.total - self.done)
        self.close()

    def close(self) -> None:
        """End the line."""
        if self._timer is not None:
            self._timer.cancel()
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds: float) -> str:
    s = round(seconds)
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"
