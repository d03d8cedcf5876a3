"""``playmap plot``: the diagram that fits a result store's dimensions."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from playmap.cli._common import handle_errors


def register(app: typer.Typer) -> None:
    """Add the ``plot`` command to ``app``."""
    app.command("plot")(plot_command)


@handle_errors
def plot_command(
    store: Annotated[Path, typer.Argument(help="Result store (zarr) from 'playmap sweep'.")],
    out: Annotated[
        Path, typer.Option("--out", help="Figure file; format from the suffix: .png, .pdf, .svg.")
    ],
    compare: Annotated[
        Path | None,
        typer.Option(
            "--compare", help="Second store: both maps side by side, and where they disagree."
        ),
    ] = None,
    dpi: Annotated[
        float,
        typer.Option("--dpi", help="Resolution of a .png figure, dots per inch (10-2400)."),
    ] = 150.0,
) -> None:
    """Draw a Schelleng (force, beta), Guettler (force, accel), force-speed or run-scatter map."""
    from playmap.plot import plot_path

    written = plot_path(store, out, compare=compare, dpi=dpi)
    typer.echo(f"wrote {written}")
