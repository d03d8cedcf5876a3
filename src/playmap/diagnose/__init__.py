"""Closing the loop: which missing physical effect explains a recorded session?

:func:`diagnose` reads and validates a recorded-run session (refusing a bad one before any
simulation), classifies every run, re-simulates the same gestures with the base model,
calibrates the base model's uncertain friction parameters, measures the residual with robust
features (:mod:`.residual`), tries every candidate effect with its parameters fitted together
with the base ones and scored on held-out runs (:mod:`.search`), decides against the spread
expected from noise and sensitive dependence, and writes the report (:mod:`.report`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from playmap.config import MAX_SAMPLE_RATE_HZ, MIN_BRIDGE_DELAY_SAMPLES
from playmap.diagnose.calibrate import (
    Calibration,
    Evaluator,
    GestureSpec,
    base_space,
    calibrate_base,
    simulate_waveform,
    string_fits,
    through_sensor,
)
from playmap.diagnose.report import (
    METRIC,
    Report,
    RunRecord,
    Trace,
    check_output_paths,
    count_of,
    refuse_existing_outputs,
    write_report,
)
from playmap.diagnose.residual import (
    COMPONENTS,
    FeatureConfig,
    ResidualConfig,
    component_means,
    extract_features,
    sensor_shape_distances,
    take_floor,
)
from playmap.diagnose.search import (
    CANDIDATES,
    decide,
    estimate_noise,
    make_folds,
    refine_calibration,
    run_search,
)
from playmap.errors import InputError
from playmap.io import atomic
from playmap.io.session import INSTRUMENT, MANIFEST
from playmap.sweep import checked_workers

__all__ = ["Report", "diagnose", "improved_sweep_toml"]

#: A component counts as removed when the chosen effect lowers it by this share or more.
REMOVED_SHARE = 0.3
#: A component counts as made worse when the chosen effect raises its mean (0..1) by this
#: much or more: 0.1, e.g. the regime disagreeing on 2 more runs of 16.
WORSENED_BY = 0.1
#: ... or, for the regime (a per-run 0 or 1), when it disagrees on this many more runs: at
#: 32 runs 3 more disagreeing runs raise the mean by 0.094 only.
WORSENED_REGIME_RUNS = 2


def worsened_components(
    mean_before: dict[str, float], mean_after: dict[str, float], n_runs: int
) -> list[dict[str, Any]]:
    """The components the chosen effect made worse, whatever their weight (regime and
    pre-Helmholtz agreement weigh nothing in the combined error, but a user must hear of
    them): a mean raised by :data:`WORSENED_BY`, or the regime disagreeing on
    :data:`WORSENED_REGIME_RUNS` more runs."""
    out = []
    for c in COMPONENTS:
        bar = WORSENED_BY
        if c == "regime" and n_runs > 0:
            # less a hair, so that exactly 2 more runs of n count despite the means' rounding
            bar = min(bar, WORSENED_REGIME_RUNS / n_runs - 1e-9)
        if mean_after[c] - mean_before[c] >= bar:
            out.append({"component": c, "before": mean_before[c], "after": mean_after[c]})
    return out


#: Stage 1 of the calibration: points of the mu_s grid.
CALIBRATION_GRID_POINTS = 9
#: Re-simulations of the calibrated model with tiny perturbations (the noise spread).
NOISE_PERTURBATIONS = 4


@contextlib.contextmanager
def _client(workers: int | None, n_tasks: int, scheduler: str | None = None) -> Iterator[Any]:
    """A Dask client of ``scheduler`` if given, else of a local cluster for ``workers`` > 1
    (default: the machine's cores), else None (serial)."""
    from playmap.executor import default_workers, open_client

    if scheduler:
        with open_client(scheduler=scheduler) as client:
            yield client
        return
    n = default_workers() if workers is None else int(workers)
    if n <= 1 or n_tasks < 2:
        yield None
        return
    with open_client(n) as client:
        yield client


@contextlib.contextmanager
def _stage_bar(
    enabled: bool,
    label: str,
    total: int,
    unit: str,
    evaluator: Evaluator | None = None,
    *,
    idle_notice: bool = True,
) -> Iterator[Any]:
    """A progress bar for one stage; with ``evaluator``, it counts the run simulations.

    ``total`` may be an upper bound (optimisers stop early): the bar completes when the stage
    ends. ``idle_notice``: say that the kernels may be compiling if nothing is done after
    a while (off for a stage whose items take longer than that when warm).
    """
    from playmap.executor import ProgressBar
    from playmap.warmup import IDLE_NOTICE

    bar = ProgressBar(
        total,
        enabled=enabled,
        label=f"diagnose {label}",
        unit=unit,
        idle_notice=IDLE_NOTICE if idle_notice else None,
    )
    if evaluator is not None:
        evaluator.on_simulated = bar.update
    try:
        yield bar
    except BaseException:
        bar.close()
        raise
    else:
        bar.finish()
    finally:
        if evaluator is not None:
            evaluator.on_simulated = None


#: The default model rate is at least this, Hz. A recorded string moves in continuous time,
#: and the model's dynamics move with its time step about as much as with an effect; on
#: sessions whose physics runs finer than both rates, a model at 88.2 kHz named more hidden
#: effects than one at the recordings' 44.1 kHz (``docs/design/residual-metric.md``, "The
#: model finer than the recordings").
MIN_MODEL_RATE_HZ = 80000.0
#: The highest model rate, Hz (``simulation.sample_rate_hz``'s limit).
MAX_MODEL_RATE_HZ = MAX_SAMPLE_RATE_HZ
#: Range of ``budget``, the optimisers' iteration scale (the CLI's ``--budget``).
MIN_BUDGET, MAX_BUDGET = 0.05, 100.0


def _model_rate(rates: list[float], betas: list[float], f0_hz: float) -> float:
    """Model sample rate: the recordings' most common rate, doubled until it reaches
    :data:`MIN_MODEL_RATE_HZ` and every bow position has a bow-bridge round trip of at least 4
    samples (the kernel's minimum): 88.2 kHz for 44.1 kHz recordings, 96 kHz for 48 kHz."""
    values, counts = np.unique(np.round(rates, 6), return_counts=True)
    fs = float(values[int(np.argmax(counts))])
    while fs < MIN_MODEL_RATE_HZ or min(betas) * fs / f0_hz < MIN_BRIDGE_DELAY_SAMPLES:
        fs *= 2.0
    return fs


def _check_model_rate(rate_hz: float, betas: list[float], f0_hz: float) -> None:
    """Refuse a model rate that is not a finite number up to the model's 2 MHz, or at which
    some bow position has a bow-bridge round trip under 4 samples (the kernel's minimum),
    before any work."""
    if not (math.isfinite(rate_hz) and 0 < rate_hz <= MAX_MODEL_RATE_HZ):
        raise InputError(
            "sample_rate_hz (--model-rate-hz)",
            f"must be a finite number > 0 and at most {MAX_MODEL_RATE_HZ:g} Hz, got {rate_hz:g}",
        )
    beta_min = min(betas)
    if beta_min * rate_hz / f0_hz < MIN_BRIDGE_DELAY_SAMPLES:
        raise InputError(
            "sample_rate_hz (--model-rate-hz)",
            f"is {rate_hz:g} Hz; the session's smallest beta ({beta_min:g}) needs at least "
            f"{MIN_BRIDGE_DELAY_SAMPLES * f0_hz / beta_min:.0f} Hz (a bow-bridge round trip of "
            f"{MIN_BRIDGE_DELAY_SAMPLES:g} samples)",
        )


def _check_options(folds: Any, seed: Any, budget: Any) -> None:
    """Refuse bad ``folds``, ``seed`` and ``budget`` values before any work."""

    def integer(v: Any) -> bool:
        return isinstance(v, int | np.integer) and not isinstance(v, bool)

    if not integer(folds) or folds < 2:
        raise InputError("folds", f"must be an integer, 2 or more; got {folds!r}")
    if not integer(seed) or seed < 0:
        raise InputError("seed (--seed)", f"must be an integer >= 0; got {seed!r}")
    number = isinstance(budget, int | float | np.number) and not isinstance(budget, bool)
    if not (number and math.isfinite(budget) and MIN_BUDGET <= budget <= MAX_BUDGET):
        raise InputError(
            "budget (--budget)",
            f"must be a finite number from {MIN_BUDGET:g} to {MAX_BUDGET:g}; got {budget!r}",
        )


def _gesture_of(run: Any) -> GestureSpec:
    """The gesture of a recorded run, over the recording's length."""
    return GestureSpec(
        force_n=run.force_n,
        beta=run.beta,
        bow_speed_m_s=run.bow_speed_m_s,
        accel_m_s2=None if run.step_start else run.accel_m_s2,
        duration_s=run.duration_s,
    )


def _model_of_runs(
    session: Any, gestures: list[GestureSpec], string: dict[str, float | bool], fs_model: float
) -> Any:
    """The nominal model at ``fs_model``, once every run's gesture is known to build into it:
    a gesture the model cannot simulate (longer than it allows, a bow position it cannot
    resolve) is refused before any work, naming the run, not scored as a failed run later."""
    from playmap.config import SimConfig, build

    manifest = str(session.path / MANIFEST)
    if fs_model > MAX_MODEL_RATE_HZ:
        run = min(session.runs, key=lambda r: r.beta)
        need = MIN_BRIDGE_DELAY_SAMPLES * session.f0_hz / run.beta
        raise InputError(
            manifest,
            f"beta {run.beta:g} needs a model rate of {need:.3g} Hz (a bow-bridge round trip of "
            f"{MIN_BRIDGE_DELAY_SAMPLES:g} samples); the model runs at most "
            f"{MAX_MODEL_RATE_HZ:g} Hz",
            f"row {run.row}, run {run.run_id!r}, column beta",
        )
    nominal = build(SimConfig, {"string": string, "simulation": {"sample_rate_hz": fs_model}})
    for run, spec in zip(session.runs, gestures, strict=True):
        try:
            dataclasses.replace(nominal, gesture=spec.gesture())
        except InputError as exc:
            raise InputError(
                manifest,
                f"the model cannot simulate this run's gesture: {exc}",
                f"row {run.row}, run {run.run_id!r}",
            ) from None
    return nominal


def improved_sweep_toml(
    config: Any, forces: np.ndarray, betas: np.ndarray, bow_speed_m_s: float
) -> str:
    """A sweep config of ``config`` over force x beta spanning the session (log axes), at the
    session's median bow speed from a step start."""
    from playmap.config import dumps_toml, sweep_from_mapping

    data = config.to_dict()
    data["gesture"]["bow_speed_m_s"] = float(bow_speed_m_s)
    data["gesture"].pop("accel_m_s2", None)
    f_lo, f_hi = float(np.min(forces)) / 2.0, float(np.max(forces)) * 2.0
    b_lo = max(
        float(np.min(betas)) / 1.5,
        4.0 * config.string.fundamental_hz / config.simulation.sample_rate_hz * 1.01,
    )
    b_hi = min(float(np.max(betas)) * 1.5, 0.45)
    data["grid"] = {
        "force": {"start": f_lo, "stop": f_hi, "num": 16, "spacing": "log"},
        "beta": {"start": b_lo, "stop": max(b_hi, b_lo * 1.01), "num": 8, "spacing": "log"},
    }
    sweep_from_mapping(data)  # validate now: the file must load as a sweep config
    header = (
        "# Improved model from `playmap diagnose` (calibrated friction plus the chosen effect),\n"
        "# as a Schelleng sweep over the session's force and bow-position range.\n"
    )
    return header + dumps_toml(data)


def _positive_number(value: Any) -> bool:
    """True for a finite TOML number > 0 (not a boolean, a string or NaN)."""
    number = isinstance(value, int | float) and not isinstance(value, bool)
    return number and math.isfinite(value) and value > 0


def _with_known_sensor(rcfg: ResidualConfig, session: Any) -> ResidualConfig:
    """``rcfg`` with the sensor of ``instrument.toml``'s ``[sensor]`` table, if it has one:
    ``cutoff_hz`` (the -3 dB frequency of the sensor's roll-off, Hz) and ``order`` (of a
    Butterworth low-pass, default 2). A residual config that names a sensor wins."""
    table = session.instrument.get("sensor", {})
    where = str(Path(session.path) / INSTRUMENT)
    if not isinstance(table, dict):
        raise InputError(where, "[sensor] must be a table (cutoff_hz, order, mains_hum)")
    if rcfg.sensor_cutoff_hz is not None or not set(table) - {MAINS_KEY}:
        return rcfg
    cutoff = table.get("cutoff_hz")
    order = table.get("order", 2)
    if cutoff is None:
        raise InputError(where, "[sensor] needs cutoff_hz (the -3 dB frequency, Hz)")
    if not _positive_number(cutoff):
        raise InputError(where, "[sensor] cutoff_hz must be a finite number > 0 (Hz)")
    nyquist = min(r.signal_rate_hz for r in session.runs) / 2.0
    if not session.f0_hz < cutoff < nyquist:
        raise InputError(
            where,
            f"[sensor] cutoff_hz must lie between f0 ({session.f0_hz:g} Hz) and half the "
            f"recordings' sample rate ({nyquist:g} Hz), got {cutoff:g}; leave [sensor] out for "
            "a sensor flat over the recorded band",
        )
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= 8:
        raise InputError(where, "[sensor] order must be an integer from 1 to 8")
    return dataclasses.replace(rcfg, sensor_cutoff_hz=float(cutoff), sensor_order=order)


#: The ``[sensor]`` key of ``instrument.toml`` that says the recordings carry mains hum.
MAINS_KEY = "mains_hum"


def _declared_bool(session: Any, section: str, key: str) -> bool | None:
    """``instrument.toml``'s ``[section] key`` where it is given (the section a table, as
    checked before). Refuses a value that is not a boolean, naming the file and key."""
    value = session.instrument.get(section, {}).get(key)
    if value is not None and not isinstance(value, bool):
        raise InputError(
            str(Path(session.path) / INSTRUMENT),
            f"[{section}] {key} must be true or false, got {value!r}",
        )
    return value


def _with_mains_hum(fcfg: FeatureConfig, session: Any) -> FeatureConfig:
    """``fcfg`` removing a mains hum line from the recordings where ``instrument.toml`` says
    ``[sensor] mains_hum = true`` (off by default: docs/design/residual-metric.md,
    "Features")."""
    value = _declared_bool(session, "sensor", MAINS_KEY)
    return fcfg if value is None else dataclasses.replace(fcfg, remove_mains_hum=value)


#: ``[string]`` keys of ``instrument.toml`` that set the nominal model's losses. They are not
#: fitted (docs/design/residual-metric.md, "Known limits"), so a measured Q belongs here.
LOSS_KEYS = ("q_first", "q_ref", "q_ref_hz")
#: and the one that says whether the ends hold a static deflection (``string.rigid_at_dc``)
RIGID_KEY = "rigid_at_dc"


def _nominal_string(session: Any) -> dict[str, float | bool]:
    """The ``[string]`` section of the base model: the session's f0 and Z0, and the losses
    (and ``rigid_at_dc``) where ``instrument.toml`` gives them (else the model's defaults).
    Refuses a bad value naming the file and key."""
    from playmap.config import SimConfig, build

    table = session.instrument.get("string", {})  # a table: read_session checked it
    where = str(Path(session.path) / INSTRUMENT)
    string: dict[str, float | bool] = {
        "f0_hz": float(session.f0_hz),
        "z0_kg_s": float(session.z0_kg_s),
    }
    rigid = _declared_bool(session, "string", RIGID_KEY)
    if rigid is not None:
        string[RIGID_KEY] = rigid
    for key in LOSS_KEYS:
        value = table.get(key)
        if value is None:
            continue
        if not _positive_number(value):
            raise InputError(where, f"[string] {key} must be a finite number > 0, got {value!r}")
        string[key] = float(value)
    try:
        build(SimConfig, {"string": string})
    except InputError as exc:  # e.g. a q_ref that no loss model with this q_first reaches
        section, _, key = exc.source.partition(".")
        raise InputError(where, f"[{section}] {key} {exc.rule}") from None
    return string


def diagnose(
    session_path: str | Path,
    report_path: str | Path,
    *,
    out_config: str | Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    bars: bool | None = None,
    seed: int = 0,
    folds: int = 3,
    sample_rate_hz: float | None = None,
    features: FeatureConfig | None = None,
    residual: ResidualConfig | None = None,
    budget: float = 1.0,
    f0_hz: float | None = None,
    z0_kg_s: float | None = None,
    overwrite: bool = True,
) -> Report:
    """Diagnose a recorded-run session: which candidate effect explains the residual?

    Parameters
    ----------
    session_path : recorded-run session folder (``shared/spec/recorded-runs.md``); read and
        validated in full before any simulation.
    report_path : JSON report to write; the Markdown summary goes next to it (``.md``).
    out_config : optional path of a sweep config (TOML) of the improved model.
    workers : parallel worker processes (Dask local cluster); default the machine's cores;
        0 or 1 computes in this process.
    scheduler : address of a running Dask scheduler (``tcp://host:8786``) whose workers run
        the simulations instead (``workers`` is then ignored); they need playmap installed,
        not this machine's disk (a task is a config and gestures; the comparison with the
        recordings stays here).
    progress : print one line per stage on stderr.
    bars : also draw a progress bar per stage (default: with ``progress`` on a terminal).
    seed : seed of every random choice (folds, optimiser, perturbations, bootstrap).
    folds : cross-validation folds over the distinct gestures (at least 2; at most one per
        gesture). 3 by default; 5 fits each candidate on 80 % of the runs instead of 67 %,
        for about 1.6 x the search time, and moves the verdicts of 16-run sessions both ways
        (docs/design/residual-metric.md, "More folds").
    sample_rate_hz : model sample rate, Hz (default: the recordings' rate doubled up to at
        least 80 kHz, see :func:`_model_rate`).
    features, residual : feature and residual settings.
    budget : scales the optimisers' iteration counts (1 = default; 0.05 to 100).
    f0_hz, z0_kg_s : nominal open-string fundamental (Hz) and impedance (kg/s) for a session
        whose ``instrument.toml`` does not give them; where given they win over the file's.
    overwrite : replace existing outputs (report, summary, figures, ``out_config``); False
        refuses them before any work, as the command line does without ``--overwrite``.

    Returns
    -------
    Report
        The report (also written to ``report_path``), with figure data for
        :func:`playmap.plot.diagnosis.draw_diagnosis`.
    """
    from playmap.classify.regimes import classify
    from playmap.io.session import read_session

    t_start = time.perf_counter()
    timings: dict[str, float] = {}

    def say(msg: str) -> None:
        if progress:
            print(f"diagnose: {msg}", file=sys.stderr, flush=True)

    def lap(name: str, t0: float) -> float:
        timings[name] = round(time.perf_counter() - t0, 3)
        return time.perf_counter()

    show = progress and (sys.stderr.isatty() if bars is None else bars)
    _check_options(folds, seed, budget)
    workers = checked_workers(workers)
    if not overwrite:
        refuse_existing_outputs(report_path, out_config)
    fcfg = features or FeatureConfig()
    rcfg = residual or ResidualConfig()
    # refuses a bad session before any work
    session = read_session(session_path, f0_hz=f0_hz, z0_kg_s=z0_kg_s)
    rcfg = _with_known_sensor(rcfg, session)
    fcfg = _with_mains_hum(fcfg, session)
    string = _nominal_string(session)
    report_path = Path(report_path)
    check_output_paths(report_path, out_config, session.files())
    n = len(session.runs)
    if n < 2:
        raise InputError(
            str(session.path / MANIFEST),
            f"diagnose needs at least 2 runs (candidates are scored on runs held out of their "
            f"fit); the session has {n}",
        )
    if sample_rate_hz is not None:
        _check_model_rate(sample_rate_hz, [r.beta for r in session.runs], session.f0_hz)
    gestures = [_gesture_of(r) for r in session.runs]
    rates = [r.signal_rate_hz for r in session.runs]
    fs_model = sample_rate_hz or _model_rate(rates, [g.beta for g in gestures], session.f0_hz)
    nominal = _model_of_runs(session, gestures, string, fs_model)
    say(f"[1/7] read {n} runs from {session.path}")

    # 1. classify the recorded runs and extract their features
    t0 = time.perf_counter()
    measured = []
    measured_regimes: list[str] = []
    with _stage_bar(show, "classify", n, "runs") as bar:
        for r in session.runs:
            x, fs = r.load_signal()
            cls = classify(
                x,
                fs,
                session.f0_hz,
                bow_speed_m_s=r.bow_speed_m_s,
                beta=r.beta,
                z0_kg_s=session.z0_kg_s,
            )
            measured_regimes.append(cls.regime.name)
            measured.append(extract_features(x, fs, session.f0_hz, r.beta, r.force_n, fcfg))
            bar.update(1)
    t0 = lap("classify", t0)
    counts = {k: measured_regimes.count(k) for k in sorted(set(measured_regimes))}
    say(f"[2/7] classified {n} runs: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    floor = take_floor(measured, [g.take_key() for g in gestures], rcfg)
    if floor is not None:
        say(
            f"      takes of one gesture against each other: {floor.error:.4f} "
            f"({count_of(floor.pairs, 'pair')} of {count_of(floor.gestures, 'gesture')}, the "
            "recordings' own floor)"
        )

    # takes of one gesture share a fold (make_folds)
    rng_folds = make_folds([g.fold_key() for g in gestures], folds, seed)
    popsize = 6
    with _client(workers, n, scheduler) as client:
        ev = Evaluator(
            nominal, gestures, measured, session.f0_hz, features=fcfg, residual=rcfg, client=client
        )
        # 2-3. simulate with the base model and calibrate it
        space = base_space(ev.base)
        fitted = ", ".join(p.name for p in space.params)
        say(f"[3/7] calibrating the base model ({fitted}) at {fs_model:g} Hz")
        cal_iter = max(2, int(round(10 * budget)))
        # at most: the nominal model, the mu_s grid and every generation of the evolution
        cal_models = 1 + CALIBRATION_GRID_POINTS + popsize * len(space.params) * (cal_iter + 1)
        with _stage_bar(show, "calibrate", n * cal_models, "simulations", ev):
            cal: Calibration = calibrate_base(
                ev,
                seed=seed,
                space=space,
                grid_points=CALIBRATION_GRID_POINTS,
                popsize=popsize,
                maxiter=cal_iter,
            )
        t0 = lap("calibrate", t0)
        say(
            f"      nominal error {cal.error_nominal:.4f} -> calibrated {cal.error:.4f} ("
            + ", ".join(f"{k}={v:.3g}" for k, v in cal.params.items())
            + f"; {timings['calibrate']:.1f} s)"
        )
        # 6a. the noise spread
        say("[4/7] estimating the spread from noise and sensitive dependence")
        with _stage_bar(show, "noise", n * (NOISE_PERTURBATIONS + 1), "simulations", ev):
            noise = estimate_noise(ev, cal, seed=seed, n_perturbations=NOISE_PERTURBATIONS)
        t0 = lap("noise", t0)
        # 5. candidates, cross-validated
        say(
            f"[5/7] trying {len(CANDIDATES)} candidate effects, {len(rng_folds)}-fold "
            "cross-validation over runs"
        )
        fits = (len(CANDIDATES) + 1) * len(rng_folds)  # the base model is refitted too
        with _stage_bar(show, "search", fits, "fold fits", idle_notice=False) as bar:
            results, base_cv = run_search(
                ev,
                cal,
                rng_folds,
                seed=seed,
                maxiter=max(2, int(round(6 * budget))),
                log=lambda m: bar.message("diagnose:       " + m) if show else say("      " + m),
                on_fold=lambda: bar.update(1),
                transfer_tolerance=noise.perturbation_sd,
            )
        t0 = lap("search", t0)
        base_losses = base_cv.run_losses
        decision = decide(results, noise)
        # the report's "before" model: the calibration, or a fold fit's friction if better
        refined = refine_calibration(ev, cal, base_cv)
        cal_key: tuple[str, ...] = ("calibrated",)
        if refined is not cal:
            cal, cal_key = refined, ("refined",)
            say("      " + cal.stages[-1])
        say(f"[6/7] decision: {decision.best_effect} ({decision.reason})")

        # 7. trace and report data
        comps_before = base_cv.components
        chosen = next((r for r in results if r.effect == decision.best_effect), None)
        if chosen is not None:
            comps_after = chosen.components
            losses_after = chosen.run_losses
            after_config = chosen.config
            error_after = chosen.error_after
        else:
            comps_after = comps_before
            losses_after = base_losses
            after_config = cal.config
            error_after = base_cv.error_after
        mean_before = component_means(comps_before)
        mean_after = component_means(comps_after)
        removed = [
            {
                "component": c,
                "before": mean_before[c],
                "after": mean_after[c],
                "reduction": mean_before[c] - mean_after[c],
            }
            for c in COMPONENTS
            if chosen is not None
            and mean_before[c] > 0
            and mean_before[c] - mean_after[c] >= REMOVED_SHARE * mean_before[c]
        ]
        worsened = [] if chosen is None else worsened_components(mean_before, mean_after, n)
        # regimes of the simulations, by the project's classifier (as the recordings were)
        traces: list[Trace] = []
        regimes_before: list[str] = []
        regimes_after: list[str] = []
        waves: dict[tuple[str, int], tuple[np.ndarray, float]] = {}
        # a `none` verdict's "after" model is the "before" one: simulated once
        models = [("before", cal.config)]
        if chosen is not None:
            models.append(("after", after_config))
        with _stage_bar(show, "report", len(models) * n, "simulations") as bar:
            for i, g in enumerate(gestures):
                for label, cfg in models:
                    try:
                        x, fs = simulate_waveform(cfg, g)
                        x = through_sensor(x, fs, ev.sensor)  # as the recordings were
                        name = classify(
                            x,
                            fs,
                            session.f0_hz,
                            bow_speed_m_s=g.bow_speed_m_s,
                            beta=g.beta,
                            z0_kg_s=session.z0_kg_s,
                        ).regime.name
                    except Exception:  # a failed simulation is reported, not fatal
                        x, fs, name = np.zeros(1), fs_model, "failed"
                    waves[(label, i)] = (x, fs)
                    (regimes_before if label == "before" else regimes_after).append(name)
                    bar.update(1)
        picks: list[tuple[int, str]] = []
        if chosen is None:  # every run's gain is 0: no run improved most
            regimes_after = list(regimes_before)
            waves.update({("after", i): waves[("before", i)] for i in range(n)})
        else:
            picks.append((int(np.argmax(base_losses - losses_after)), "largest improvement"))
        order = np.argsort(base_losses)
        picks.append((int(order[len(order) // 2]), "median error before"))
        picks.append((int(np.argmax(losses_after)), "largest error after"))
        seen: set[int] = set()
        for i, why in picks:
            if i in seen:
                continue
            seen.add(i)
            x, fs = session.runs[i].load_signal()
            traces.append(
                Trace(
                    session.runs[i].run_id,
                    why,
                    x,
                    fs,
                    *waves[("before", i)],
                    *waves[("after", i)],
                    session.f0_hz,
                )
            )
        # the sensor the simulated signals were seen through (None: flat)
        sensor_hz: dict[str, float | None] = {
            "before": rcfg.sensor_cutoff_hz,
            "after": rcfg.sensor_cutoff_hz,
        }
        if rcfg.sensor_cutoff_hz is None and rcfg.sensor_cutoffs_harmonics:  # profiled
            for label, key, cfg in (
                ("before", cal_key, cal.config),
                ("after", ("reported-after",), after_config),
            ):
                sims = ev.features_of(key, cfg)
                hz, _ = sensor_shape_distances(measured, sims, session.f0_hz, rcfg)
                sensor_hz[label] = None if math.isinf(hz) else round(hz, 1)
        lap("report", t0)

    timings["total"] = round(time.perf_counter() - t_start, 3)
    say(
        f"[7/7] writing the report ({timings['total']:.1f} s in all, "
        f"{ev.simulations} run simulations)"
    )
    runs = [
        RunRecord(
            run_id=r.run_id,
            force_n=r.force_n,
            beta=r.beta,
            bow_speed_m_s=r.bow_speed_m_s,
            accel_m_s2=r.accel_m_s2,
            regime_measured=measured_regimes[i],
            regime_before=regimes_before[i],
            regime_after=regimes_after[i],
            loss_before=float(base_losses[i]),
            loss_after=float(losses_after[i]),
            features_measured=measured[i].as_dict(),
        )
        for i, r in enumerate(session.runs)
    ]
    candidates = [
        {
            "effect": r.effect,
            "error_after": r.error_after,
            "params": r.params,
            "base_params": r.base_params,
            "improvement": r.improvement,
            "improvement_se": r.improvement_se,
            "error_fit": r.error_fit,
            "error_train": r.error_train,
            "components": component_means(r.components),
            "fold_params": r.fold_params,
            "evaluations": r.evaluations,
            "at_bounds": r.at_bounds,
            "at_weak_end": r.at_weak_end,
        }
        for r in results
    ]
    report = Report(
        session=str(session.path),
        metric=METRIC,
        error_nominal=cal.error_nominal,
        error_before=base_cv.error_after,
        error_before_fit=cal.error,
        error_after=error_after,
        best_effect=decision.best_effect,
        effect_params=dict(chosen.params) if chosen is not None else {},
        base_params=dict(chosen.base_params) if chosen is not None else dict(cal.params),
        calibrated_params={**cal.params, **string_fits(base_space(cal.config), cal.config)},
        candidates=candidates,
        components_before=mean_before,
        components_after=mean_after,
        removed=removed,
        worsened=worsened,
        noise={
            "threshold": decision.threshold,
            "perturbation_sd": noise.perturbation_sd,
            "perturbation_relative": noise.relative,
            "perturbed_errors": list(noise.errors),
            "best_improvement_se": max(
                (r.improvement_se for r in results if r.effect == decision.ranking[0]),
                default=math.nan,
            ),
            "runs_to_resolve": decision.runs_to_resolve,
            "takes_floor": None
            if floor is None
            else {**floor.as_dict(), **floor.excess(base_cv.error_after, error_after)},
            "method": "threshold = max(1.645 x bootstrap SE over runs of the best candidate's "
            "per-run improvement (one-sided 95 %), 1.645 x sqrt2 x SD of the base error "
            "under tiny (0.2 %) friction perturbations, 0.01)",
        },
        decision=decision.reason,
        weights=rcfg.as_dict(),
        calibration_stages=cal.stages,
        runs=runs,
        folds=[[session.runs[i].run_id for i in f] for f in rng_folds],
        timings_s=timings,
        settings={
            "seed": seed,
            "folds": len(rng_folds),
            "model_sample_rate_hz": fs_model,
            "workers": workers,
            "scheduler": scheduler,
            "budget": budget,
            "run_simulations": ev.simulations,
            "ranking": list(decision.ranking),
            "indistinguishable_from_best": list(decision.indistinguishable),
            "sensor_rolloff_hz": sensor_hz,
            # declared (or given in Python), or profiled over cutoffs: not compared flat
            "sensor_modelled": rcfg.sensor_cutoff_hz is not None
            or bool(rcfg.sensor_cutoffs_harmonics),
            "nominal_losses": {
                "q_first": nominal.string.q_first,
                "q_ref": nominal.string.reference_q,
                "q_ref_hz": nominal.string.q_ref_hz,
                "rigid_at_dc": nominal.string.rigid_at_dc,
                "from_instrument_toml": [k for k in (*LOSS_KEYS, RIGID_KEY) if k in string],
            },
        },
        traces=traces,
    )
    forces = np.array([g.force_n for g in gestures])
    betas = np.array([g.beta for g in gestures])
    speed = float(np.median([g.bow_speed_m_s for g in gestures]))
    report.improved_config_toml = improved_sweep_toml(after_config, forces, betas, speed)
    if out_config is not None:
        out = Path(out_config)
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic.write_text(out, report.improved_config_toml)
        report.paths["config"] = str(out)
    write_report(report, report_path)
    return report


# ``playmap.diagnose`` may be this module or the function (see :mod:`playmap._callable`)
from playmap._callable import make_callable  # noqa: E402

make_callable(__name__, "diagnose")
