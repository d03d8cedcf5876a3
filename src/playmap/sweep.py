"""Sweep orchestration: grid (or session) -> tasks -> executor -> store. No Dask import here.

The run of a sweep, in order:

1. load and validate the config (with ``--set`` overrides) and build the :class:`SweepGrid`;
2. build the store template (:func:`playmap.schema.template`) and open or create the store,
   which refuses a store of another configuration (``config_sha256``) unless ``overwrite``;
3. list the chunks that are not done (resume), start the executor only if work is left;
4. hand out *batches* of cells (:class:`Batch`, flat cell numbers plus the grid) to the
   workers, each sized to about :data:`TARGET_TASK_S` of work, first from an estimate of the
   cost per cell (samples per cell x :data:`ESTIMATED_S_PER_SAMPLE`) and then from the measured
   time per cell of the finished batches;
5. as results arrive, the driver fills per-chunk buffers and writes each chunk once it is
   complete (one aligned region write per chunk, ``done`` last);
6. record the counts in the attributes and consolidate the metadata.

A cell's result depends only on its config, so the order in which batches finish cannot change
the store: a resumed store equals one written in one go.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from playmap import schema
from playmap.config import Overrides, SweepConfig, load_sweep_config, plain_number
from playmap.errors import InputError
from playmap.grid import Cell, SweepGrid

#: Work per task the batch sizer aims at, s. Measured scheduling overhead of a LocalCluster is a
#: few ms per task (docs/design/store-layout.md), so 1.5 s keeps it well below 1 %.
TARGET_TASK_S = 1.5
#: Cost assumed per nominal sample before any batch has been timed, s (everything a cell costs
#: over its samples; measured 13-36 ns on the development machine, December 15: the fixed
#: per-cell part weighs most in short records; docs/design/store-layout.md). Set at the
#: heavier end, so that a chunk never holds much more than TARGET_CHUNK_S of work.
ESTIMATED_S_PER_SAMPLE = 5e-8
#: Chunks of a new store hold about this much work, s (by the estimate), capped below.
TARGET_CHUNK_S = 6.0
MAX_CHUNK_CELLS = 65536
#: A new store has at least this many chunks (of at least MIN_CHUNK_CELLS cells) whatever the
#: estimate says, so that an interrupted sweep keeps most of what it computed: a chunk is
#: written once all its cells are done, and a 400-cell sweep was one chunk, lost whole to a
#: Ctrl-C (the estimate runs several times low on short records).
MIN_CHUNKS = 16
MIN_CHUNK_CELLS = 64
#: Largest batch handed to one worker, cells.
MAX_BATCH_CELLS = 100_000
#: Near the end of a sweep, batches shrink to a share of what is left (guided scheduling), so
#: that the workers finish together, but never below this much work, s (a task costs the
#: driver about 5 ms: docs/scaling.md).
MIN_TASK_S = 0.2

CellFn = Callable[[Cell], Mapping[str, Any]]


# --------------------------------------------------------------------------------------------
# The per-cell task
# --------------------------------------------------------------------------------------------
def evaluate_cell(cell: Cell) -> dict[str, Any]:
    """Simulate one cell and classify the run; a mapping of :data:`schema.VARIABLES` values.

    Pure: the result depends only on ``cell.config``; no I/O. ``samples_simulated`` is the
    run's ``n_samples`` (early stop may end a run before the gesture's duration).
    """
    from playmap.classify.regimes import classify_run
    from playmap.simulate import simulate

    # classified from the bridge force alone, then dropped: no need to copy an early stop's
    run = simulate(cell.config, record="bridge", copy=False)
    values = dict(classify_run(run).as_dict())
    values["samples_simulated"] = int(run.n_samples)
    return values


@dataclass(frozen=True)
class Batch:
    """A task: the cells ``flats`` (C-order numbers) of ``grid``, evaluated by ``cell_fn``."""

    grid: SweepGrid
    flats: np.ndarray
    cell_fn: CellFn = evaluate_cell


@dataclass
class BatchResult:
    """What a worker sends back: one small numpy array per store variable, plus timing.

    ``values[name][i]`` belongs to cell ``flats[i]``; ``messages`` maps failed cells to their
    error text; ``elapsed_s`` is the worker's compute time for the batch.
    """

    flats: np.ndarray
    values: dict[str, np.ndarray]
    messages: dict[int, str]
    elapsed_s: float


def run_batch(batch: Batch) -> BatchResult:
    """Evaluate every cell of ``batch`` (runs on a worker).

    A cell whose config is refused gets ``failure = invalid_config``; one whose simulation or
    classification raises gets ``failure = error``; both get ``regime = failed`` and NaN
    elsewhere, and the sweep goes on.
    """
    start = time.perf_counter()
    n = len(batch.flats)
    values = schema.empty_results(n)
    messages: dict[int, str] = {}
    flats = batch.flats.tolist()
    for i, (flat, cell) in enumerate(zip(flats, batch.grid.cells(flats), strict=True)):
        if isinstance(cell, InputError):
            values[schema.FAILURE][i] = schema.Failure.invalid_config
            messages[flat] = str(cell)
        else:
            try:
                result = batch.cell_fn(cell)
                for name in schema.VARIABLES:
                    values[name][i] = result[name]
            except Exception as exc:
                for name in schema.VARIABLES:
                    values[name][i] = schema.fill_value(name)
                values[schema.FAILURE][i] = schema.Failure.error
                messages[flat] = f"{type(exc).__name__}: {exc}"
        values[schema.DONE][i] = True
    return BatchResult(
        flats=batch.flats, values=values, messages=messages, elapsed_s=time.perf_counter() - start
    )


# --------------------------------------------------------------------------------------------
# Batch sizing
# --------------------------------------------------------------------------------------------
@dataclass
class BatchSizer:
    """Cells per task so that a task is about ``target_s`` of work.

    Starts from ``estimate_s_per_cell``; each finished batch updates the measured cost per cell
    (total worker time over total cells, so small and large batches weigh by their cells).
    """

    estimate_s_per_cell: float
    target_s: float = TARGET_TASK_S
    max_cells: int = MAX_BATCH_CELLS
    _time_s: float = 0.0
    _cells: int = 0

    def observe(self, result: BatchResult) -> None:
        """Account for a finished batch."""
        self._time_s += result.elapsed_s
        self._cells += len(result.flats)

    @property
    def timed(self) -> bool:
        """True once a batch has been timed."""
        return self._cells > 0

    @property
    def s_per_cell(self) -> float:
        """Current estimate of the work per cell, s."""
        if self._cells and self._time_s > 0:
            return self._time_s / self._cells
        return self.estimate_s_per_cell

    def size(self) -> int:
        """Cells for the next task."""
        return int(min(self.max_cells, max(1, round(self.target_s / self.s_per_cell))))

    def tail_size(self, remaining: int, threads: int) -> int:
        """Cells for the next task when ``remaining`` cells are still to be handed out to
        ``threads`` worker threads: :meth:`size`, or less near the end, a quarter of an even
        share of what is left (each thread also has tasks queued), down to :data:`MIN_TASK_S`
        of work. A thread that gets the last full-size task would otherwise finish up to a
        task's time after the others."""
        floor = max(1, round(MIN_TASK_S / self.s_per_cell))
        guided = max(floor, math.ceil(remaining / (4 * threads)))
        return int(min(self.size(), guided, remaining))


def _batches(
    grid: SweepGrid,
    cells: np.ndarray,
    sizer: BatchSizer,
    cell_fn: CellFn,
    threads: int,
) -> Iterator[Batch]:
    """Cut ``cells`` (in chunk order) into batches, sized when each is requested.

    Early batches are kept small enough that every worker gets one while the first timing
    comes in (no more than the cells divided evenly over the threads); the last ones shrink
    (:meth:`BatchSizer.tail_size`).
    """
    start = 0
    n = len(cells)
    while start < n:
        size = sizer.tail_size(n - start, threads)
        if not sizer.timed:
            size = max(1, min(size, math.ceil(n / (2 * threads))))
        yield Batch(grid=grid, flats=cells[start : start + size], cell_fn=cell_fn)
        start += size


# --------------------------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------------------------
@dataclass
class SweepSummary:
    """What a sweep did: the store, cell counts and timing."""

    path: Path
    cells_total: int
    cells_computed: int
    cells_resumed: int
    cells_failed: int
    elapsed_s: float
    tasks: int = 0
    s_per_cell: float = float("nan")
    attrs: dict[str, Any] = field(default_factory=dict, repr=False)

    def failures(self) -> dict[int, str]:
        """Failure messages recorded in the store, by C-order cell number."""
        return {int(k): v for k, v in json.loads(self.attrs.get("failures", "{}")).items()}

    def line(self) -> str:
        """One-line summary for the command line."""
        rate = self.cells_computed / self.elapsed_s if self.elapsed_s > 0 else 0.0
        parts = [
            f"{self.path}: {self.cells_total} cells",
            f"{self.cells_computed} computed",
            f"{self.cells_resumed} already done",
            f"{self.cells_failed} failed",
        ]
        return ", ".join(parts) + f" ({self.elapsed_s:.1f} s, {rate:.1f} cells/s)"


def sweep(
    source: str | Path | SweepConfig,
    out: str | Path,
    *,
    overrides: Overrides = (),
    workers: int | None = None,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: bool = False,
    cell_fn: CellFn | None = None,
    f0_hz: float | None = None,
    z0_kg_s: float | None = None,
) -> Path:
    """Run a sweep and write (or resume) its zarr store; return the store's path.

    Parameters
    ----------
    source
        A sweep config (``.toml``), a recorded-run session folder, or a
        :class:`~playmap.config.SweepConfig` already loaded (``overrides`` then do not apply).
    out
        The zarr store to write (``shared/spec/results.md``).
    overrides
        ``KEY=VALUE`` strings applied by dotted TOML path before validation, or ``(key,
        value)`` pairs or a ``{key: value}`` mapping of Python values
        (:func:`~playmap.config.load_config`).
    workers
        Worker processes of a local Dask cluster (default: the CPU cores); ``0`` computes in
        this process without Dask.
    scheduler
        Address of an existing Dask scheduler to use instead of a local cluster.
    overwrite
        Replace an existing store instead of resuming it (required when its config differs).
    progress
        Draw a progress bar on stderr.
    cell_fn
        The per-cell function (default :func:`evaluate_cell`); picklable, module level. For
        tests and for studies that compute something else per cell.
    f0_hz, z0_kg_s
        For a session: the nominal open-string fundamental (Hz) and impedance (kg/s), needed
        where ``instrument.toml`` does not give them and winning over it where it does (with
        a :class:`~playmap.errors.PlaymapNote`). A config gives these in ``[string]`` instead.

    Raises
    ------
    InputError
        Bad config, ``--set`` string, source, or an ``out`` that cannot be used; nothing on
        disk is changed.
    """
    return run_sweep(
        source,
        out,
        overrides=overrides,
        workers=workers,
        scheduler=scheduler,
        overwrite=overwrite,
        progress=progress,
        cell_fn=cell_fn,
        f0_hz=f0_hz,
        z0_kg_s=z0_kg_s,
    ).path


def run_sweep(
    source: str | Path | SweepConfig,
    out: str | Path,
    *,
    overrides: Overrides = (),
    workers: int | None = None,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: bool = False,
    cell_fn: CellFn | None = None,
    f0_hz: float | None = None,
    z0_kg_s: float | None = None,
) -> SweepSummary:
    """:func:`sweep`, returning a :class:`SweepSummary` (used by the command line)."""
    workers = checked_workers(workers)
    if workers != 0 and not scheduler:
        from playmap.executor import check_not_starting_as_a_worker

        check_not_starting_as_a_worker()  # before the store's lock is taken
    if isinstance(source, SweepConfig):
        if overrides:
            raise InputError(
                "overrides", "apply to a config file; a loaded SweepConfig is already built"
            )
        _no_session_options(f0_hz, z0_kg_s)
        config = source
    else:
        if not isinstance(source, (str, Path)):
            raise TypeError(f"source must be a path or a SweepConfig, not {type(source).__name__}")
        source = Path(source)
        if source.is_dir():
            if overrides:
                raise InputError("--set", "overrides apply to config files, not to session folders")
            return sweep_session(
                source,
                out,
                workers=workers,
                scheduler=scheduler,
                overwrite=overwrite,
                progress=progress,
                f0_hz=f0_hz,
                z0_kg_s=z0_kg_s,
            )
        _no_session_options(f0_hz, z0_kg_s)
        if not source.exists():
            raise InputError(str(source), "does not exist (give a .toml sweep config or a session)")
        if source.suffix.lower() != ".toml":
            raise InputError(str(source), "must be a .toml sweep config or a session folder")
        config = load_sweep_config(source, overrides)
    return sweep_config(
        config,
        out,
        workers=workers,
        scheduler=scheduler,
        overwrite=overwrite,
        progress=progress,
        cell_fn=cell_fn,
    )


def checked_workers(workers: Any) -> int | None:
    """``workers`` as a Python int >= 0 (a numpy integer too), or None (one per CPU core);
    anything else is an InputError naming ``workers`` and the rule."""
    if workers is None:
        return None
    n = plain_number(workers)
    if not isinstance(n, int) or n < 0:
        raise InputError(
            "workers (--workers)",
            "must be an integer >= 0 (0: in this process, without Dask) or None (one per CPU "
            f"core), got {workers!r}",
        )
    return n


def _no_session_options(f0_hz: float | None, z0_kg_s: float | None) -> None:
    """Refuse ``--f0-hz``/``--z0-kg-s`` for a config: they stand in for a session's
    ``instrument.toml``."""
    for option, value in (("--f0-hz", f0_hz), ("--z0-kg-s", z0_kg_s)):
        if value is not None:
            raise InputError(
                option, "applies to session folders; for a config use --set string.f0_hz=..."
            )


def sweep_options(config: SweepConfig) -> dict[str, Any]:
    """The optional ``[sweep]`` table: ``chunk_cells`` (cells per store chunk, int >= 1).

    These change how the store is cut, never its contents, so they are not part of the hash.
    """
    table = config.raw.get("sweep", {}) if config.raw else {}
    if not isinstance(table, Mapping):
        raise InputError("sweep", "must be a table")
    known = {"chunk_cells"}
    for key in table:
        if key not in known:
            raise InputError(f"sweep.{key}", f"unknown key; known: {', '.join(sorted(known))}")
    chunk_cells = table.get("chunk_cells")
    if chunk_cells is not None and (
        not isinstance(chunk_cells, int) or isinstance(chunk_cells, bool) or chunk_cells < 1
    ):
        raise InputError("sweep.chunk_cells", "must be an integer >= 1")
    return {"chunk_cells": chunk_cells}


def _summary_attrs(grid: SweepGrid) -> dict[str, float]:
    """f0 (Hz), Z0 (kg/s), sample rate (Hz) and duration (s) of the grid's runs, each left out
    where it varies over the grid (a swept parameter, or one derived from it: the coordinate
    says it then). Compared at the grid's corners (:meth:`SweepGrid.corner_indices`)."""

    def summary(sim: Any) -> dict[str, float]:
        return {
            "string_f0_hz": sim.string.fundamental_hz,
            "string_z0_kg_s": sim.string.impedance_kg_s,
            "sample_rate_hz": sim.simulation.sample_rate_hz,
            "duration_s": sim.gesture.duration_s,
        }

    base = summary(grid.base)
    for index in grid.corner_indices():
        values = summary(grid.config_at(index))
        base = {k: v for k, v in base.items() if math.isclose(values[k], v)}
    return base


def grid_attrs(grid: SweepGrid) -> dict[str, Any]:
    """Dataset attributes of a grid store: the full resolved config, hash, versions, time."""
    from playmap import __version__

    sim = grid.base
    return {
        schema.STORE_KIND_ATTR: "grid",
        "config_sha256": grid.sha256(),
        "schema_version": schema.SCHEMA_VERSION,
        "playmap_version": __version__,
        "created": _utc_now(),
        "title": "playability map of a bowed string (playmap sweep)",
        "dims": json.dumps(list(grid.dims)),
        "config_toml": grid.to_sweep_config().to_toml(),
        "config_json": json.dumps(grid.to_dict(), sort_keys=True),
        "fixed_parameters": json.dumps(grid.fixed_parameters(), sort_keys=True),
        **_summary_attrs(grid),
        "friction_law": sim.friction.law,
        "effects_enabled": " ".join(sim.effects.enabled_names()),
        "cells_total": grid.size,
        "cells_done": 0,
        "cells_failed": 0,
        "complete": False,
        "failures": "{}",
    }


def grid_template(grid: SweepGrid) -> Any:
    """The store template of ``grid`` (an ``xarray.Dataset`` of fill values)."""
    return schema.template(grid.dims, grid.coords(), grid_attrs(grid))


def sweep_config(
    config: SweepConfig | SweepGrid,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: bool = False,
    cell_fn: CellFn | None = None,
    chunk_cells: int | None = None,
) -> SweepSummary:
    """Sweep an already loaded config (or grid) into the store ``out``."""
    from playmap.io.store import ChunkLayout, ResultStore, choose_chunks, writer_lock

    start = time.perf_counter()
    workers = checked_workers(workers)
    if isinstance(config, SweepGrid):
        grid = config
    else:
        grid = SweepGrid.from_sweep_config(config)
        chunk_cells = chunk_cells or sweep_options(config)["chunk_cells"]
    grid.check_corners()
    est_cell_s = grid.samples_per_cell() * ESTIMATED_S_PER_SAMPLE
    if chunk_cells is None:
        chunk_cells = int(min(MAX_CHUNK_CELLS, max(1, round(TARGET_CHUNK_S / est_cell_s))))
        chunk_cells = min(chunk_cells, max(MIN_CHUNK_CELLS, math.ceil(grid.size / MIN_CHUNKS)))
    chunks = choose_chunks(grid.shape, chunk_cells)
    early_client = _early_client(out, grid.sha256(), workers, scheduler, overwrite)

    def open_store() -> ResultStore:
        return ResultStore.open_or_create(
            out, grid_template(grid), chunks=chunks, overwrite=overwrite
        )[0]

    with writer_lock(out), early_client as early:
        # a new store: hand out its cells first, and write it while the workers compute
        # (a store to resume must be read first, for the cells it still lacks)
        fresh = overwrite or not Path(out).exists()
        return _drive(
            ChunkLayout(grid.shape, chunks) if fresh else open_store(),
            make_batches=lambda cells, sizer, threads: _batches(
                grid, cells, sizer, cell_fn or evaluate_cell, threads
            ),
            estimate_s_per_cell=est_cell_s,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            start=start,
            client=early,
            open_store=open_store if fresh else None,
        )


@contextlib.contextmanager
def _early_client(
    out: str | Path, sha: str, workers: int | None, scheduler: str | None, overwrite: bool
) -> Iterator[Any]:
    """A local cluster started before the store is written, or None (``_drive`` then opens
    its executor itself, if work is left).

    Building the template and writing the store (importing xarray and zarr) takes the driver
    about a second, as long as the workers take to start and load the kernels: started first
    (without waiting for its workers), the cluster is ready when the store is. Not started for
    the serial path, an existing cluster (connecting costs little), or a store at ``out``
    that will need no work: complete, or of another configuration (refused without
    ``overwrite``).
    """
    from playmap import executor
    from playmap.io.store import read_store_attrs

    existing = None if overwrite else read_store_attrs(Path(out))
    idle = existing is not None and (
        bool(existing.get("complete")) or existing.get("config_sha256") != sha
    )
    if workers == 0 or scheduler or idle:
        yield None
        return
    with executor.open_client(workers, wait=False) as client:
        yield client


def _drive(
    store: Any,
    *,
    make_batches: Callable[[np.ndarray, BatchSizer, int], Iterator[Any]],
    estimate_s_per_cell: float,
    workers: int | None,
    scheduler: str | None,
    progress: bool,
    start: float,
    run_fn: Callable[[Any], BatchResult] = run_batch,
    client: Any | None = None,
    open_store: Callable[[], Any] | None = None,
) -> SweepSummary:
    """Compute the pending chunks of ``store`` and write them as they complete.

    ``client``: an executor already started (:func:`_early_client`); without one, a client
    is opened here if any work is left (or none, for ``workers = 0``). ``open_store``: the
    store is not written yet; ``store`` is then its :class:`~playmap.io.store.ChunkLayout`
    (every cell pending), and ``open_store()`` creates it once the first tasks are out, so
    the workers compute while the driver writes the template.
    """
    from playmap import executor
    from playmap.warmup import IDLE_NOTICE

    regions = store.pending_regions()
    cells = (
        np.concatenate([store.region_cells(r) for r in regions])
        if regions
        else np.zeros(0, dtype=np.int64)
    )
    total = int(np.prod(store.shape))
    resumed = total - len(cells)
    if open_store is not None:
        store = None
    sizer = BatchSizer(estimate_s_per_cell=estimate_s_per_cell)
    tasks = 0
    if len(cells):
        buffers: dict[int, _ChunkBuffer] = {}
        bar = executor.ProgressBar(len(cells), enabled=progress, idle_notice=IDLE_NOTICE)
        use_dask = not (workers == 0 and not scheduler)
        ctx: Any = (
            executor.open_client(workers, scheduler)
            if client is None and use_dask
            else contextlib.nullcontext(client)  # the early client, or the serial path
        )
        try:
            with ctx as client:
                threads = executor.worker_threads(client)
                batches = make_batches(cells, sizer, threads)
                results = executor.map_unordered(run_fn, batches, client)
                try:
                    if store is None:
                        assert open_store is not None
                        store = open_store()
                    executor.wait_for_workers(client)
                    for result in results:
                        tasks += 1
                        sizer.observe(result)
                        _absorb(store, buffers, result)
                        bar.update(len(result.flats))
                except BaseException:
                    # interrupted or failed: the counts and the consolidated metadata that a
                    # notebook reads must say what is on disk (a resume rewrites them)
                    if store is not None:
                        with contextlib.suppress(Exception):
                            store.finalize()
                    raise
                finally:
                    results.close()  # type: ignore[attr-defined]
        finally:
            bar.close()
        if buffers:  # pragma: no cover - every chunk's cells were handed out
            raise RuntimeError(f"chunks {sorted(buffers)} were not completed")
    if store is None:
        assert open_store is not None
        store = open_store()
    attrs = store.finalize()
    return SweepSummary(
        path=store.path,
        cells_total=total,
        cells_computed=len(cells),
        cells_resumed=resumed,
        cells_failed=int(attrs.get("cells_failed", 0)),
        elapsed_s=time.perf_counter() - start,
        tasks=tasks,
        s_per_cell=sizer.s_per_cell,
        attrs=attrs,
    )


def _absorb(
    store: Any,
    buffers: dict[int, _ChunkBuffer],
    result: BatchResult,
) -> None:
    """Copy a batch's results into the chunk buffers; write every chunk that is complete."""
    regions, local = store.regions_of(result.flats)
    failed = np.fromiter(result.messages, dtype=np.int64, count=len(result.messages))
    failed_regions = store.regions_of(failed)[0].tolist()
    for region in np.unique(regions).tolist():
        rows = np.flatnonzero(regions == region)
        if region not in buffers:
            shape = store.region_shape(region)
            buffers[region] = _ChunkBuffer(
                values={
                    name: np.full(shape, schema.fill_value(name), dtype=schema.dtype_of(name))
                    for name in schema.STORE_VARIABLES
                },
                remaining=math.prod(shape),
            )
        buf = buffers[region]
        at = tuple(ax[rows] for ax in local)
        for name in schema.STORE_VARIABLES:
            buf.values[name][at] = result.values[name][rows]
        for flat, in_region in zip(failed.tolist(), failed_regions, strict=True):
            if in_region == region:  # failed cells only: a few, if any
                buf.messages[flat] = result.messages[flat]
        buf.remaining -= rows.size
        if buf.remaining == 0:
            store.write_region(region, buf.values, buf.messages)
            del buffers[region]


@dataclass
class _ChunkBuffer:
    """Results of one chunk collected until all its cells are in."""

    values: dict[str, np.ndarray]
    remaining: int
    messages: dict[int, str] = field(default_factory=dict)


def _utc_now() -> str:
    from playmap.io.store import utc_now

    return utc_now()


# --------------------------------------------------------------------------------------------
# Recorded-run sessions
# --------------------------------------------------------------------------------------------
#: Classifier cost assumed per recorded sample before any batch has been timed, s.
ESTIMATED_S_PER_RECORDED_SAMPLE = 5e-8

RunFn = Callable[[np.ndarray, float, float, float, Mapping[str, float]], Mapping[str, Any]]


def evaluate_recorded(
    samples_n: np.ndarray,
    sample_rate_hz: float,
    f0_hz: float,
    z0_kg_s: float,
    controls: Mapping[str, float],
) -> dict[str, Any]:
    """Classify one recorded bridge-force signal (newtons); values keyed like the store.

    ``controls`` holds the manifest's ``force_n``, ``beta``, ``bow_speed_m_s`` and
    ``accel_m_s2``; with ``z0_kg_s`` they give the slip-drop reference 2 Z0 v_b / beta.
    ``samples_simulated`` holds the signal's length in samples.
    """
    from playmap.classify.regimes import classify

    result = classify(
        samples_n,
        sample_rate_hz,
        f0_hz,
        bow_speed_m_s=controls["bow_speed_m_s"],
        beta=controls["beta"],
        z0_kg_s=z0_kg_s,
    )
    values = dict(result.as_dict())
    values["samples_simulated"] = int(np.asarray(samples_n).size)
    return values


@dataclass(frozen=True)
class RecordedBatch:
    """A task of recorded runs: the signals travel with it (workers need not see the disk)."""

    flats: np.ndarray
    signals: tuple[tuple[np.ndarray, float] | str, ...]  # (samples, rate) or an error text
    controls: tuple[Mapping[str, float], ...]
    f0_hz: float
    z0_kg_s: float
    run_fn: RunFn = evaluate_recorded


def run_recorded_batch(batch: RecordedBatch) -> BatchResult:
    """Classify every run of ``batch`` (runs on a worker); failures are recorded per run."""
    start = time.perf_counter()
    values = schema.empty_results(len(batch.flats))
    messages: dict[int, str] = {}
    for i, flat in enumerate(batch.flats.tolist()):
        signal = batch.signals[i]
        try:
            if isinstance(signal, str):
                raise RuntimeError(signal)
            samples, rate = signal
            result = batch.run_fn(samples, rate, batch.f0_hz, batch.z0_kg_s, batch.controls[i])
            for name in schema.VARIABLES:
                values[name][i] = result[name]
        except Exception as exc:
            for name in schema.VARIABLES:
                values[name][i] = schema.fill_value(name)
            values[schema.FAILURE][i] = schema.Failure.error
            messages[flat] = f"{type(exc).__name__}: {exc}"
        values[schema.DONE][i] = True
    return BatchResult(
        flats=batch.flats, values=values, messages=messages, elapsed_s=time.perf_counter() - start
    )


def _run_controls(run: Any) -> dict[str, float]:
    return {col: float(getattr(run, col)) for col in schema.MANIFEST_TO_STORE}


def _file_sha256(path: Any) -> str | None:
    import hashlib

    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except (OSError, TypeError):
        return None


def session_description(session: Any) -> dict[str, Any]:
    """What the hash of a session store covers: every run's manifest values (unknown columns
    too, as ``metadata``) and signal file content (sha256), the nominal f0 and Z0, and
    ``instrument.toml`` as parsed."""
    root = Path(getattr(session, "path", "."))
    runs = []
    for run in session.runs:
        entry: dict[str, Any] = {"run_id": str(run.run_id)}
        for col, value in _run_controls(run).items():
            entry[col] = value if math.isfinite(value) else None
        for extra in ("signal", "scale", "sample_rate_hz"):
            if hasattr(run, extra):
                value = getattr(run, extra)
                entry[extra] = (
                    value if not isinstance(value, float) or math.isfinite(value) else None
                )
        file = getattr(run, "file", None)
        if file is not None:
            try:
                entry["file"] = Path(file).relative_to(root).as_posix()
            except ValueError:
                entry["file"] = Path(file).name
            entry["file_sha256"] = _file_sha256(file)
        metadata = getattr(run, "metadata", None)
        if metadata:  # the manifest's unknown columns, kept as metadata
            entry["metadata"] = {str(k): str(v) for k, v in metadata.items()}
        runs.append(entry)
    description = {
        "f0_hz": float(session.f0_hz),
        "z0_kg_s": float(session.z0_kg_s),
        "runs": runs,
    }
    instrument = getattr(session, "instrument", None)
    if instrument:  # instrument.toml as parsed, unknown keys included
        description["instrument"] = _json_plain(instrument)
    return description


def _json_plain(value: Any) -> Any:
    """``value`` (parsed TOML) as plain JSON: non-finite floats None, dates and times text."""
    if isinstance(value, dict):
        return {str(k): _json_plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_plain(v) for v in value]
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, bool | int | str):
        return value
    return str(value)


def session_template(session: Any) -> Any:
    """The store template of a recorded-run session (dimension ``run``)."""
    from playmap import __version__
    from playmap.config import sha256_of

    description = session_description(session)
    controls = [_run_controls(r) for r in session.runs]
    coords: dict[str, Any] = {
        "run_id": ("run", np.array([str(r.run_id) for r in session.runs])),
    }
    for col, store_name in schema.MANIFEST_TO_STORE.items():
        coords[store_name] = ("run", np.array([c[col] for c in controls], dtype=np.float64))
    coord_attrs = {name: schema.coordinate_attrs(name) for name in schema.COORDINATES}
    coord_attrs["run_id"] = {"long_name": "name of the recorded run (runs.csv run_id)"}
    coord_attrs["accel"] = {
        **schema.coordinate_attrs("accel"),
        "comment": "NaN: the bow started at full speed (step start)",
    }
    attrs = {
        schema.STORE_KIND_ATTR: "session",
        "config_sha256": sha256_of(description),
        "schema_version": schema.SCHEMA_VERSION,
        "playmap_version": __version__,
        "created": _utc_now(),
        "title": "measured playability map of recorded runs (playmap sweep)",
        "session_path": str(getattr(session, "path", "")),
        "session_json": json.dumps(description, sort_keys=True),
        "string_f0_hz": float(session.f0_hz),
        "string_z0_kg_s": float(session.z0_kg_s),
        "cells_total": len(session.runs),
        "cells_done": 0,
        "cells_failed": 0,
        "complete": False,
        "failures": "{}",
    }
    # ``run`` has no index coordinate: run_id (text) names the runs
    n = len(session.runs)
    ds = schema.template(("run",), {"run": np.arange(n)}, attrs, coord_attrs=coord_attrs)
    ds = ds.drop_vars("run")
    for name, value in coords.items():
        ds = ds.assign_coords({name: value})
        ds[name].attrs.update(coord_attrs.get(name, {}))
    return ds


def _recorded_batches(
    session: Any,
    cells: np.ndarray,
    sizer: BatchSizer,
    threads: int,
    run_fn: RunFn,
) -> Iterator[RecordedBatch]:
    start, n = 0, len(cells)
    while start < n:
        size = sizer.size()
        if not sizer.timed:
            size = max(1, min(size, math.ceil(n / (2 * threads))))
        yield _recorded_batch(session, cells[start : start + size], run_fn)
        start += size


def _recorded_batch(session: Any, flats: np.ndarray, run_fn: RunFn) -> RecordedBatch:
    """The task of the runs ``flats`` of ``session``, their signals read here."""
    runs = session.runs
    signals: list[tuple[np.ndarray, float] | str] = []
    for flat in flats.tolist():
        try:
            samples, rate = runs[flat].load_signal()
            signals.append((np.asarray(samples, dtype=np.float64), float(rate)))
        except Exception as exc:  # recorded as the run's failure
            signals.append(f"cannot load the signal: {exc}")
    return RecordedBatch(
        flats=flats,
        signals=tuple(signals),
        controls=tuple(_run_controls(runs[f]) for f in flats.tolist()),
        f0_hz=float(session.f0_hz),
        z0_kg_s=float(session.z0_kg_s),
        run_fn=run_fn,
    )


def sweep_recorded(
    session: Any,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: bool = False,
    run_fn: RunFn | None = None,
    chunk_cells: int | None = None,
) -> SweepSummary:
    """Classify the runs of an already read session into the store ``out``.

    ``session`` needs ``.runs`` (each with ``run_id``, ``force_n``, ``beta``,
    ``bow_speed_m_s``, ``accel_m_s2`` (NaN for a step start) and ``load_signal() ->
    (samples_n, sample_rate_hz)``), ``.f0_hz`` and ``.z0_kg_s``. Signals are read by the
    driver as their batch is handed out and travel with the task.
    """
    from playmap.io.store import ChunkLayout, ResultStore, choose_chunks, writer_lock

    start = time.perf_counter()
    workers = checked_workers(workers)
    if not session.runs:
        raise InputError(str(getattr(session, "path", "session")), "has no runs")
    lengths = [int(getattr(r, "n_samples", 0) or 0) for r in session.runs]
    est = max(1, max(lengths) or 44100) * ESTIMATED_S_PER_RECORDED_SAMPLE
    if chunk_cells is None:
        chunk_cells = int(min(MAX_CHUNK_CELLS, max(1, round(TARGET_CHUNK_S / est))))
    chunks = choose_chunks((len(session.runs),), chunk_cells)
    fn = run_fn or evaluate_recorded

    def open_store() -> ResultStore:
        return ResultStore.open_or_create(
            out, session_template(session), chunks=chunks, overwrite=overwrite
        )[0]

    with writer_lock(out):
        # a new store is written once the executor is up (as for a grid): a cluster that
        # cannot be reached must leave no empty store behind
        fresh = overwrite or not Path(out).exists()
        return _drive(
            ChunkLayout((len(session.runs),), chunks) if fresh else open_store(),
            make_batches=lambda cells, sizer, threads: _recorded_batches(
                session, cells, sizer, threads, fn
            ),
            estimate_s_per_cell=est,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            start=start,
            run_fn=run_recorded_batch,
            open_store=open_store if fresh else None,
        )


def sweep_session(
    source: str | Path,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: bool = False,
    f0_hz: float | None = None,
    z0_kg_s: float | None = None,
) -> SweepSummary:
    """Read a recorded-run session folder and classify every run into a store (dim ``run``).

    The session is read and fully validated by :func:`playmap.io.session.read_session`
    before the store is touched; the layout is ``shared/spec/results.md`` "Recorded-run
    sweeps". ``f0_hz`` and ``z0_kg_s`` (Hz, kg/s), where given, win over ``instrument.toml``'s.
    """
    from playmap.io.session import read_session

    return sweep_recorded(
        read_session(source, f0_hz=f0_hz, z0_kg_s=z0_kg_s),
        out,
        workers=workers,
        scheduler=scheduler,
        overwrite=overwrite,
        progress=progress,
    )


def classify_session(
    source: str | Path | Any, *, f0_hz: float | None = None, z0_kg_s: float | None = None
) -> list[dict[str, Any]]:
    """Classify every run of a recorded-run session folder here, without Dask or a store.

    One dict per run, in manifest order: ``run_id``, ``file`` (the signal's path), the
    manifest's ``force_n``, ``beta``, ``bow_speed_m_s`` and ``accel_m_s2`` (NaN for a step
    start), then the values a session store holds (the store's task,
    :func:`run_recorded_batch`, so its dtypes too), with ``regime`` as its name, and
    ``error``: why a run could not be classified (its regime is then ``failed``), else ``""``.
    ``source``: a session folder, validated first as for :func:`sweep_session` (``f0_hz``
    and ``z0_kg_s``, Hz and kg/s, where given, win over ``instrument.toml``'s), or a session
    already read by :func:`~playmap.io.session.read_session`.
    """
    from playmap.io.session import Session, read_session

    if isinstance(source, Session):
        session = source
    else:
        session = read_session(source, f0_hz=f0_hz, z0_kg_s=z0_kg_s)
    if not session.runs:
        raise InputError(str(session.path), "has no runs")
    batch = _recorded_batch(session, np.arange(len(session.runs)), evaluate_recorded)
    result = run_recorded_batch(batch)  # a session store's task, so its values and failures
    rows = []
    for i, run in enumerate(session.runs):
        row: dict[str, Any] = {"run_id": run.run_id, "file": str(run.file), **batch.controls[i]}
        for name in schema.VARIABLES:
            row[name] = result.values[name][i].item()
        row["regime"] = schema.Regime(row["regime"]).name
        row["error"] = result.messages.get(i, "")
        rows.append(row)
    return rows


# ``playmap.sweep`` may be this module or the function (see :mod:`playmap._callable`)
from playmap._callable import make_callable  # noqa: E402

make_callable(__name__, "sweep")
