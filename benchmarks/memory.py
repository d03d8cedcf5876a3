"""Driver memory of a big sweep: peak RSS of the ``playmap sweep`` process, one JSON line.

Engine issue: the driver (the process running ``playmap sweep``: grid, store template, batch
bookkeeping, chunk buffers, the LocalCluster's scheduler) stays under 1 GiB on a 1000 x 1000
sweep. The cells are pruned to a short duration (``--duration``, default 16 ms at 44.1 kHz), so
the run measures the driver's bookkeeping for a million cells, not the physics; the grid is
the Schelleng config's force x beta axes at ``--side`` x ``--side``, on the violin E string
(beta from 0.06): a gesture must span 10 periods of f0 (the classifier's steady window), 15 ms
of the violin E against 68 ms of the cello D. Until December 21 the cells were the cello D's
at 5 ms, under a period, which the config now refuses.

The sweep runs through the command line in a child process, with a hook that reports the
process's own peak RSS (``getrusage(RUSAGE_SELF).ru_maxrss``: the driver only, not its worker
processes) when it exits. While it runs, its RSS and its workers' total RSS are sampled from
``/proc`` (Linux) every ``--interval`` seconds; ``--progress`` prints each sample to stderr.

    python benchmarks/memory.py [--side 1000] [--workers 2] [--duration 0.016] [--progress]

The wall time is the per-cell cost of config building and classification, not the kernel's:
a million pruned cells took about 50 minutes on 2 cores early in December 2026 (3.5 ms a cell,
on a loaded box) and 116 s on December 15, after the cell's config build, the classifier and
the driver's bookkeeping were sped up.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "schelleng-cello-d.toml"
LIMIT_MIB = 1024.0
MARK = "PLAYMAP_DRIVER_MAXRSS_KIB="

#: Runs the CLI in this child process and reports its own peak RSS on exit.
HOOK = f"""
import atexit, resource, sys
atexit.register(lambda: print("{MARK}%d" % resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                              file=sys.stderr, flush=True))
from playmap.cli import app
sys.argv = ["playmap", *sys.argv[1:]]
app()
"""


def rss_kib(pid: int) -> int:
    """Resident set size of ``pid`` in KiB (0 if it is gone or /proc is missing)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return 0


def descendants(pid: int) -> list[int]:
    """Every descendant process of ``pid`` (through /proc/*/task/*/children)."""
    out: list[int] = []
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except (OSError, ValueError):
                continue
            out.extend(kids)
            todo.extend(kids)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--side", type=int, default=1000, help="cells per axis")
    parser.add_argument("--workers", type=int, default=2, help="local workers")
    parser.add_argument(
        "--duration", type=float, default=0.016, help="s per cell (pruned; at least 0.0152)"
    )
    parser.add_argument("--interval", type=float, default=0.5, help="s between RSS samples")
    parser.add_argument("--progress", action="store_true", help="print samples to stderr")
    args = parser.parse_args()

    result: dict[str, Any] = {
        "benchmark": "driver_memory",
        "cells": args.side * args.side,
        "workers": args.workers,
        "duration_s": args.duration,
        "machine": platform.processor() or platform.machine(),
        "limit_mib": LIMIT_MIB,
    }
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as tmp:
        store = Path(tmp) / "big.zarr"
        cmd = [
            sys.executable,
            "-c",
            HOOK,
            "sweep",
            str(CONFIG),
            "--out",
            str(store),
            "--workers",
            str(args.workers),
            "--overwrite",
            "--quiet",
        ]
        for item in (
            "simulation.sample_rate_hz=44100",
            'string.preset="violin_e"',
            "grid.beta.start=0.06",  # beta fs / f0 >= 4 samples at 44.1 kHz
            f"gesture.duration_s={args.duration}",
            f"grid.force.num={args.side}",
            f"grid.beta.num={args.side}",
        ):
            cmd += ["--set", item]
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        driver_max = 0
        workers_max = 0
        while proc.poll() is None:
            driver = rss_kib(proc.pid)
            workers = sum(rss_kib(p) for p in descendants(proc.pid))
            driver_max = max(driver_max, driver)
            workers_max = max(workers_max, workers)
            if args.progress:
                print(
                    json.dumps(
                        {
                            "t_s": round(time.perf_counter() - start, 1),
                            "driver_rss_mib": round(driver / 1024, 1),
                            "workers_rss_mib": round(workers / 1024, 1),
                        }
                    ),
                    file=sys.stderr,
                    flush=True,
                )
            time.sleep(args.interval)
        stdout, stderr = proc.communicate()
        wall = time.perf_counter() - start
    peak = [int(line[len(MARK) :]) for line in stderr.splitlines() if line.startswith(MARK)]
    if proc.returncode != 0:
        rest = "\n".join(line for line in stderr.splitlines() if not line.startswith(MARK))
        raise SystemExit(f"playmap sweep failed ({proc.returncode}): {rest.strip()}")
    driver_peak = peak[0] if peak else driver_max
    result.update(
        {
            "wall_s": round(wall, 1),
            "sweep_summary": stdout.strip(),
            "driver_peak_rss_mib": round(driver_peak / 1024, 1),
            "driver_sampled_max_rss_mib": round(driver_max / 1024, 1),
            "workers_sampled_max_rss_mib": round(workers_max / 1024, 1),
            "target_met": driver_peak / 1024 < LIMIT_MIB,
        }
    )
    print(json.dumps(result))


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
