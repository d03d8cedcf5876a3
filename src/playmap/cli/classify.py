"""``playmap classify SESSION``: each recorded run's regime, as a table (and a CSV file)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from playmap.cli._common import F0Option, Z0Option, handle_errors

#: The table's columns: (row key, heading, format).
COLUMNS = (
    ("run_id", "run_id", "{}"),
    ("regime", "regime", "{}"),
    ("slips_per_period", "slips/period", "{:.2f}"),
    ("pre_helmholtz_periods", "pre-Helmholtz periods", "{:.2f}"),
    ("first_slip_s", "first slip s", "{:.4f}"),
    ("f0_estimated", "f0 estimated Hz", "{:.2f}"),
)


def register(app: typer.Typer) -> None:
    """Add the ``classify`` command to ``app``."""
    app.command("classify")(classify_command)


@handle_errors
def classify_command(
    session: Annotated[
        Path, typer.Argument(help="Recorded-run session folder (runs.csv, signals).")
    ],
    out: Annotated[
        Optional[Path],  # noqa: UP045 - typer reads the annotation at run time (py3.10)
        typer.Option(
            "--out",
            help="Also write every run's values to this CSV file (units in the column names "
            "where they have one: pre_helmholtz_s, first_slip_s; f0_estimated is in Hz).",
            show_default=False,
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace an existing --out file.")
    ] = False,
    f0_hz: F0Option = None,
    z0_kg_s: Z0Option = None,
) -> None:
    """Classify every run of a recorded session and print a table, without a store.

    The same classifier as `playmap sweep SESSION --out STORE`, which writes a zarr store
    (for plots and notebooks) and farms large sessions out with Dask.
    """
    from playmap.errors import InputError
    from playmap.io.session import read_session
    from playmap.sweep import classify_session

    if out is not None:
        if out.is_dir():
            raise InputError(f"{out} (--out)", "is a folder; give a file name (.csv)")
        if out.exists() and not overwrite:
            raise InputError(f"{out} (--out)", "exists; give --overwrite to replace it")
    recorded = read_session(session, f0_hz=f0_hz, z0_kg_s=z0_kg_s)
    if out is not None and out.resolve() in {p.resolve() for p in recorded.files()}:
        raise InputError(f"{out} (--out)", "is one of the session's files; write elsewhere")
    rows = classify_session(recorded)
    if out is not None:
        _write_csv(out, rows)
    typer.echo(format_table(rows))
    failed = [row for row in rows if row["error"]]
    if failed:
        typer.echo(
            f"playmap: {len(failed)} of {len(rows)} runs could not be classified; first: "
            f"{failed[0]['run_id']}: {failed[0]['error']}",
            err=True,
        )


def format_table(rows: list[dict[str, Any]]) -> str:
    """The rows as an aligned text table (NaN printed as ``-``)."""

    def cell(value: Any, fmt: str) -> str:
        if isinstance(value, float) and math.isnan(value):
            return "-"
        return fmt.format(value)

    table = [[heading for _, heading, _ in COLUMNS]]
    table += [[cell(row[key], fmt) for key, _, fmt in COLUMNS] for row in rows]
    widths = [max(len(line[i]) for line in table) for i in range(len(COLUMNS))]
    return "\n".join(
        "  ".join(
            text.ljust(w) if i < 2 else text.rjust(w)
            for i, (text, w) in enumerate(zip(line, widths, strict=True))
        )
        for line in table
    )


def _write_csv(out: Path, rows: list[dict[str, Any]]) -> None:
    import csv

    from playmap.io.atomic import replacing

    with replacing(out) as partial, open(partial, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
