"""``playmap simulate``: one run to a file, and its classification printed."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from playmap.cli._common import handle_errors, progress_enabled


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate_command)


@handle_errors
def simulate_command(
    out: Path = typer.Option(..., "--out", help="Output file: .zarr, .nc (netCDF) or .wav."),
    config: Path | None = typer.Option(None, "--config", "-c", help="Config TOML file."),
    set_: list[str] = typer.Option([], "--set", help="Override a config value: KEY=VALUE."),
    force_n: float | None = typer.Option(None, "--force-n", help="Bow normal force, N."),
    beta: float | None = typer.Option(None, "--beta", help="Bow position / length, 0..0.5."),
    bow_speed_m_s: float | None = typer.Option(None, "--bow-speed-m-s", help="Bow speed, m/s."),
    accel_m_s2: float | None = typer.Option(
        None, "--accel-m-s2", help="Bow acceleration from rest, m/s^2 (default: step start)."
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="Replace an existing --out file (or a .zarr it wrote)."
    ),
) -> None:
    """Simulate one bowing gesture, write its waveforms, print its classification."""
    from playmap.classify.regimes import classify_run
    from playmap.config import load_config
    from playmap.errors import InputError
    from playmap.executor import ProgressBar
    from playmap.io.export import check_output_path, write_run
    from playmap.physics.model import gesture_samples
    from playmap.simulate import simulate
    from playmap.warmup import IDLE_NOTICE

    overrides = list(set_)
    options: dict[str, tuple[str, str]] = {}  # the --set made of an option -> key, option
    for key, option, value in (
        ("gesture.force_n", "--force-n", force_n),
        ("gesture.beta", "--beta", beta),
        ("gesture.bow_speed_m_s", "--bow-speed-m-s", bow_speed_m_s),
        ("gesture.accel_m_s2", "--accel-m-s2", accel_m_s2),
    ):
        if value is not None:
            overrides.append(f"{key}={value!r}")
            options[f"--set {overrides[-1]}"] = key, f"{option} {value:g}"
    try:
        cfg = load_config(config, overrides)
    except InputError as exc:
        if exc.source not in options:
            raise
        key, option = options[exc.source]  # name the option the user gave, not a --set
        raise InputError(key, exc.rule, option) from None
    _note_what_is_ignored(config, list(set_), options)
    check_output_path(out, overwrite=overwrite)
    # a bar of one run: the first run on a machine compiles the kernels for a minute or more,
    # which the bar's notice says rather than leaving the terminal silent
    bar = ProgressBar(
        1, enabled=progress_enabled(False), label="simulate", unit="runs", idle_notice=IDLE_NOTICE
    )
    try:
        run = simulate(cfg)
        result = classify_run(run)
        bar.update(1)
    finally:
        bar.close()  # a run refused or failed leaves no notice pending
    info = result.as_dict()
    write_run(run, out, info, overwrite=overwrite)
    pre = result.pre_helmholtz_periods
    pre_text = (
        "never" if math.isnan(pre) else f"{pre:.1f} periods ({result.pre_helmholtz_s * 1e3:.1f} ms)"
    )
    if run.n_samples < gesture_samples(
        cfg
    ):  # the waveform written is shorter than the gesture asked for
        typer.echo(
            f"playmap: the run stopped early at {run.n_samples / run.sample_rate_hz:.4g} s of "
            f"{cfg.gesture.duration_s:g} s, its regime settled; --set "
            "simulation.early_stop=false simulates the whole gesture",
            err=True,
        )
    typer.echo(
        f"regime: {result.regime.name}; slips per period: {result.slips_per_period:.2f}; "
        f"pre-Helmholtz: {pre_text}; wrote {out}"
    )


def _note_what_is_ignored(
    config: Path | None, sets: list[str], options: dict[str, tuple[str, str]]
) -> None:
    """A note on stderr for what a single run does not use: a sweep config's ``[grid]`` and
    ``[sweep]`` tables (or their ``--set``), and a ``--set gesture.X`` that a gesture option
    (``--force-n``...) replaces."""
    import warnings

    from playmap.config import SWEEP_TABLES, read_toml
    from playmap.errors import PlaymapNote

    keys = [item.split("=", 1)[0].strip() for item in sets]
    tables = {k for k in read_toml(config) if k in SWEEP_TABLES} if config is not None else set()
    tables |= {k.split(".", 1)[0] for k in keys if k.split(".", 1)[0] in SWEEP_TABLES}
    if tables:
        names = " and ".join(f"[{t}]" for t in sorted(tables))
        warnings.warn(
            PlaymapNote(
                f"simulate runs one gesture: {names} ignored; it is the config's gesture "
                "values, or --force-n, --beta, --bow-speed-m-s and --accel-m-s2"
            ),
            stacklevel=2,
        )
    for key, option in options.values():
        if key in keys:
            warnings.warn(
                PlaymapNote(f"{option} wins over --set {key}"),
                stacklevel=2,
            )
