"""``playmap diagnose SESSION --report REPORT.json``: parse, import lazily, one library call."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from playmap.cli._common import (
    STATE,
    F0Option,
    SchedulerOption,
    Z0Option,
    handle_errors,
    progress_enabled,
)


def register(app: typer.Typer) -> None:
    """Add the ``diagnose`` command to ``app``."""
    app.command("diagnose")(diagnose_command)


@handle_errors
def diagnose_command(
    session: Annotated[
        Path,
        typer.Argument(
            help="Recorded-run session folder (runs.csv, signals, optional instrument.toml).",
            show_default=False,
        ),
    ],
    report: Annotated[
        Path,
        typer.Option(
            "--report",
            help="JSON report to write; a Markdown summary and before/after PNG figures are "
            "written next to it.",
            show_default=False,
        ),
    ],
    out_config: Annotated[
        Optional[Path],  # noqa: UP045 - typer reads the annotation at run time (py3.10)
        typer.Option(
            "--out-config",
            help="Write the improved model as a sweep config (TOML) for 'playmap sweep'.",
            show_default=False,
        ),
    ] = None,
    workers: Annotated[
        Optional[int],  # noqa: UP045
        typer.Option(
            "--workers",
            min=0,
            help="Worker processes for the simulations (default: the machine's cores); 0 or 1 "
            "computes in this process.",
            show_default=False,
        ),
    ] = None,
    scheduler: SchedulerOption = None,
    budget: Annotated[
        float,
        typer.Option(
            "--budget",
            min=0.05,
            help="Scale of the optimisers' iteration counts (1 = default; lower is faster and "
            "coarser).",
        ),
    ] = 1.0,
    folds: Annotated[
        int,
        typer.Option(
            "--folds",
            min=2,
            help="Cross-validation folds over the runs' gestures (each candidate is fitted "
            "on all folds but one and scored on that one); 5 fits on 80 % of the runs "
            "instead of 67 %, for about 1.6 x the search time.",
        ),
    ] = 3,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of folds, optimiser, perturbations, bootstrap.")
    ] = 0,
    model_rate_hz: Annotated[
        Optional[float],  # noqa: UP045
        typer.Option(
            "--model-rate-hz",
            min=1.0,
            help="Sample rate of the model's simulations, Hz (default: the recordings' rate "
            "doubled up to at least 80 kHz; every bow position needs a bow-bridge round trip "
            "of 4 samples).",
            show_default=False,
        ),
    ] = None,
    f0_hz: F0Option = None,
    z0_kg_s: Z0Option = None,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite",
            help="Replace an existing --report (and its summary and figures) or --out-config.",
        ),
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress output.")] = False,
) -> None:
    """Which missing physical effect explains a recorded session? Calibrate, search, report.

    Classifies the runs, re-simulates their gestures with the base model (calibrating its
    friction first), tries each candidate effect (torsion, thermal, contact_growth,
    bow_hair_compliance, bending_stiffness) scored on held-out runs, and names the one that
    explains the residual beyond noise, or none.
    """
    from playmap.diagnose import diagnose
    from playmap.plot.diagnosis import draw_diagnosis

    result = diagnose(
        session,
        report,
        out_config=out_config,
        workers=workers,
        scheduler=scheduler,
        progress=not (quiet or STATE["quiet"]),
        bars=progress_enabled(quiet),
        seed=seed,
        folds=folds,
        budget=budget,
        sample_rate_hz=model_rate_hz,
        f0_hz=f0_hz,
        z0_kg_s=z0_kg_s,
        overwrite=overwrite,
    )
    draw_diagnosis(result)
    typer.echo(
        f"best effect: {result.best_effect}; error {result.error_before:.4f} -> "
        f"{result.error_after:.4f}; report {report}"
    )
