"""End-to-end sweep speed, one JSON line per run.

``map`` (default; engine issue): a SIDE x SIDE Schelleng map of the cello D string
(``configs/schelleng-cello-d.toml``: force x beta, log axes, 0.5 s max per cell with early stop)
at 44.1 kHz through ``playmap sweep --workers 2``, against the C reference loop
(``benchmarks/reference_c``) brute-forcing the same cells for their full 0.5 s on one core.
The sweep's figure is the wall time of the whole command (cluster start, simulation,
classification, store writes). The C figure is the CPU time of the C calls only (inputs
prepared beforehand by ``physics.model.prepare``, whose own time is reported apart), which is
the most a compiled kernel on one core can do without early stopping. Target:
``sweep_vs_c < 1`` at SIDE = 200 (40,000 cells).

``scaling``: the same map at about 4000 cells (``--cells``; ``--native``: at the config's own
2 s and 88.2 kHz, where the fixed start-up of about 3 s weighs less), with ``--workers 1`` and
then 2;
target speed-up >= 1.8. ``--warm``: the same sweeps against a local cluster that is already up
(1, then 2 workers, warmed by one untimed sweep), as from a notebook that keeps its cluster:
the wall time of ``sweep_config`` in this process, best of ``--repeats``. This separates how
the work scales (task sizing, scheduling, the store's writes) from the fixed cost of starting
and stopping processes, which the plain figure includes. ``contended`` is true when other
processes kept more than a quarter of the cores busy in the second before either sweep
(``busy_cores_before_*``, from ``/proc/stat``); the speed-up is then not evidence.

``overhead``: the scheduling cost per task (docs/scaling.md). ``--tasks`` no-op tasks, each
a real :class:`playmap.sweep.Batch` of the 200 x 200 map (the grid plus ``--batch-cells``
cell numbers) that returns a result of the real size, go through
:func:`playmap.executor.map_unordered` on a LocalCluster of ``--workers`` single-threaded
processes, with 2 and with 32 tasks in flight per worker. Reported: ms of wall time per task
(pipelined), the driver process's CPU ms per task (client + the LocalCluster's scheduler,
which share that process) and the pickled size of a task.

    python benchmarks/sweep.py [map] [--side 200] [--workers 2] [--c-stride 1]
    python benchmarks/sweep.py scaling [--cells 4000] [--native] [--warm [--repeats 3]]
    python benchmarks/sweep.py overhead [--tasks 2000] [--batch-cells 300]
    python benchmarks/sweep.py startup [--workers 2]

``startup``: the fixed cost of a local cluster, stage by stage: importing distributed, starting
the cluster (until its workers are up), what each worker still has left before it can simulate
and classify a first run (importing playmap and loading the kernels from numba's cache, which
the ``playmap.warmup`` preload starts in a thread as the worker starts), and closing it.

``--c-stride K`` times the C loop on every K-th cell only and scales its time to all cells
(each cell costs the C loop nearly the same, being 22050 samples of the same loop). On a busy
machine run it a few times; wall times of the sweep count time spent waiting for a core.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent / "reference_c"))

from msw_ref import RefKernel, build, kernel_arguments

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "schelleng-cello-d.toml"
#: The issue's workload: 44.1 kHz, 0.5 s max per cell (the config's duration, early stop on).
COMMON = ("simulation.sample_rate_hz=44100", "gesture.duration_s=0.5")


def busy_cores(seconds: float = 1.0) -> float | None:
    """Cores kept busy by every process on the machine over the next ``seconds`` (from
    ``/proc/stat``; None where it cannot be read). Unlike the 1-minute load average it does
    not still count this benchmark's own previous sweep."""

    def sample() -> tuple[int, int]:
        with open("/proc/stat", encoding="ascii") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
        return sum(fields[:8]), idle

    try:
        total0, idle0 = sample()
        time.sleep(seconds)
        total1, idle1 = sample()
    except (OSError, ValueError, IndexError):
        return None
    span = total1 - total0
    if span <= 0:
        return None
    return (os.cpu_count() or 1) * (1.0 - (idle1 - idle0) / span)


def grid_overrides(force_num: int, beta_num: int, native: bool = False) -> list[str]:
    """``--set`` strings of a ``force_num`` x ``beta_num`` map of the config's axes (at the
    issue's 0.5 s and 44.1 kHz, or with ``native`` at the config's own duration and rate)."""
    common = [] if native else list(COMMON)
    return [*common, f"grid.force.num={force_num}", f"grid.beta.num={beta_num}"]


def playmap_cli() -> list[str]:
    """The command that runs ``playmap`` with this interpreter."""
    return [sys.executable, "-m", "playmap"]


def run_sweep_cli(overrides: list[str], workers: int, store: Path) -> dict[str, Any]:
    """Time ``playmap sweep CONFIG --out STORE --workers N --set ...`` end to end."""
    cmd = [
        *playmap_cli(),
        "sweep",
        str(CONFIG),
        "--out",
        str(store),
        "--workers",
        str(workers),
        "--overwrite",
        "--quiet",
    ]
    for item in overrides:
        cmd += ["--set", item]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"playmap sweep failed ({proc.returncode}): {proc.stderr.strip()}")
    return {"wall_s": wall, "line": proc.stdout.strip()}


def store_stats(store: Path) -> dict[str, Any]:
    """Samples simulated per cell and failures, read back from the store."""
    import xarray as xr

    with xr.open_zarr(store) as ds:
        samples = ds["samples_simulated"].values.astype(np.int64)
        failed = int(ds.attrs.get("cells_failed", 0))
    return {
        "mean_samples_simulated": float(samples.mean()),
        "early_stopped_fraction": float(np.mean(samples < samples.max())) if samples.size else 0,
        "cells_failed": failed,
    }


def c_brute_force(overrides: list[str], stride: int) -> dict[str, Any]:
    """CPU seconds of the C loop over the grid's cells, full duration, no early stop."""
    from playmap.config import load_sweep_config
    from playmap.grid import SweepGrid
    from playmap.physics.model import prepare

    library = build()
    if library is None:
        return {"c_available": False}
    kernel = RefKernel(library)
    grid = SweepGrid.from_sweep_config(
        load_sweep_config(CONFIG, [*overrides, "simulation.early_stop=false"])
    )
    flats = range(0, grid.size, stride)
    spent = 0.0
    prep = 0.0
    samples = 0
    unsupported = 0
    for flat in flats:
        t0 = time.thread_time()
        inputs = prepare(grid.cell(flat).config)
        prep += time.thread_time() - t0
        args, _ = kernel_arguments(inputs)
        ptrs = kernel.pointers(args)
        t0 = time.thread_time()
        status = kernel._fn(*ptrs)
        spent += time.thread_time() - t0
        unsupported += status == -2
        samples += int(inputs.bow_speed_m_s.shape[0])
    timed = len(flats)
    scale = grid.size / timed
    return {
        "c_available": True,
        "c_cells_timed": timed,
        "c_s": spent * scale,
        "c_ns_per_sample": spent / samples * 1e9,
        "c_prepare_s": prep * scale,
        "c_unsupported_cells": unsupported,
    }


def cmd_map(args: argparse.Namespace) -> dict[str, Any]:
    overrides = grid_overrides(args.side, args.side)
    result: dict[str, Any] = {
        "benchmark": "map",
        "cells": args.side * args.side,
        "workers": args.workers,
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "load_before": round(os.getloadavg()[0], 2),
    }
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        store = Path(tmp) / "map.zarr"
        swept = run_sweep_cli(overrides, args.workers, store)
        result["sweep_wall_s"] = round(swept["wall_s"], 2)
        result["sweep_summary"] = swept["line"]
        result.update(store_stats(store))
    c = c_brute_force(overrides, args.c_stride)
    result.update({k: (round(v, 3) if isinstance(v, float) else v) for k, v in c.items()})
    if c.get("c_available"):
        result["sweep_vs_c"] = round(result["sweep_wall_s"] / c["c_s"], 3)
        result["target_met"] = result["sweep_vs_c"] < 1.0
    return result


def warm_cluster_sweep_s(overrides: list[str], workers: int, repeats: int, tmp: Path) -> float:
    """Best wall time of ``sweep_config`` into a fresh store against a running local cluster
    of ``workers`` processes (started, and warmed by one untimed sweep, beforehand)."""
    from playmap import executor
    from playmap.config import load_sweep_config
    from playmap.sweep import sweep_config

    config = load_sweep_config(CONFIG, overrides)
    best = math.inf
    with executor.open_client(workers) as client:
        address = client.scheduler.address
        for rep in range(repeats + 1):
            start = time.perf_counter()
            sweep_config(config, tmp / f"warm-w{workers}-{rep}.zarr", scheduler=address)
            if rep:  # the first sweep imports and loads what the others find ready
                best = min(best, time.perf_counter() - start)
    return best


def cmd_scaling(args: argparse.Namespace) -> dict[str, Any]:
    force_num = max(1, round(math.sqrt(args.cells * 4 / 3)))
    beta_num = max(1, round(args.cells / force_num))
    overrides = grid_overrides(force_num, beta_num, native=args.native)
    result: dict[str, Any] = {
        "benchmark": "scaling",
        "cells": force_num * beta_num,
        "cell_settings": "config's own (2 s, 88.2 kHz)" if args.native else "0.5 s, 44.1 kHz",
        "cluster": f"up, best of {args.repeats}" if args.warm else "started by the CLI",
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
    }
    with tempfile.TemporaryDirectory(prefix="bench-scaling-") as tmp:
        for workers in (1, 2):
            load = os.getloadavg()[0]
            busy = busy_cores()
            if args.warm:
                wall = warm_cluster_sweep_s(overrides, workers, args.repeats, Path(tmp))
            else:
                wall = run_sweep_cli(overrides, workers, Path(tmp) / f"w{workers}.zarr")["wall_s"]
            result[f"wall_s_{workers}_workers"] = round(wall, 2)
            # other processes competing for the cores make the speed-up meaningless
            result[f"load_before_{workers}_workers"] = round(load, 2)
            result[f"busy_cores_before_{workers}_workers"] = (
                None if busy is None else round(busy, 2)
            )
    result["speedup"] = round(result["wall_s_1_workers"] / result["wall_s_2_workers"], 3)
    result["target_met"] = result["speedup"] >= 1.8
    # contended: another process kept a quarter of the machine busy just before a run (the
    # load average would still count the 1-worker sweep when the 2-worker one starts)
    busy = [result[f"busy_cores_before_{w}_workers"] for w in (1, 2)]
    if None in busy:
        busy = [result[f"load_before_{w}_workers"] for w in (1, 2)]
    result["contended"] = max(busy) > 0.25 * (os.cpu_count() or 1)
    return result


def noop_batch(batch: Any) -> Any:
    """A task that does no work and returns a result of a real batch's size."""
    from playmap import schema
    from playmap.sweep import BatchResult

    values = schema.empty_results(len(batch.flats))
    return BatchResult(flats=batch.flats, values=values, messages={}, elapsed_s=0.0)


def cmd_overhead(args: argparse.Namespace) -> dict[str, Any]:
    import pickle

    from playmap import executor
    from playmap.config import load_sweep_config
    from playmap.grid import SweepGrid
    from playmap.sweep import Batch

    grid = SweepGrid.from_sweep_config(load_sweep_config(CONFIG, grid_overrides(200, 200)))
    flats = np.arange(args.batch_cells, dtype=np.int64)
    result: dict[str, Any] = {
        "benchmark": "overhead",
        "workers": args.workers,
        "tasks": args.tasks,
        "batch_cells": args.batch_cells,
        "task_pickle_bytes": len(pickle.dumps(Batch(grid, flats))),
        "result_pickle_bytes": len(pickle.dumps(noop_batch(Batch(grid, flats)))),
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
    }
    with executor.open_client(args.workers) as client:
        # warm up: workers import playmap and unpickle a first task
        list(executor.map_unordered(noop_batch, [Batch(grid, flats)] * 4, client))
        for depth in (2, 32):
            batches = (Batch(grid, flats + i) for i in range(args.tasks))
            cpu0 = time.process_time()
            wall0 = time.perf_counter()
            n = sum(
                1
                for _ in executor.map_unordered(
                    noop_batch, batches, client, in_flight_per_thread=depth
                )
            )
            wall = time.perf_counter() - wall0
            cpu = time.process_time() - cpu0
            result[f"wall_ms_per_task_inflight{depth}"] = round(wall / n * 1e3, 3)
            result[f"driver_cpu_ms_per_task_inflight{depth}"] = round(cpu / n * 1e3, 3)
            result[f"tasks_per_s_inflight{depth}"] = round(n / wall, 1)
    return result


#: The start-up probe, run as its own main module: worker processes re-import the parent's main
#: module when they spawn, so probing from this file would time its imports as well.
STARTUP_PROBE = """
import json, sys, time


def warm_worker():
    # what a worker still has to do before its first cell, once registered: the warm-up
    # preload has been running in a thread since it started
    t0 = time.perf_counter()
    from playmap.warmup import warm

    warm()
    return time.perf_counter() - t0


if __name__ == "__main__":
    t0 = time.perf_counter()
    import distributed  # what open_client imports

    from playmap import executor

    t1 = time.perf_counter()
    with executor.open_client(int(sys.argv[1])) as client:
        t2 = time.perf_counter()
        workers = list(client.scheduler_info()["workers"])
        warm = client.gather([client.submit(warm_worker, pure=False, workers=[w]) for w in workers])
        t3 = time.perf_counter()
    t4 = time.perf_counter()
    print(json.dumps({
        "import_dask_s": round(t1 - t0, 3),
        "cluster_start_s": round(t2 - t1, 3),
        "workers_warm_s": round(t3 - t2, 3),
        "worker_first_cell_left_s": [round(w, 3) for w in warm],
        "cluster_close_s": round(t4 - t3, 3),
        "total_s": round(t4 - t0, 3),
    }))
"""


def cmd_startup(args: argparse.Namespace) -> dict[str, Any]:
    """The fixed cost of a local cluster, stage by stage (wall time of a minimal driver)."""
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / "startup_probe.py"
        probe.write_text(STARTUP_PROBE)
        done = subprocess.run(
            [sys.executable, str(probe), str(args.workers)],
            capture_output=True,
            text=True,
            check=True,
        )
    stages = json.loads(done.stdout.strip().splitlines()[-1])
    return {
        "benchmark": "startup",
        "workers": args.workers,
        **stages,
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "benchmark",
        nargs="?",
        default="map",
        choices=["map", "scaling", "overhead", "startup"],
    )
    parser.add_argument("--side", type=int, default=200, help="map: cells per axis")
    parser.add_argument("--workers", type=int, default=2, help="map: local workers")
    parser.add_argument("--c-stride", type=int, default=1, help="map: time every K-th cell")
    parser.add_argument("--cells", type=int, default=4000, help="scaling: cells")
    parser.add_argument(
        "--native",
        action="store_true",
        help="scaling: the config's own duration and sample rate, not 0.5 s at 44.1 kHz",
    )
    parser.add_argument(
        "--warm", action="store_true", help="scaling: against a cluster that is already up"
    )
    parser.add_argument("--repeats", type=int, default=3, help="scaling --warm: timed sweeps")
    parser.add_argument("--tasks", type=int, default=2000, help="overhead: no-op tasks")
    parser.add_argument("--batch-cells", type=int, default=300, help="overhead: cells a task")
    args = parser.parse_args()
    commands = {
        "map": cmd_map,
        "scaling": cmd_scaling,
        "overhead": cmd_overhead,
        "startup": cmd_startup,
    }
    result = commands[args.benchmark](args)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
