"""``playmap sweep SOURCE --out STORE``: parse, import lazily, one library call, one line out."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from playmap.cli._common import (
    F0Option,
    SchedulerOption,
    Z0Option,
    handle_errors,
    progress_enabled,
)


def register(app: typer.Typer) -> None:
    """Add the ``sweep`` command to ``app``."""
    app.command("sweep")(sweep_command)


@handle_errors
def sweep_command(
    source: Annotated[
        Path,
        typer.Argument(
            help="Sweep config (.toml, see configs/) or a recorded-run session folder.",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out", help="Zarr store to write or resume (a directory).", show_default=False
        ),
    ],
    set_: Annotated[
        Optional[list[str]],  # noqa: UP045 - typer reads the annotation at run time (py3.10)
        typer.Option(
            "--set",
            help="Override a config value by dotted TOML path, KEY=VALUE (repeatable), e.g. "
            "--set gesture.bow_speed_m_s=0.2 or --set grid.force.num=5.",
            show_default=False,
        ),
    ] = None,
    workers: Annotated[
        Optional[int],  # noqa: UP045
        typer.Option(
            "--workers",
            min=0,
            help="Worker processes of the local Dask cluster (default: the machine's cores); "
            "0 computes in this process without Dask.",
            show_default=False,
        ),
    ] = None,
    scheduler: SchedulerOption = None,
    overwrite: Annotated[
        bool,
        typer.Option("--overwrite", help="Replace STORE even if it holds another configuration."),
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    strict: Annotated[
        bool,
        typer.Option(
            "--strict",
            help="Exit with code 1 when any cell failed (failed cells are recorded in the store "
            "either way).",
        ),
    ] = False,
    f0_hz: F0Option = None,
    z0_kg_s: Z0Option = None,
) -> None:
    """Sweep a grid of bow gestures (or classify a session) into a zarr store.

    Re-running resumes an interrupted sweep; a STORE of another config needs --overwrite.
    """
    from playmap.sweep import run_sweep

    summary = run_sweep(
        source,
        out,
        overrides=tuple(set_ or ()),
        workers=workers,
        scheduler=scheduler,
        overwrite=overwrite,
        progress=progress_enabled(quiet),
        f0_hz=f0_hz,
        z0_kg_s=z0_kg_s,
    )
    typer.echo(summary.line())
    if summary.cells_failed:
        first = next(iter(summary.failures().values()), "no message recorded")
        typer.echo(
            f"playmap: {summary.cells_failed} of {summary.cells_total} cells failed "
            f"(recorded in the store); first failure: {first}",
            err=True,
        )
        if strict:
            raise typer.Exit(1)
