"""Public test helpers: synthetic signals, session folders and result datasets.

Everything here writes into a folder the caller gives (a pytest ``tmp_path``) and builds its
data from simple closed forms, so tests need no committed data files.

- :func:`synthetic_helmholtz`: an ideal Helmholtz bridge-force sawtooth (with an optional
  double-slip transient, noise and DC offset).
- :func:`write_wav`: mono WAV writer for 8/16/24/32-bit PCM and 32-bit float.
- :func:`write_session`: a session folder (``runs.csv``, signals, ``instrument.toml``).
- :func:`write_simulated_session`: a session recorded from playmap's own simulator through a
  sensor model; :func:`write_machine_session`: the diagnosis tests' and benchmarks' "bowing
  machine" (its friction, hidden effects and sensor) on top of it.
- :func:`synthetic_result_dataset` / :func:`synthetic_run_dataset`: result datasets laid out
  as ``shared/spec/results.md`` says, with regimes from Schelleng's limits.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import xarray as xr

    from playmap.config import SimConfig
    from playmap.sensor import SensorModel

#: Signal formats :func:`write_session` can write: suffix and sample encoding.
SIGNAL_FORMATS = ("wav16", "wav24", "wav32", "wav8", "wavf32", "npy", "csv")

#: Rate at which the simulated sessions' physics runs, Hz, before the sensor samples it (at
#: 44.1 kHz): four times finer than the recording and twice the diagnosis's default model
#: rate, so that, as with a real string, the model's grid is not the recording's physics.
TRUTH_RATE_HZ = 176400.0

_DEFAULT_INSTRUMENT: dict[str, Any] = {"string": {"f0_hz": 146.8, "z0_kg_s": 0.55}}


# --------------------------------------------------------------------------------------------
# Signals
# --------------------------------------------------------------------------------------------
def synthetic_helmholtz(
    f0_hz: float = 146.8,
    sample_rate_hz: float = 44100.0,
    duration_s: float = 0.2,
    *,
    beta: float = 0.0899,
    bow_speed_m_s: float = 0.1,
    z0_kg_s: float = 0.55,
    onset_s: float = 0.005,
    transient_periods: float = 0.0,
    noise_n: float = 0.0,
    dc_offset_n: float = 0.0,
    seed: int = 0,
) -> np.ndarray:
    """Ideal Helmholtz bridge force, N: a sawtooth rising through each period and falling
    abruptly by ``2 Z0 v_b / beta`` once per period.

    Parameters
    ----------
    f0_hz, sample_rate_hz, duration_s
        Fundamental (Hz), sampling rate (Hz) and length (s).
    beta, bow_speed_m_s, z0_kg_s
        Bow position (1), bow speed (m/s) and string impedance (kg/s); they set the drop.
    onset_s
        Silence before the first slip, s.
    transient_periods
        Nominal periods of double slipping (two drops of half size per period) before the
        Helmholtz motion starts.
    noise_n, dc_offset_n
        Standard deviation of added Gaussian noise and a constant offset, N.
    seed
        Seed of the noise.

    Returns
    -------
    numpy.ndarray
        float64 samples, N.
    """
    n = round(duration_s * sample_rate_hz)
    t_s = np.arange(n) / sample_rate_hz - onset_s
    drop_n = 2.0 * z0_kg_s * bow_speed_m_s / beta
    t_transient_s = transient_periods / f0_hz
    force = np.zeros(n)
    helm = t_s >= t_transient_s
    phase = np.mod((t_s - t_transient_s) * f0_hz, 1.0)
    force[helm] = drop_n * (phase[helm] - 0.5)
    double = (t_s >= 0) & ~helm
    phase2 = np.mod(t_s * 2.0 * f0_hz, 1.0)
    force[double] = 0.5 * drop_n * (phase2[double] - 0.5)
    force += dc_offset_n
    if noise_n > 0:
        force += np.random.default_rng(seed).normal(0.0, noise_n, n)
    return force


def write_wav(
    path: str | Path, samples: np.ndarray, sample_rate_hz: float, fmt: str = "wav16"
) -> Path:
    """Write mono samples (fractions of full scale, -1...1) as a WAV file.

    ``fmt``: ``wav8`` (unsigned 8-bit PCM), ``wav16``, ``wav24``, ``wav32`` (signed PCM),
    ``wavf32`` (IEEE float). PCM values are clipped to full scale.
    """
    p = Path(path)
    x = np.asarray(samples, dtype=np.float64)
    if fmt == "wavf32":
        data, bits, tag = x.astype("<f4").tobytes(), 32, 3
    else:
        bits = {"wav8": 8, "wav16": 16, "wav24": 24, "wav32": 32}[fmt]
        full = 2 ** (bits - 1)
        ints = np.clip(np.round(x * full), -full, full - 1).astype(np.int64)
        tag = 1
        if bits == 8:
            data = (ints + 128).astype(np.uint8).tobytes()
        elif bits == 24:
            b = ints.astype("<i4").view(np.uint8).reshape(-1, 4)[:, :3]
            data = b.tobytes()
        else:
            data = ints.astype(f"<i{bits // 8}").tobytes()
    block = bits // 8
    rate = round(sample_rate_hz)
    header = b"RIFF" + struct.pack("<I", 36 + len(data)) + b"WAVE"
    header += b"fmt " + struct.pack("<IHHIIHH", 16, tag, 1, rate, rate * block, block, bits)
    header += b"data" + struct.pack("<I", len(data))
    p.write_bytes(header + data)
    return p


def _write_signal(
    path: Path, samples_n: np.ndarray, sample_rate_hz: float, fmt: str
) -> tuple[Path, float]:
    """Write a signal in ``fmt``; returns the path and the ``scale`` that restores newtons."""
    if fmt == "npy":
        p = path.with_suffix(".npy")
        np.save(p, samples_n)
        return p, 1.0
    if fmt == "csv":
        p = path.with_suffix(".csv")
        p.write_text("".join(f"{v!r}\n" for v in samples_n.tolist()))
        return p, 1.0
    if fmt not in SIGNAL_FORMATS:
        raise ValueError(f"unknown signal format {fmt!r}; known: {', '.join(SIGNAL_FORMATS)}")
    peak = float(np.max(np.abs(samples_n))) if samples_n.size else 0.0
    scale = 1.0 if fmt == "wavf32" or peak == 0 else peak * 1.25
    p = write_wav(path.with_suffix(".wav"), samples_n / scale, sample_rate_hz, fmt)
    return p, scale


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_session(
    root: str | Path,
    runs: Sequence[Mapping[str, Any]],
    *,
    name: str = "session",
    signal_format: str = "wav16",
    sample_rate_hz: float = 44100.0,
    duration_s: float = 0.2,
    instrument: Mapping[str, Any] | None = _DEFAULT_INSTRUMENT,
    columns: Sequence[str] | None = None,
) -> Path:
    """Write a recorded-run session folder under ``root`` and return its path.

    Parameters
    ----------
    root
        Parent folder (``tmp_path``).
    runs
        One mapping per run with manifest values (``run_id``, ``force_n``, ``beta``,
        ``bow_speed_m_s``, optional ``accel_m_s2``, ...). Extra keys become extra columns.
        Special keys: ``samples`` (newtons, default :func:`synthetic_helmholtz` of the run's
        values), ``format`` (one of :data:`SIGNAL_FORMATS`, default ``signal_format``) and
        ``file`` (manifest path; default ``signals/<run_id>.<ext>``). ``run_id`` defaults to
        ``run<i>``. A ``scale`` key overrides the scale written (the WAV is still normalised).
    name
        Folder name of the session.
    signal_format, sample_rate_hz, duration_s
        Defaults for the signals.
    instrument
        Contents of ``instrument.toml`` (``{"string": {"f0_hz": ..., "z0_kg_s": ...}}``);
        ``None`` writes no file.
    columns
        Column order of ``runs.csv`` (default: required columns first, then the rest).

    Returns
    -------
    pathlib.Path
        The session folder.
    """
    folder = Path(root) / name
    (folder / "signals").mkdir(parents=True, exist_ok=True)
    string = (instrument or {}).get("string", {})
    f0_hz = float(string.get("f0_hz", 146.8))
    z0_kg_s = float(string.get("z0_kg_s", 0.55))
    rows: list[dict[str, Any]] = []
    for i, spec in enumerate(runs):
        row = {k: v for k, v in spec.items() if k not in ("samples", "format")}
        row.setdefault("run_id", f"run{i}")
        row.setdefault("force_n", 0.5)
        row.setdefault("beta", 0.0899)
        row.setdefault("bow_speed_m_s", 0.1)
        fmt = spec.get("format", signal_format)
        samples = spec.get("samples")
        if samples is None:
            samples = synthetic_helmholtz(
                f0_hz,
                sample_rate_hz,
                duration_s,
                beta=float(row["beta"]),
                bow_speed_m_s=float(row["bow_speed_m_s"]),
                z0_kg_s=z0_kg_s,
            )
        target = folder / "signals" / str(row["run_id"])
        path, scale = _write_signal(
            target, np.asarray(samples, dtype=np.float64), sample_rate_hz, fmt
        )
        row.setdefault("file", path.relative_to(folder).as_posix())
        if scale != 1.0 or "scale" in spec:
            row.setdefault("scale", scale)
        if fmt in ("npy", "csv"):
            row.setdefault("sample_rate_hz", sample_rate_hz)
        rows.append(row)
    if columns is None:
        first = ["run_id", "file", "force_n", "beta", "bow_speed_m_s"]
        rest: list[str] = []
        for row in rows:
            rest.extend(k for k in row if k not in first and k not in rest)
        columns = first + rest
    lines = [",".join(columns)]
    lines += [",".join(_cell(row.get(c)) for c in columns) for row in rows]
    (folder / "runs.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    if instrument is not None:
        (folder / "instrument.toml").write_text(_toml(instrument), encoding="utf-8")
    return folder


def _toml(data: Mapping[str, Any]) -> str:
    out: list[str] = []
    for table, values in data.items():
        out.append(f"[{table}]")
        out.extend(f"{k} = {json.dumps(v)}" for k, v in values.items())
    return "\n".join(out) + "\n"


def write_simulated_session(
    root: str | Path,
    truth: SimConfig,
    gestures: Sequence[tuple[float, float]],
    sensor: SensorModel,
    *,
    seed: int,
    beta: float,
    bow_speed_m_s: float,
    duration_s: float,
    name: str = "session",
    force_jitter: float = 0.0,
    instrument: Mapping[str, Any] | None = _DEFAULT_INSTRUMENT,
) -> Path:
    """A session recorded from playmap's own simulator and returns its folder.

    One run per ``(force_n, accel_m_s2)`` of ``gestures``: ``truth`` with that gesture
    (``beta``, ``bow_speed_m_s``, ``duration_s``) simulated, passed through ``sensor`` (noise
    and hum drawn from one generator seeded with ``seed``, run after run), written as 32-bit
    float WAV with run ids ``take00``, ``take01``, ... Nothing in the folder says what
    ``truth`` contains beyond the manifest's gesture columns. ``force_jitter``: relative
    standard deviation of each run's actual force about the manifest's (a bowing machine's
    force control; drawn from the same generator), so repeated gestures are distinct takes.
    ``instrument``: the session's ``instrument.toml`` (as :func:`write_session`).
    """
    import dataclasses

    from playmap.sensor import apply_sensor
    from playmap.simulate import simulate

    rng = np.random.default_rng(seed)
    runs = []
    rate = float(truth.simulation.sample_rate_hz)
    full_length = dataclasses.replace(truth.simulation, early_stop=False)
    for i, (force, accel) in enumerate(gestures):
        actual = force * (1.0 + force_jitter * rng.standard_normal()) if force_jitter else force
        gesture = dataclasses.replace(
            truth.gesture,
            force_n=actual,
            accel_m_s2=accel,
            bow_speed_m_s=bow_speed_m_s,
            beta=beta,
            duration_s=duration_s,
        )
        # a bowing machine records the whole gesture: never stopped early once settled
        run = simulate(dataclasses.replace(truth, gesture=gesture, simulation=full_length))
        x, rate = apply_sensor(run.bridge_force_n, run.sample_rate_hz, sensor, rng)
        runs.append(
            {
                "run_id": f"take{i:02d}",
                "force_n": force,
                "beta": beta,
                "bow_speed_m_s": bow_speed_m_s,
                "accel_m_s2": accel,
                "samples": x,
                "format": "wavf32",
            }
        )
    return write_session(
        root, runs, name=name, sample_rate_hz=rate, duration_s=duration_s, instrument=instrument
    )


#: The test bowing machine's instrument: friction unlike the model defaults (0.8, 0.3, 0.2 m/s),
#: so that a diagnosis must calibrate before it blames an effect (dotted config paths).
MACHINE_FRICTION: dict[str, Any] = {
    "friction.mu_s": 1.0,
    "friction.mu_d": 0.4,
    "friction.v0_m_s": 0.12,
}
#: The effect hidden in each of the test bowing machine's sessions (dotted config paths).
MACHINE_EFFECTS: dict[str, dict[str, Any]] = {
    "none": {},
    "torsion": {"effects.torsion.enabled": True},
    "thermal": {"effects.thermal.enabled": True},
    "contact_growth": {
        "effects.contact_growth.enabled": True,
        "effects.contact_growth.growth": 0.3,
    },
    # a softer hair ribbon than the mdw lumped value (4.83e4 N/m): at that stiffness a
    # recalibrated friction curve mimics the hair within the noise of 16 runs
    "bow_hair_compliance": {
        "effects.bow_hair_compliance.enabled": True,
        "effects.bow_hair_compliance.stiffness_n_m": 1.5e4,
    },
}


def machine_sensor() -> SensorModel:
    """The test bowing machine's measurement chain: a 2nd-order 6 kHz roll-off, 40 dB SNR,
    1 % mains hum and a 0.03 N offset, sampled at 44.1 kHz."""
    from playmap.sensor import SensorModel

    return SensorModel(
        sample_rate_hz=44100.0, cutoff_hz=6000.0, snr_db=40.0, dc_offset=0.03, hum_rms_ratio=0.01
    )


def write_machine_session(
    root: str | Path,
    effect: str,
    gestures: Sequence[tuple[float, float]],
    *,
    seed: int,
    beta: float = 0.0899,
    bow_speed_m_s: float = 0.1,
    duration_s: float = 0.3,
) -> Path:
    """A session of the test bowing machine with ``effect`` (a key of
    :data:`MACHINE_EFFECTS`) hidden in it: :data:`MACHINE_FRICTION`, the physics simulated at
    :data:`TRUTH_RATE_HZ`, recorded through :func:`machine_sensor`; one run per
    ``(force_n, accel_m_s2)`` of ``gestures`` (cello D by default). Shared by the diagnosis
    tests and ``benchmarks/diagnose.py``."""
    if effect not in MACHINE_EFFECTS:
        raise ValueError(f"effect: unknown {effect!r}; known: {', '.join(MACHINE_EFFECTS)}")
    truth = sim_config(
        {**MACHINE_FRICTION, **MACHINE_EFFECTS[effect], "simulation.sample_rate_hz": TRUTH_RATE_HZ}
    )
    return write_simulated_session(
        root,
        truth,
        gestures,
        machine_sensor(),
        seed=seed,
        beta=beta,
        bow_speed_m_s=bow_speed_m_s,
        duration_s=duration_s,
    )


# --------------------------------------------------------------------------------------------
# Result datasets
# --------------------------------------------------------------------------------------------
def sim_config(overrides: Mapping[str, Any] | None = None) -> SimConfig:
    """The default :class:`~playmap.config.SimConfig` with dotted-path ``overrides``
    (``{"friction.mu_s": 1.2, "effects.torsion.enabled": True}``), validated."""
    from playmap.config import SimConfig, build

    data = SimConfig().to_dict()
    for dotted, value in (overrides or {}).items():
        node = data
        *parents, last = dotted.split(".")
        for part in parents:
            node = node[part]
        node[last] = value
    return build(SimConfig, data)


def schelleng_regimes(
    force_n: np.ndarray,
    beta: np.ndarray,
    bow_speed_m_s: np.ndarray,
    *,
    z0_kg_s: float = 0.55,
    mu_s: float = 0.8,
    mu_d: float = 0.3,
    bridge_resistance_kg_s: float = 100.0,
) -> np.ndarray:
    """Regime codes from Schelleng's limits (physics.md §4): raucous above F_max, Helmholtz
    between, double slip below F_min, no stick-slip below F_min / 10. Inputs broadcast."""
    from playmap.schema import Regime

    dmu = mu_s - mu_d
    f_max = 2 * z0_kg_s * bow_speed_m_s / (beta * dmu)
    f_min = z0_kg_s**2 * bow_speed_m_s / (2 * bridge_resistance_kg_s * beta**2 * dmu)
    out = np.full(np.broadcast(force_n, beta, bow_speed_m_s).shape, int(Regime.helmholtz), np.int8)
    out[np.broadcast_to(force_n > f_max, out.shape)] = int(Regime.raucous)
    out[np.broadcast_to(force_n < f_min, out.shape)] = int(Regime.double_slip)
    out[np.broadcast_to(force_n < f_min / 10, out.shape)] = int(Regime.no_stick_slip)
    return out


def synthetic_result_dataset(
    coords: Mapping[str, Sequence[float]],
    *,
    config: Mapping[str, Any] | None = None,
    regime: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None,
) -> xr.Dataset:
    """A grid-sweep result dataset as ``results.md`` lays it out, filled from closed forms.

    Parameters
    ----------
    coords
        Swept coordinates in order, e.g. ``{"force": [...], "beta": [...]}``.
    config
        Dotted overrides of the default :class:`~playmap.config.SimConfig` (e.g.
        ``{"friction.mu_s": 1.0}``); the resolved config goes to ``attrs["config_json"]``.
    regime
        Optional function of the broadcast coordinate arrays giving regime codes; default
        :func:`schelleng_regimes` with the config's string and friction.

    Returns
    -------
    xarray.Dataset
        ``regime`` (int8, flag attrs), ``pre_helmholtz_periods``, ``pre_helmholtz_s`` and
        ``slips_per_period`` (float32), coordinates with ``units``/``long_name``.
    """
    import xarray as xr

    from playmap import __version__
    from playmap.schema import SCHEMA_VERSION, Regime, coordinate_attrs, variable_attrs

    sim = sim_config(config)
    names = list(coords)
    grids = np.meshgrid(*[np.asarray(coords[n], dtype=np.float64) for n in names], indexing="ij")
    arrays = dict(zip(names, grids, strict=True))
    force = arrays.get("force", np.float64(sim.gesture.force_n))
    beta = arrays.get("beta", np.float64(sim.gesture.beta))
    speed = arrays.get("bow_speed", np.float64(sim.gesture.bow_speed_m_s))
    shape = grids[0].shape
    if regime is not None:
        codes = np.asarray(regime(arrays), dtype=np.int8)
    else:
        z0 = sim.string.impedance_kg_s
        g = math.exp(-sim.string.bridge_loss_share * sim.string.loss_coefficients()[0])
        codes = schelleng_regimes(
            force,
            beta,
            speed,
            z0_kg_s=z0,
            mu_s=sim.friction.static_mu,
            mu_d=sim.friction.dynamic_mu,
            bridge_resistance_kg_s=z0 * (1 + g) / (1 - g),
        )
    codes = np.broadcast_to(codes, shape).astype(np.int8)
    f0 = sim.string.fundamental_hz
    if "accel" in arrays:
        # a Guettler-like wedge: quick starts for a/F in a band, slower away from it
        ratio = np.log(arrays["accel"] / np.broadcast_to(force, shape) / 2.0)
        periods = (2.0 + 40.0 * ratio**2).astype(np.float32)
        periods[np.abs(ratio) > 1.2] = np.nan
    else:
        periods = np.where(codes == int(Regime.helmholtz), 3.0, np.nan).astype(np.float32)
    slips = np.select(
        [codes == int(Regime.helmholtz), codes == int(Regime.double_slip)], [1.0, 2.0], np.nan
    ).astype(np.float32)

    def var(name: str, data: np.ndarray) -> xr.Variable:
        return xr.Variable(names, data, attrs=variable_attrs(name))

    ds = xr.Dataset(
        {
            "regime": var("regime", codes),
            "pre_helmholtz_periods": var("pre_helmholtz_periods", periods),
            "pre_helmholtz_s": var("pre_helmholtz_s", (periods / f0).astype(np.float32)),
            "slips_per_period": var("slips_per_period", slips),
        },
        coords={
            n: xr.Variable(n, np.asarray(coords[n], dtype=np.float64), attrs=coordinate_attrs(n))
            for n in names
        },
    )
    ds.attrs.update(
        config_json=json.dumps(sim.to_dict()),
        config_sha256=sim.sha256(),
        schema_version=SCHEMA_VERSION,
        playmap_version=__version__,
        created="2026-01-01T00:00:00Z",
    )
    return ds


def synthetic_run_dataset(
    force_n: Sequence[float],
    beta: Sequence[float],
    bow_speed_m_s: Sequence[float],
    accel_m_s2: Sequence[float] | None = None,
    *,
    regime: Sequence[int] | None = None,
) -> xr.Dataset:
    """A recorded-run result dataset: dim ``run`` with ``run_id`` and control coordinates.

    Regimes default to :func:`schelleng_regimes` of the control values.
    """
    import xarray as xr

    from playmap.schema import coordinate_attrs, variable_attrs

    f = np.asarray(force_n, dtype=np.float64)
    b = np.asarray(beta, dtype=np.float64)
    v = np.asarray(bow_speed_m_s, dtype=np.float64)
    a = np.full(f.shape, np.nan) if accel_m_s2 is None else np.asarray(accel_m_s2, np.float64)
    codes = schelleng_regimes(f, b, v) if regime is None else np.asarray(regime, np.int8)
    n = f.size
    ds = xr.Dataset(
        {
            "regime": ("run", codes.astype(np.int8), variable_attrs("regime")),
            "pre_helmholtz_periods": (
                "run",
                np.where(codes == 1, 4.0, np.nan).astype(np.float32),
                variable_attrs("pre_helmholtz_periods"),
            ),
        },
        coords={
            "run_id": ("run", np.array([f"run{i}" for i in range(n)])),
            "force": ("run", f, coordinate_attrs("force")),
            "beta": ("run", b, coordinate_attrs("beta")),
            "bow_speed": ("run", v, coordinate_attrs("bow_speed")),
            "accel": ("run", a, coordinate_attrs("accel")),
        },
    )
    ds.attrs.update(f0_hz=146.8, z0_kg_s=0.55)
    return ds


def random_sensor_chain(rng: np.random.Generator) -> SensorModel:
    """A random measurement chain for labelled classifier sets: sample rate 22.05-96 kHz, up
    to 30 ms of pre-roll, a 5-20 kHz roll-off, 50 or 60 Hz hum up to 10 % RMS, 30-60 dB SNR,
    gain x0.1-x10, random polarity and a DC offset (``tests/test_classify_labelled.py``,
    ``benchmarks/classify_elsewhere.py``)."""
    from playmap.sensor import SensorModel

    return SensorModel(
        sample_rate_hz=float(rng.choice([22050.0, 44100.0, 48000.0, 96000.0])),
        pre_roll_s=float(rng.uniform(0.0, 0.03)),
        cutoff_hz=float(rng.uniform(5000.0, 20000.0)),
        hum_hz=float(rng.choice([50.0, 60.0])),
        hum_rms_ratio=float(rng.uniform(0.0, 0.1)),
        snr_db=float(rng.uniform(30.0, 60.0)),
        gain=float(10 ** rng.uniform(-1.0, 1.0)),
        invert=bool(rng.integers(2)),
        dc_offset=float(rng.normal(0.0, 1.0)),
    )
