"""Run a sweep on a batch-scheduler cluster through dask-jobqueue.

On a Slurm (or PBS) machine the cluster is a ``dask_jobqueue.SLURMCluster`` whose workers are
batch jobs; here a ``distributed.LocalCluster`` stands in for it (``kind="local"``, the
default), so the script runs anywhere and the test suite runs it. Either way the sweep only
needs the scheduler's address: through the library (``sweep(..., scheduler=address)``) or
through the command line (``playmap sweep ... --scheduler ADDRESS``). The driver (this process)
writes the store, so the workers need playmap installed but not this machine's disk.

Usage::

    python pipelines/jobqueue_example.py CONFIG [STORE [local|slurm|pbs [api|cli]]]

See ``docs/cluster.md`` for the Slurm/PBS settings.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

#: A tiny grid, so the example finishes in seconds wherever it runs.
TINY = ("grid.force.num=2", "grid.beta.values=[0.07, 0.1]", "gesture.duration_s=0.1")


def make_cluster(kind: str = "local", *, workers: int = 2) -> Any:
    """A cluster with ``workers`` single-threaded worker processes.

    ``kind``: ``local`` (a LocalCluster, for trying this out), ``slurm`` or ``pbs`` (batch jobs
    through dask-jobqueue: one job per worker, one core each; adjust queue/account/walltime to
    the site).
    """
    if kind == "local":
        from distributed import LocalCluster

        return LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
    if kind in ("slurm", "pbs"):
        import dask_jobqueue  # not a playmap dependency: install it on the cluster

        cls = dask_jobqueue.SLURMCluster if kind == "slurm" else dask_jobqueue.PBSCluster
        cluster = cls(
            cores=1,  # one worker process with one thread per job: the kernels are CPU bound
            processes=1,
            memory="2GB",
            walltime="02:00:00",
            job_script_prologue=["source .venv/bin/activate"],
        )
        cluster.scale(jobs=workers)
        return cluster
    raise ValueError(f"unknown cluster kind {kind!r}; use local, slurm or pbs")


def main(
    config_path: str | Path,
    out: str | Path = "results/jobqueue-example.zarr",
    *,
    kind: str = "local",
    via: str = "api",
    overrides: tuple[str, ...] = TINY,
) -> Path:
    """Start a cluster, run the (pruned) sweep of ``config_path`` on it, return the store.

    ``via="api"`` calls :func:`playmap.sweep.sweep` with the scheduler's address;
    ``via="cli"`` runs ``playmap sweep ... --scheduler ADDRESS`` in a subprocess.
    """
    from playmap.sweep import sweep

    out = Path(out)
    with make_cluster(kind) as cluster:
        address = cluster.scheduler_address
        if via == "api":
            return sweep(config_path, out, overrides=overrides, scheduler=address)
        if via != "cli":
            raise ValueError(f"unknown via {via!r}; use api or cli")
        sets = [arg for item in overrides for arg in ("--set", item)]
        cmd = [sys.executable, "-m", "playmap", "sweep", str(config_path), "--out", str(out)]
        subprocess.run([*cmd, *sets, "--scheduler", address, "--quiet"], check=True)
        return out


def parse_args(argv: list[str] | None = None) -> Any:
    """The command line of the usage above (argparse: ``--help`` and bad choices exit before
    any cluster starts)."""
    import argparse

    parser = argparse.ArgumentParser(
        description="Run a pruned sweep on a (dask-jobqueue or local) cluster."
    )
    parser.add_argument("config", help="sweep config (.toml)")
    parser.add_argument("store", nargs="?", default="results/jobqueue-example.zarr")
    parser.add_argument("kind", nargs="?", default="local", choices=("local", "slurm", "pbs"))
    parser.add_argument("via", nargs="?", default="api", choices=("api", "cli"))
    return parser.parse_args(argv)


if __name__ == "__main__":
    args = parse_args()
    print(main(args.config, args.store, kind=args.kind, via=args.via))
