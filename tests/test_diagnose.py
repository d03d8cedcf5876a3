"""playmap diagnose: features, the residual, and naming a hidden effect in recorded sessions.

The sessions are written with the project's own simulator and sensor model: friction unlike
the defaults (so calibration is needed), a sensor low-pass, broadband noise, a little mains
hum and a DC offset, recorded as 32-bit float WAV. Nothing in a folder names the effect.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from playmap.config import SimConfig, load_sweep_config
from playmap.errors import InputError
from playmap.testing import (
    MACHINE_EFFECTS,
    MACHINE_FRICTION,
    sim_config,
    write_machine_session,
    write_session,
)

F0_HZ = 146.8
FS_HZ = 44100.0
DURATION_S = 0.3
BETA = 0.0899
BOW_SPEED_M_S = 0.1
FORCES_N = (0.3, 0.45, 0.7, 1.1)
ACCELS_M_S2 = (0.5, 1.0, 2.0, 4.0)


def _config(overrides: dict) -> SimConfig:
    return sim_config({"simulation.sample_rate_hz": FS_HZ, **overrides})


def make_session(
    root: Path,
    effect: str,
    *,
    seed: int = 0,
    forces: tuple[float, ...] = FORCES_N,
    accels: tuple[float, ...] = ACCELS_M_S2,
) -> Path:
    """A session of the hidden ``effect``: every force x acceleration (16 runs by default),
    its physics simulated at ``TRUTH_RATE_HZ`` and recorded at 44.1 kHz."""
    return write_machine_session(
        root,
        effect,
        [(f, a) for f in forces for a in accels],
        seed=seed,
        beta=BETA,
        bow_speed_m_s=BOW_SPEED_M_S,
        duration_s=DURATION_S,
    )


# --------------------------------------------------------------------------------------------
# Features and the residual (fast)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def helmholtz_run() -> np.ndarray:
    from playmap.simulate import simulate

    cfg = _config({**MACHINE_FRICTION})
    g = dataclasses.replace(cfg.gesture, force_n=1.1, accel_m_s2=2.0, duration_s=DURATION_S)
    return simulate(dataclasses.replace(cfg, gesture=g)).bridge_force_n


def test_features_ignore_offset_gain_and_delay(helmholtz_run):
    from playmap.diagnose.residual import extract_features, run_components

    x = helmholtz_run
    ref = extract_features(x, FS_HZ, F0_HZ, BETA, 1.1)
    assert ref.regime == 1  # Helmholtz
    assert ref.shape.size and math.isfinite(ref.first_slip_periods)
    # the first-slip level is static friction, about (1 - beta) mu_s (within transient effects)
    assert (
        0.5 * MACHINE_FRICTION["friction.mu_s"]
        < ref.first_slip_level
        < 1.2 * MACHINE_FRICTION["friction.mu_s"]
    )
    shifted = np.concatenate([np.zeros(40), x[:-40]]) + 0.2  # 0.9 ms pre-roll, DC offset
    other = extract_features(shifted, FS_HZ, F0_HZ, BETA, 1.1)
    comps = run_components(ref, other)
    assert comps["first_slip_time"] < 0.05
    assert comps["first_slip_level"] < 0.05
    assert comps["steady_shape"] < 0.05
    assert comps["regime"] == 0
    scaled = extract_features(-3.0 * x, FS_HZ, F0_HZ, BETA, 1.1)  # gain and polarity
    assert run_components(ref, scaled)["steady_shape"] < 0.02


def _clean_bowed_record(first_slip_s: float = 0.04, duration_s: float = 0.3) -> np.ndarray:
    """An idealised bridge force: a quadratic rise from rest (a bow accelerated from rest) to
    the first slip, then a steady Helmholtz sawtooth (slow rise, sudden drop) at f0."""
    t = np.arange(int(duration_s * FS_HZ)) / FS_HZ
    level = 0.9
    rise = level * (t / first_slip_s) ** 2
    phase = np.mod(F0_HZ * (t - first_slip_s), 1.0)
    saw = level * (0.5 + 0.5 * phase)
    return np.where(t < first_slip_s, rise, saw)


@pytest.mark.parametrize("mains_hz", [50.0, 60.0])
def test_mains_hum_does_not_move_the_onset_of_a_slow_build_up(mains_hz):
    """A hum of 3 % of the first-slip level shifts the onset of a slow rise, and so the
    first-slip time, by a sizeable part of a period; fitted on the steady part and removed,
    it no longer does. The removal leaves a hum-free record alone."""
    from playmap.diagnose.residual import FeatureConfig, extract_features, mains_hum

    x = _clean_bowed_record()
    ref = extract_features(x, FS_HZ, F0_HZ, BETA, 1.0)
    assert ref.regime == 1 and math.isfinite(ref.first_slip_periods)
    t = np.arange(x.size) / FS_HZ
    remove = FeatureConfig(remove_mains_hum=True)
    shifts = []
    for phase in np.linspace(0.0, 2.0 * np.pi, 6, endpoint=False):
        hum = 0.03 * 0.9 * np.sin(2 * np.pi * mains_hz * t + phase)
        kept = extract_features(x + hum, FS_HZ, F0_HZ, BETA, 1.0)  # the default keeps it
        removed = extract_features(x + hum, FS_HZ, F0_HZ, BETA, 1.0, remove)
        shifts.append([kept.first_slip_periods, removed.first_slip_periods])
    kept_shift, removed_shift = np.max(np.abs(np.array(shifts) - ref.first_slip_periods), axis=0)
    assert kept_shift > 0.1
    assert removed_shift < 0.2 * kept_shift
    assert not np.any(mains_hum(x, FS_HZ, F0_HZ))


def test_a_steady_state_without_a_hum_line_is_left_alone():
    """Broadband content below f0 (noise standing in for an aperiodic steady state) has no
    line at the mains frequency: nothing is removed."""
    from playmap.diagnose.residual import mains_hum

    noise = np.random.default_rng(4).normal(size=int(0.3 * FS_HZ))
    assert not np.any(mains_hum(noise, FS_HZ, F0_HZ))


@pytest.mark.parametrize("cutoff_hz", [3500.0, 6000.0])
def test_a_known_or_profiled_sensor_rolloff_is_seen_in_the_steady_shape(helmholtz_run, cutoff_hz):
    from playmap.diagnose.residual import (
        ResidualConfig,
        component_matrix,
        extract_features,
        sensor_shape_distances,
    )
    from playmap.sensor import lowpass

    x = helmholtz_run
    sim = extract_features(x, FS_HZ, F0_HZ, BETA, 1.1)
    recorded = extract_features(lowpass(x, FS_HZ, cutoff_hz, order=2), FS_HZ, F0_HZ, BETA, 1.1)
    # the roll-off (its phase above all) bends the slip corner of the recording
    as_simulated = component_matrix([recorded], [sim], f0_hz=F0_HZ)[0, 0]
    assert as_simulated > 0.05
    known = ResidualConfig(sensor_cutoff_hz=cutoff_hz)
    through = component_matrix([recorded], [sim], known, F0_HZ)[0, 0]
    assert through < 0.2 * as_simulated
    wrong = ResidualConfig(sensor_cutoff_hz=2.0 * cutoff_hz)
    assert component_matrix([recorded], [sim], wrong, F0_HZ)[0, 0] > through
    # profiled over a grid: the cutoff is found again
    grid = ResidualConfig(sensor_cutoffs_harmonics=tuple(np.geomspace(8.0, 96.0, 41)))
    fitted_hz, dist = sensor_shape_distances([recorded], [sim], F0_HZ, grid)
    assert fitted_hz == pytest.approx(cutoff_hz, rel=0.1)
    assert dist[0] < 0.2 * as_simulated
    flat_hz, flat = sensor_shape_distances([sim], [sim], F0_HZ, grid)  # nothing to profile
    assert flat_hz == math.inf and flat[0] < 1e-6


def test_a_declared_sensor_is_applied_to_the_simulated_signal_before_every_feature():
    """With the sensor declared, a simulation is seen through it as the recording was: the
    recording's own model then scores 0 on every component, the first slip's level and drop
    included, which a roll-off 10 f0 up changes as much as an effect does (a frequency-domain
    sensor on the steady shapes alone leaves those)."""
    from playmap.diagnose.calibrate import Evaluator, GestureSpec
    from playmap.diagnose.residual import COMPONENTS, ResidualConfig, extract_features
    from playmap.sensor import lowpass
    from playmap.simulate import simulate

    cfg = _config({**MACHINE_FRICTION})
    cutoff_hz = 10.0 * F0_HZ
    specs = [GestureSpec(f, BETA, BOW_SPEED_M_S, 2.0, DURATION_S) for f in (0.45, 1.1)]
    measured = []
    for spec in specs:
        x = simulate(dataclasses.replace(cfg, gesture=spec.gesture())).bridge_force_n
        recorded = lowpass(x, FS_HZ, cutoff_hz, order=2)
        measured.append(extract_features(recorded, FS_HZ, F0_HZ, BETA, spec.force_n))
    runs = range(len(specs))
    flat = Evaluator(cfg, specs, measured, F0_HZ).components(("m",), cfg, runs)
    declared = ResidualConfig(sensor_cutoff_hz=cutoff_hz, sensor_order=2)
    seen = Evaluator(cfg, specs, measured, F0_HZ, residual=declared).components(("m",), cfg, runs)
    np.testing.assert_allclose(np.nan_to_num(seen), 0.0, atol=1e-6)  # sqrt of rounding
    first = [COMPONENTS.index(c) for c in ("first_slip_level", "first_slip_drop")]
    assert np.nanmax(flat[:, first]) > 0.1


def _sawtooth() -> np.ndarray:
    """An ideal Helmholtz bridge force of the test string (DURATION_S at FS_HZ)."""
    from playmap.testing import synthetic_helmholtz

    return synthetic_helmholtz(F0_HZ, FS_HZ, DURATION_S, beta=BETA)


def _features(x: np.ndarray):
    """Residual features of a 1 N run of the test string."""
    from playmap.diagnose.residual import extract_features

    return extract_features(x, FS_HZ, F0_HZ, BETA, 1.0)


def test_steady_shapes_are_compared_per_gesture_which_averages_speckle_out():
    from playmap.diagnose.residual import COMPONENTS, ResidualConfig, component_matrix

    j = COMPONENTS.index("steady_shape")
    clean = _sawtooth()
    t = np.arange(clean.size) / FS_HZ
    rng = np.random.default_rng(3)
    feats = _features

    # four takes of one steady gesture: the same sawtooth with a ripple of random phase (the
    # run-to-run speckle); the simulations are the ripple-free sawtooth, and then one with a
    # ripple of fixed phase at another harmonic (a systematic difference of shape)
    def ripple(k, phase):
        return 0.04 * np.sin(2 * np.pi * k * F0_HZ * t + phase)

    takes = [feats(clean + ripple(7, rng.uniform(0, 2 * np.pi))) for _ in range(4)]
    same = [feats(clean)] * 4
    other = [feats(clean + ripple(5, 0.0))] * 4
    one_gesture = [(1.0, BETA, 0.1)] * 4
    alone = component_matrix(takes, same)[:, j]
    by_take = ResidualConfig(shape_groups="take")
    grouped = component_matrix(takes, same, by_take, gestures=one_gesture)[:, j]
    assert np.all(alone > 0.05)
    assert np.allclose(grouped, grouped[0]) and grouped[0] < 0.6 * alone.mean()
    # a systematic difference survives the averaging: what is left is about the difference
    # without any speckle
    systematic = component_matrix([feats(clean)], other[:1])[0, j]
    sys_grouped = component_matrix(takes, other, by_take, gestures=one_gesture)[:, j]
    assert abs(sys_grouped[0] - systematic) < 0.25 * systematic
    assert sys_grouped[0] > 3 * grouped[0]
    # every run its own gesture: compared run by run, as without grouping
    distinct = [(1.0 + k, BETA, 0.1) for k in range(4)]
    assert np.allclose(component_matrix(takes, same, by_take, gestures=distinct)[:, j], alone)
    # and the default compares every run alone
    assert np.allclose(component_matrix(takes, same, gestures=one_gesture)[:, j], alone)


def test_the_magnitude_shape_metric_is_blind_to_phase_but_not_to_rounding():
    from scipy.signal import lfilter

    from playmap.diagnose.residual import COMPONENTS, ResidualConfig, component_matrix
    from playmap.sensor import lowpass

    j = COMPONENTS.index("steady_shape")
    clean = _sawtooth()
    feats = _features

    # an all-pass filter (a dispersive sensor, say) moves the harmonics' phases only
    dispersed = feats(lfilter([-0.6, 1.0], [1.0, -0.6], clean))
    rounded = feats(lowpass(clean, FS_HZ, 1200.0, order=2))
    waveform, magnitude = ResidualConfig(), ResidualConfig(shape_metric="magnitude")
    as_waveform = component_matrix([feats(clean)], [dispersed], waveform)[0, j]
    assert as_waveform > 0.1
    assert component_matrix([feats(clean)], [dispersed], magnitude)[0, j] < 0.2 * as_waveform
    # a rounded slip (fewer high harmonics) is seen by both, through a known sensor too
    assert component_matrix([feats(clean)], [rounded], magnitude)[0, j] > 0.2
    known = ResidualConfig(shape_metric="magnitude", sensor_cutoff_hz=1200.0)
    assert component_matrix([rounded], [feats(clean)], known, F0_HZ)[0, j] < 0.05
    with pytest.raises(ValueError, match="shape_metric"):
        ResidualConfig(shape_metric="phase")


def test_takes_of_one_gesture_share_a_shape_group():
    from playmap.diagnose.calibrate import GestureSpec
    from playmap.diagnose.residual import ResidualConfig

    take = GestureSpec(0.7, BETA, 0.1, 2.0, 0.3)
    again = GestureSpec(0.7, BETA, 0.1, 2.0, 0.302)  # a trigger 2 ms later
    faster = GestureSpec(0.7, BETA, 0.1, 4.0, 0.3)
    assert take.group_key("take") == again.group_key("take") != faster.group_key("take")
    assert take.group_key("steady") == faster.group_key("steady")
    assert take.group_key("none") is None
    assert ResidualConfig().shape_groups == "none"  # tried, not adopted (residual-metric.md)
    with pytest.raises(ValueError, match="shape_groups"):
        ResidualConfig(shape_groups="force")


def test_the_takes_floor_scores_the_recordings_against_themselves():
    from playmap.diagnose.report import _floor_line
    from playmap.diagnose.residual import ResidualConfig, extract_features, take_floor
    from playmap.sensor import SensorModel, apply_sensor
    from playmap.simulate import simulate

    cfg = _config({**MACHINE_FRICTION})
    gestures = [(0.45, 1.0), (0.7, 2.0), (1.1, 4.0)]
    clean = []
    for force, accel in gestures:
        g = dataclasses.replace(cfg.gesture, force_n=force, accel_m_s2=accel, duration_s=DURATION_S)
        clean.append(simulate(dataclasses.replace(cfg, gesture=g)).bridge_force_n)

    def floor_of(sensor: SensorModel, residual: ResidualConfig | None = None):
        rng = np.random.default_rng(5)
        feats, keys = [], []
        for key, x in enumerate(clean):
            for _take in range(2):
                y, fs = apply_sensor(x, FS_HZ, sensor, rng)
                feats.append(extract_features(y, fs, F0_HZ, BETA, gestures[key][0]))
                keys.append(key)
        return take_floor(feats, keys, residual), feats, keys

    # identical takes: nothing between them, even with a sensor declared (both sides are
    # recordings, so neither is passed through it again)
    same, feats, keys = floor_of(SensorModel())
    assert (same.error, same.pairs, same.gestures) == (0.0, 3, 3)
    declared = take_floor(feats, keys, ResidualConfig(sensor_cutoff_hz=2000.0))
    assert declared.error == 0.0
    # the recording chain's noise and hum are what the floor measures
    quiet = floor_of(SensorModel(snr_db=60.0))[0]
    noisy = floor_of(SensorModel(snr_db=25.0, hum_rms_ratio=0.05))[0]
    assert quiet.error < 0.02
    assert noisy.error > quiet.error + 0.02
    assert noisy.components["first_slip_time"] > quiet.components["first_slip_time"]
    line = _floor_line(noisy.as_dict())
    assert f"{noisy.error:.4f} ± {noisy.error_se:.4f}" in line and "3 pairs of 3" in line
    # what is above the floor is what a model could still explain
    excess = noisy.excess(noisy.error + 0.1, noisy.error + 0.025)
    assert excess["excess_before"] == pytest.approx(0.1)
    assert excess["excess_ratio"] == pytest.approx(0.25)
    assert "above it, the model after 0.0250 (25% of that)" in _floor_line(
        {**noisy.as_dict(), **excess}
    )
    assert math.isnan(noisy.excess(noisy.error, noisy.error)["excess_ratio"])
    # three takes of one gesture are three pairs; no gesture recorded twice, no floor
    assert take_floor(feats[:2] + feats[:1], [0, 0, 0]).pairs == 3
    assert take_floor(feats[::2], [0, 1, 2]) is None


def test_residual_components_are_capped_and_combined():
    from playmap.diagnose.residual import COMPONENTS, ResidualConfig, run_losses, weight_vector

    w = weight_vector(ResidualConfig())
    assert w.sum() == pytest.approx(1.0)
    comps = np.array([[np.nan, 1.0, 1.0, 1.0, 1.0, 1.0], [0.0] * 6])
    losses = run_losses(comps, w)
    assert losses[0] == pytest.approx(1.0)  # a component that does not apply is left out
    assert losses[1] == 0.0
    assert set(ResidualConfig().reasons) == set(COMPONENTS)


def test_bad_session_is_refused_before_any_simulation(tmp_path, monkeypatch):
    import playmap.diagnose.calibrate as cal
    from playmap.diagnose import diagnose

    folder = write_session(
        tmp_path, [{"run_id": "a"}, {"run_id": "a"}], sample_rate_hz=8000.0, duration_s=0.1
    )

    def boom(*args, **kwargs):
        raise AssertionError("simulated before validating the session")

    monkeypatch.setattr(cal, "simulate_features", boom)
    with pytest.raises(InputError, match="duplicate run_id"):
        diagnose(folder, tmp_path / "r.json", workers=0)
    assert not (tmp_path / "r.json").exists()


def _no_simulation(monkeypatch):
    import playmap.diagnose.calibrate as cal

    def boom(*args, **kwargs):
        raise AssertionError("simulated before validating the request")

    monkeypatch.setattr(cal, "simulate_features", boom)


def _two_runs(tmp_path, **kwargs):
    runs = [{"run_id": "a", "force_n": 1.0}, {"run_id": "b", "force_n": 2.0}]
    return write_session(tmp_path, runs, sample_rate_hz=8000.0, duration_s=0.1, **kwargs)


@pytest.mark.parametrize(
    ("options", "rule"),
    [
        ({"seed": -1}, r"seed \(--seed\): must be an integer >= 0"),
        ({"budget": math.inf}, r"budget \(--budget\): must be a finite number from 0.05"),
        ({"budget": 0.0}, r"budget \(--budget\): must be a finite number from 0.05"),
        ({"sample_rate_hz": math.inf}, r"--model-rate-hz\): must be a finite number > 0"),
        ({"sample_rate_hz": 3e6}, r"--model-rate-hz\): .*at most 2e\+06 Hz"),
        ({"workers": "0"}, r"workers \(--workers\): must be an integer >= 0"),
        ({"workers": 1.5}, r"workers \(--workers\): must be an integer >= 0"),
    ],
)
def test_bad_options_are_refused_before_any_work(tmp_path, monkeypatch, options, rule):
    from playmap.diagnose import diagnose

    folder = _two_runs(tmp_path)
    _no_simulation(monkeypatch)
    with pytest.raises(InputError, match=rule):
        diagnose(folder, tmp_path / "r.json", **{"workers": 0, **options})
    assert not (tmp_path / "r.json").exists()


def test_a_session_of_one_run_is_refused(tmp_path, monkeypatch):
    from playmap.diagnose import diagnose

    folder = write_session(tmp_path, [{"run_id": "a"}], sample_rate_hz=8000.0, duration_s=0.1)
    _no_simulation(monkeypatch)
    with pytest.raises(InputError, match=r"runs\.csv: diagnose needs at least 2 runs.* has 1"):
        diagnose(folder, tmp_path / "r.json", workers=0)


@pytest.mark.parametrize(
    ("run", "rule"),
    [
        # a bow position the model can only resolve above its 2 MHz
        ({"beta": 1e-4}, r"row 2, run 'b', column beta\): beta 0.0001 needs a model rate"),
        # longer than the model's 60 s
        ({"duration_s": 61.0}, r"row 2, run 'b'\): the model cannot .*gesture.duration_s"),
        # shorter than the classifier's steady window of 10 periods (68 ms): the session's rule
        ({"duration_s": 0.06}, r"run 'b'\): signal lasts 60.0 ms, 8.81 periods"),
    ],
)
def test_a_gesture_the_model_cannot_simulate_is_refused_naming_the_run(
    tmp_path, monkeypatch, run, rule
):
    from playmap.diagnose import diagnose
    from playmap.testing import synthetic_helmholtz

    duration = run.pop("duration_s", 0.1)
    samples = synthetic_helmholtz(sample_rate_hz=2000.0, duration_s=duration)
    runs = [{"run_id": "a"}, {"run_id": "b", "samples": samples, "format": "npy", **run}]
    folder = write_session(tmp_path, runs, sample_rate_hz=2000.0, duration_s=0.1)
    _no_simulation(monkeypatch)
    with pytest.raises(InputError, match=rule):
        diagnose(folder, tmp_path / "r.json", workers=0)


def test_outputs_that_would_clash_are_refused_and_nothing_is_overwritten(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from playmap.cli import app
    from playmap.diagnose import diagnose

    folder = _two_runs(tmp_path)
    _no_simulation(monkeypatch)
    config = tmp_path / "improved.toml"
    config.write_text("# an earlier result\n")
    manifest = (folder / "runs.csv").read_text()
    (tmp_path / "folder").mkdir()
    cases = [
        (tmp_path / "r.md", None, "summary and report would both be written"),
        (tmp_path / "folder", None, "is an existing folder"),
        (folder / "runs.csv", None, "would overwrite a session file"),
        (tmp_path / "r.json", tmp_path / "r.md", "config and summary would both be written"),
        (tmp_path / "r.json", tmp_path / "folder", r"out_config \(--out-config\): config path"),
        (config / "r.json", config, "lies below a file"),
    ]
    for report, out_config, rule in cases:
        with pytest.raises(InputError, match=rule):
            diagnose(folder, report, out_config=out_config, workers=0)
    assert config.read_text() == "# an earlier result\n"
    assert (folder / "runs.csv").read_text() == manifest
    args = ["diagnose", str(folder), "--report", str(tmp_path / "r.md")]
    args += ["--out-config", str(config), "--overwrite"]  # the config exists: a clash all the same
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and "give it a .json name" in result.output
    assert config.read_text() == "# an earlier result\n"
    assert not (tmp_path / "r.md").exists()


def test_f0_and_z0_can_be_given_where_instrument_toml_has_none(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from playmap.cli import app
    from playmap.diagnose import diagnose

    folder = _two_runs(tmp_path, instrument=None)
    _no_simulation(monkeypatch)
    with pytest.raises(InputError, match=r"does not exist, so f0_hz is not given.*--f0-hz"):
        diagnose(folder, tmp_path / "r.json", workers=0)
    # with both values the session is read and the work starts (here: the simulation stub)
    with pytest.raises(AssertionError, match="simulated before validating"):
        diagnose(folder, tmp_path / "r.json", workers=0, f0_hz=146.8, z0_kg_s=0.55)
    args = ["diagnose", str(folder), "--report", str(tmp_path / "r.json"), "--f0-hz", "-1"]
    args += ["--z0-kg-s", "0.55"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and "f0_hz must be a finite number > 0" in result.output


def test_f0_and_z0_on_the_command_line_win_over_instrument_toml_with_a_note(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import playmap.diagnose as dg
    from playmap.cli import app

    folder = _two_runs(tmp_path)  # instrument.toml: f0_hz = 146.8, z0_kg_s = 0.55
    seen = {}

    def stop(rcfg, session):
        seen["f0_z0"] = (session.f0_hz, session.z0_kg_s)
        raise AssertionError("stopped after reading the session")

    monkeypatch.setattr(dg, "_with_known_sensor", stop)
    args = ["diagnose", str(folder), "--report", str(tmp_path / "r.json")]
    result = CliRunner().invoke(app, [*args, "--f0-hz", "150", "--z0-kg-s", "0.55"])
    assert seen.get("f0_z0") == (150.0, 0.55), result.output
    notes = [line for line in result.stderr.splitlines() if "overrides" in line]
    assert notes == ["playmap: --f0-hz 150 overrides instrument.toml's string.f0_hz = 146.8"]


@pytest.mark.parametrize("existing", ["r.json", "r.md", "r-regimes.png", "improved.toml"])
def test_an_existing_output_is_refused_before_any_work_unless_overwrite(
    tmp_path, monkeypatch, existing
):
    from typer.testing import CliRunner

    from playmap.cli import app

    folder = _two_runs(tmp_path)
    _no_simulation(monkeypatch)
    (tmp_path / existing).write_text("precious")
    args = ["diagnose", str(folder), "--report", str(tmp_path / "r.json")]
    args += ["--out-config", str(tmp_path / "improved.toml"), "--workers", "0"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    (line,) = result.stderr.splitlines()
    assert f"{str(tmp_path / existing)!r} exists; pass --overwrite to replace it" in line
    assert (tmp_path / existing).read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["session", existing])
    # with --overwrite the work starts (here: the simulation stub)
    result = CliRunner().invoke(app, [*args, "--overwrite"])
    assert result.exit_code == 1 and "simulated before validating" in result.stderr


def test_folds_below_two_are_refused_before_any_simulation(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import playmap.diagnose.calibrate as cal
    from playmap.cli import app
    from playmap.diagnose import diagnose

    folder = write_session(tmp_path, [{"run_id": "a"}], sample_rate_hz=8000.0, duration_s=0.1)

    def boom(*args, **kwargs):
        raise AssertionError("simulated before checking the folds")

    monkeypatch.setattr(cal, "simulate_features", boom)
    for folds in (1, 0, 2.5):
        with pytest.raises(InputError, match="folds: must be an integer, 2 or more"):
            diagnose(folder, tmp_path / "r.json", workers=0, folds=folds)
    args = ["diagnose", str(folder), "--report", str(tmp_path / "r.json"), "--folds", "1"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and "--folds" in result.output
    assert not (tmp_path / "r.json").exists()


@pytest.mark.parametrize(
    ("table", "rule"),
    [
        ("cutoff_hz = -5000.0", "cutoff_hz must be a finite number > 0"),
        ("cutoff_hz = 3000.0\norder = 0", "order must"),
        ("order = 2", "needs cutoff_hz"),
        # the recordings are at 8 kHz: a roll-off above 4 kHz was never recorded
        ("cutoff_hz = 1e6", r"cutoff_hz must lie between f0 \(146.8 Hz\) and half .* \(4000 Hz\)"),
        ("cutoff_hz = 100.0", "cutoff_hz must lie between"),
        ('mains_hum = "yes"', "mains_hum must be true or false"),
        (None, "must be a table"),
    ],
)
def test_a_bad_sensor_table_is_refused_before_any_simulation(tmp_path, monkeypatch, table, rule):
    import playmap.diagnose.calibrate as cal
    from playmap.diagnose import diagnose

    folder = write_session(tmp_path, [{"run_id": "a"}], sample_rate_hz=8000.0, duration_s=0.1)
    toml = folder / "instrument.toml"
    if table is None:  # a sensor key that is not a table
        toml.write_text("sensor = 5\n" + toml.read_text())
    else:
        toml.write_text(toml.read_text() + f"\n[sensor]\n{table}\n")

    def boom(*args, **kwargs):
        raise AssertionError("simulated before validating the session")

    monkeypatch.setattr(cal, "simulate_features", boom)
    with pytest.raises(InputError, match=rf"instrument\.toml: \[sensor\] {rule}"):
        diagnose(folder, tmp_path / "r.json", workers=0)
    assert not (tmp_path / "r.json").exists()


def test_a_session_may_say_its_recordings_carry_mains_hum(tmp_path, monkeypatch):
    """``[sensor] mains_hum = true`` alone (no roll-off declared) is accepted, and turns the
    hum removal on for the recordings' features."""
    import playmap.diagnose as diag
    import playmap.diagnose.calibrate as cal
    from playmap.diagnose import diagnose

    folder = _two_runs(tmp_path)
    toml = folder / "instrument.toml"
    toml.write_text(toml.read_text() + "\n[sensor]\nmains_hum = true\n")
    seen = []
    real = diag.extract_features

    def spy(*args, **kwargs):
        seen.append(args[-1].remove_mains_hum)
        return real(*args, **kwargs)

    def boom(*args, **kwargs):
        raise AssertionError("simulated before validating the session")

    monkeypatch.setattr(diag, "extract_features", spy)
    monkeypatch.setattr(cal, "simulate_features", boom)
    with pytest.raises(AssertionError, match="simulated before validating"):
        diagnose(folder, tmp_path / "r.json", workers=0)
    assert seen == [True, True]


def test_declared_losses_set_the_nominal_model_and_bad_ones_are_refused_first(
    tmp_path, monkeypatch
):
    import playmap.diagnose.calibrate as cal
    from playmap.diagnose import _nominal_string, diagnose
    from playmap.io.session import read_session

    folder = write_session(tmp_path, [{"run_id": "a"}], sample_rate_hz=8000.0, duration_s=0.1)
    toml = folder / "instrument.toml"
    plain = toml.read_text()
    string = _nominal_string(read_session(folder))
    assert set(string) == {"f0_hz", "z0_kg_s"}  # nothing declared: the model's defaults
    toml.write_text(plain.replace("[string]", "[string]\nq_first = 350.0\nq_ref = 90.0"))
    string = _nominal_string(read_session(folder))
    assert (string["q_first"], string["q_ref"]) == (350.0, 90.0)
    toml.write_text(plain.replace("[string]", "[string]\nrigid_at_dc = true"))
    assert _nominal_string(read_session(folder))["rigid_at_dc"] is True

    def boom(*args, **kwargs):
        raise AssertionError("simulated before validating the session")

    monkeypatch.setattr(cal, "simulate_features", boom)
    for bad, rule in (
        ("q_first = -1.0", "q_first must be a finite number > 0"),
        ("q_first = 500.0\nq_ref = 10000.0", "q_ref is 10000; with q_first = 500 it must lie"),
        ("rigid_at_dc = 1", "rigid_at_dc must be true or false, got 1"),
    ):
        toml.write_text(plain.replace("[string]", f"[string]\n{bad}"))
        with pytest.raises(InputError, match=rf"instrument\.toml: \[string\] {rule}"):
            diagnose(folder, tmp_path / "r.json", workers=0)
        assert not (tmp_path / "r.json").exists()


def test_a_model_rate_too_coarse_for_the_bow_position_is_refused_first(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import playmap.diagnose.calibrate as cal
    from playmap.cli import app

    runs = [{"run_id": "a", "beta": 0.05}, {"run_id": "b", "beta": 0.1}]
    folder = write_session(tmp_path, runs, sample_rate_hz=8000.0, duration_s=0.1)

    def boom(*args, **kwargs):
        raise AssertionError("simulated before validating the model rate")

    monkeypatch.setattr(cal, "simulate_features", boom)
    report = tmp_path / "r.json"
    f0_hz = 146.8  # the session helper's instrument
    coarse_hz = 3.9 * f0_hz / 0.05  # a bow-bridge round trip of 3.9 samples at beta 0.05
    result = CliRunner().invoke(
        app,
        ["diagnose", str(folder), "--report", str(report), "--model-rate-hz", f"{coarse_hz}"],
    )
    assert result.exit_code == 2
    assert "--model-rate-hz" in result.output
    assert f"needs at least {4.0 * f0_hz / 0.05:.0f} Hz" in result.output
    assert "Traceback" not in result.output
    assert not report.exists()


def test_the_default_model_rate_is_finer_than_common_recordings():
    from playmap.diagnose import _model_rate

    f0_hz = 146.8
    assert _model_rate([44100.0] * 3 + [48000.0], [0.1], f0_hz) == 88200.0  # the common rate
    assert _model_rate([48000.0], [0.1], f0_hz) == 96000.0
    assert _model_rate([96000.0], [0.1], f0_hz) == 96000.0  # already fine enough
    assert _model_rate([22050.0], [0.1], f0_hz) == 88200.0
    # a bow position so near the bridge that 88.2 kHz gives a round trip under 4 samples
    beta = 3.0 * f0_hz / 88200.0
    fs = _model_rate([44100.0], [beta, 0.1], f0_hz)
    assert fs == 176400.0 and beta * fs / f0_hz >= 4.0


def test_cli_help_lists_the_diagnose_options():
    from typer.testing import CliRunner

    from playmap.cli import app

    result = CliRunner().invoke(app, ["diagnose", "--help"])
    assert result.exit_code == 0
    for option in ("--report", "--out-config", "--workers", "--scheduler", "--model-rate-hz"):
        assert option in result.output


def test_cli_refuses_a_bad_session_with_exit_code_2(tmp_path):
    from typer.testing import CliRunner

    from playmap.cli import app

    folder = write_session(tmp_path, [{"run_id": "a"}], sample_rate_hz=8000.0, duration_s=0.1)
    (folder / "runs.csv").write_text("run_id,file\na,signals/a.wav\n")
    result = CliRunner().invoke(
        app, ["diagnose", str(folder), "--report", str(tmp_path / "r.json")]
    )
    assert result.exit_code == 2
    assert "force_n" in result.output
    assert not (tmp_path / "r.json").exists()


def _result(effect: str, losses) -> object:
    from playmap.config import SimConfig
    from playmap.diagnose.search import CandidateResult

    losses = np.asarray(losses, dtype=float)
    return CandidateResult(
        effect=effect,
        params={},
        base_params={},
        error_after=float(losses.mean()),
        error_fit=float(losses.mean()),
        error_train=float(losses.mean()),
        improvement=0.0,
        improvement_se=0.0,
        run_losses=losses,
        components=np.zeros((losses.size, 6)),
        config=SimConfig(),
        evaluations=0,
    )


def test_decision_names_the_best_and_the_candidates_it_cannot_be_told_from():
    import dataclasses as dc

    from playmap.diagnose.search import NoiseSpread, _bootstrap_se, decide

    rng = np.random.default_rng(3)
    base = 0.3 + 0.02 * rng.standard_normal(24)
    noise = NoiseSpread(0.005, 2e-3, (), np.zeros(24))

    def scored(effect, losses):
        r = _result(effect, losses)
        d = base - r.run_losses
        return dc.replace(r, improvement=float(d.mean()), improvement_se=_bootstrap_se(d, 0))

    clear = scored("torsion", base - 0.10 + 0.01 * rng.standard_normal(24))
    twin = scored("bow_hair_compliance", clear.run_losses + 0.002 * rng.standard_normal(24))
    weak = scored("thermal", base - 0.02 + 0.01 * rng.standard_normal(24))
    worse = scored("bending_stiffness", base + 0.01)

    verdict = decide([weak, clear, worse], noise)
    assert verdict.best_effect == "torsion" and verdict.indistinguishable == ()
    assert verdict.ranking[0] == "torsion" and verdict.ranking[-1] == "bending_stiffness"
    both = decide([clear, twin, weak], noise)
    assert both.best_effect in ("torsion", "bow_hair_compliance")
    assert set(both.indistinguishable) == {"torsion", "bow_hair_compliance"} - {both.best_effect}
    assert "not distinguishable" in both.reason
    # nothing clears the spread expected from noise: none
    tiny = scored("contact_growth", base - 0.002 + 0.03 * rng.standard_normal(24))
    assert decide([tiny, worse], noise).best_effect == "none"


class _FrictionOnlyEvaluator:
    """A stand-in evaluator whose every run's loss is |mu_s - 1|: only friction matters."""

    n_runs = 6
    take_clusters = None  # every run its own gesture

    def __init__(self) -> None:
        from playmap.diagnose.residual import weight_vector

        self.simulations = 0
        self.weights = weight_vector()

    def key_for(self, space, base, u):
        return (space.name, tuple(np.round(np.asarray(u, dtype=float), 10)))

    def components(self, key, config, runs):
        self.simulations += len(runs)
        return np.full((len(runs), 6), abs(config.friction.mu_s - 1.0))

    def losses(self, key, config, runs):
        return self.components(key, config, runs).mean(axis=1)


def test_the_base_model_gets_the_friction_any_candidate_found():
    """A candidate that wins only by better friction (its effect does nothing) loses its
    improvement once the base model is offered that friction, chosen on training runs."""
    import types

    from playmap.diagnose.search import rescore, transfer_base

    ev = _FrictionOnlyEvaluator()
    calibration = types.SimpleNamespace(config=sim_config({"friction.mu_s": 0.8}))
    folds = [np.array([0, 3]), np.array([1, 4]), np.array([2, 5])]
    friction = {"mu_d_over_mu_s": 0.4, "v0_m_s": 0.12}

    def fitted(effect, mu_s, extra=()):
        r = _result(effect, np.full(6, abs(mu_s - 1.0)))
        params = [{"mu_s": mu_s, **friction, **dict(extra)} for _ in folds]
        return dataclasses.replace(r, fold_params=params)

    base = fitted("none", 0.8)
    lucky = fitted("bow_hair_compliance", 0.97, {"stiffness_n_m": 4.8e5})
    worse = fitted("torsion", 0.5, {"impedance_ratio": 3.0})
    reference = np.full(6, 0.2)
    moved = transfer_base(ev, calibration, folds, base, [worse, lucky], reference)
    np.testing.assert_allclose(moved.run_losses, 0.03, atol=1e-12)
    assert [p["mu_s"] for p in moved.fold_params] == pytest.approx([0.97] * 3)
    assert moved.improvement == pytest.approx(0.17)
    assert rescore(lucky, moved.run_losses, 0).improvement == pytest.approx(0.0, abs=1e-12)
    assert rescore(worse, moved.run_losses, 0).improvement == pytest.approx(-0.47)
    # a base fit that is already the best keeps its own friction
    kept = transfer_base(ev, calibration, folds, lucky, [base, worse], reference)
    assert [p["mu_s"] for p in kept.fold_params] == pytest.approx([0.97] * 3)


def test_the_base_model_keeps_its_own_friction_against_gains_within_the_noise():
    """A candidate's friction replaces the base model's fold fit only where it fits the
    training runs better by more than the tolerance (the error's spread under tiny friction
    perturbations): picking the least of several draws of sensitive dependence would make
    the base model worse on held-out runs, not better."""
    import types

    from playmap.diagnose.search import transfer_base

    ev = _FrictionOnlyEvaluator()
    calibration = types.SimpleNamespace(config=sim_config({"friction.mu_s": 0.8}))
    folds = [np.array([0, 3]), np.array([1, 4]), np.array([2, 5])]
    friction = {"mu_d_over_mu_s": 0.4, "v0_m_s": 0.12}

    def fitted(effect, mu_s):
        r = _result(effect, np.full(6, abs(mu_s - 1.0)))
        return dataclasses.replace(r, fold_params=[{"mu_s": mu_s, **friction} for _ in folds])

    base = fitted("none", 0.8)
    reference = np.full(6, 0.2)
    near, far = fitted("thermal", 0.82), fitted("torsion", 0.97)  # gains 0.02 and 0.17
    kept = transfer_base(ev, calibration, folds, base, [near], reference, tolerance=0.05)
    assert [p["mu_s"] for p in kept.fold_params] == pytest.approx([0.8] * 3)
    taken = transfer_base(ev, calibration, folds, base, [near], reference, tolerance=0.01)
    assert [p["mu_s"] for p in taken.fold_params] == pytest.approx([0.82] * 3)
    moved = transfer_base(ev, calibration, folds, base, [near, far], reference, tolerance=0.05)
    assert [p["mu_s"] for p in moved.fold_params] == pytest.approx([0.97] * 3)


class _RuggedFrictionEvaluator(_FrictionOnlyEvaluator):
    """Every run's loss a pseudo-random function of the friction alone, the effects doing
    nothing: a fold fit that moves from its start fits its training runs better and its
    held-out runs no better, as on a rugged landscape fitted to few runs."""

    n_runs = 9

    def key_for(self, space, base, u, tag=None):
        return (space.name, tuple(np.round(np.asarray(u, dtype=float), 10)))

    def prefetch(self, models, runs):
        pass

    def space_objective(self, space, base, runs, component_weights=None):
        from playmap.diagnose.calibrate import Evaluator

        return Evaluator.space_objective(self, space, base, runs, component_weights)

    def components(self, key, config, runs):
        self.simulations += len(runs)
        f = config.friction
        h = [math.sin(1e4 * f.mu_s + 7e3 * f.mu_d + 3e4 * f.v0_m_s + 11.0 * r) for r in runs]
        loss = [43758.5453 * x - math.floor(43758.5453 * x) for x in h]
        return np.repeat(np.array(loss)[:, None], 6, axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_candidate_whose_effect_does_nothing_never_beats_the_base_model(seed):
    """A candidate's fold fit is never worse on its training runs than the base model's fit
    of that fold with the effect hardly there. Its search starts from the calibration, fitted
    on all runs (held-out ones too): a fit that stayed there while the base model moved would
    win on held-out runs by that knowledge alone, so an effect that does nothing could win."""
    from playmap.diagnose.calibrate import Calibration
    from playmap.diagnose.search import (
        BASE_CANDIDATE,
        CANDIDATES,
        rescore,
        transfer_base,
        try_candidate,
    )

    ev = _RuggedFrictionEvaluator()
    friction = {"friction.mu_s": 0.9, "friction.mu_d": 0.3, "friction.v0_m_s": 0.1}
    calibration = Calibration(
        config=sim_config(friction),
        params={"mu_s": 0.9, "mu_d_over_mu_s": 1.0 / 3.0, "v0_m_s": 0.1},
        error_nominal=1.0,
        error=0.5,
        evaluations=0,
    )
    folds = [np.arange(k, 9, 3) for k in range(3)]
    reference = ev.losses(None, calibration.config, tuple(range(9)))
    settings = {"seed": seed, "popsize": 2, "maxiter": 2}
    base = try_candidate(ev, BASE_CANDIDATE, calibration, folds, reference, **settings)
    for name in ("bending_stiffness", "thermal"):  # thermal: the staged transient start too
        noop = next(c for c in CANDIDATES if c.name == name)
        fit = try_candidate(
            ev, noop, calibration, folds, base.run_losses, base_folds=base.fold_params, **settings
        )
        assert fit.error_train <= base.error_train + 1e-12
        moved = transfer_base(ev, calibration, folds, base, [fit], reference)
        assert rescore(fit, moved.run_losses, seed).improvement <= 1e-12


def test_the_reported_calibration_is_the_best_base_friction_the_search_found():
    """A calibration stuck far from the friction that a fold fit found (contact growth pushes
    its first stage to the mu_s bound) is replaced in the report by that friction, with a
    stage line saying so; a calibration that is already the best is kept as it is."""
    from playmap.diagnose.calibrate import Calibration
    from playmap.diagnose.search import refine_calibration

    ev = _FrictionOnlyEvaluator()
    stuck = Calibration(
        config=sim_config({"friction.mu_s": 2.5}),
        params={"mu_s": 2.5},
        error_nominal=0.9,
        error=1.5,
        evaluations=10,
        stages=["stage 2: error 1.5000"],
    )
    friction = {"mu_d_over_mu_s": 0.4, "v0_m_s": 0.12}
    base = dataclasses.replace(
        _result("none", np.full(6, 0.1)),
        fold_params=[{"mu_s": m, **friction} for m in (1.3, 1.05, 0.6)],
    )
    refined = refine_calibration(ev, stuck, base)
    assert refined.config.friction.mu_s == pytest.approx(1.05)
    assert refined.config.friction.mu_d == pytest.approx(0.42)
    assert refined.error == pytest.approx(0.05)
    assert refined.params["mu_d"] == pytest.approx(0.42)
    assert refined.error_nominal == 0.9 and refined.stages[0] == stuck.stages[0]
    assert "fold 2" in refined.stages[-1] and "0.0500" in refined.stages[-1]
    good = dataclasses.replace(stuck, config=sim_config({"friction.mu_s": 1.01}), error=0.01)
    assert refine_calibration(ev, good, base) is good


def test_a_none_verdict_says_how_many_runs_would_resolve_the_leading_candidate():
    import dataclasses as dc

    from playmap.diagnose.search import NoiseSpread, _bootstrap_se, decide

    rng = np.random.default_rng(5)
    n = 16
    base = 0.3 + 0.02 * rng.standard_normal(n)
    noise = NoiseSpread(0.002, 2e-3, (), np.zeros(n))

    def scored(effect, base_losses, losses):
        r = _result(effect, losses)
        d = base_losses - r.run_losses
        return dc.replace(r, improvement=float(d.mean()), improvement_se=_bootstrap_se(d, 0))

    z = rng.standard_normal(n)
    gain = 0.025 + 0.08 * (z - z.mean()) / z.std()  # a real but noisy improvement
    weak = scored("bow_hair_compliance", base, base - gain)
    verdict = decide([weak], noise)
    assert verdict.best_effect == "none"
    needed = verdict.runs_to_resolve
    assert needed is not None and needed > n
    assert f"about {needed} runs" in verdict.reason
    # the same runs, repeated until the session has that many, do clear the threshold
    reps = math.ceil(needed / n) + 1
    big_base, big_gain = np.tile(base, reps), np.tile(gain, reps)
    big = decide([scored("bow_hair_compliance", big_base, big_base - big_gain)], noise)
    assert big.best_effect == "bow_hair_compliance"
    # no estimate when the leader does not improve, or only below the fixed floor
    flat = scored("thermal", base, base - 0.005 + 0.001 * rng.standard_normal(n))
    assert decide([flat], noise).runs_to_resolve is None


def test_folds_span_the_session():
    from playmap.diagnose.calibrate import GestureSpec
    from playmap.diagnose.search import make_folds

    specs = [
        GestureSpec(f, BETA, BOW_SPEED_M_S, a, DURATION_S) for f in FORCES_N for a in ACCELS_M_S2
    ]
    folds = make_folds([g.fold_key() for g in specs], 3, seed=0)
    assert sorted(np.concatenate(folds).tolist()) == list(range(len(specs)))
    for fold in folds:
        # every fold spans the accelerations and the forces
        assert len({specs[i].accel_m_s2 for i in fold}) >= 2
        assert len({specs[i].force_n for i in fold}) >= 2


def test_takes_of_one_gesture_are_held_out_together_and_resampled_together():
    from playmap.diagnose.search import _bootstrap_se, make_folds

    # three takes of each of 8 gestures, in recording order
    gestures = [(a, f) for f in (0.3, 0.7) for a in (0.5, 1.0, 2.0, 4.0) for _take in range(3)]
    folds = make_folds(gestures, 3, seed=0)
    assert sorted(np.concatenate(folds).tolist()) == list(range(len(gestures)))
    for fold in folds:
        held = {gestures[i] for i in fold}
        # no take is scored by a model fitted on one of its twins
        assert all(gestures[j] not in held for j in range(len(gestures)) if j not in fold)
    # one gesture only: its takes are split, or nothing could be held out
    assert all(f.size for f in make_folds([(1.0, 0.5)] * 6, 3, seed=0))

    # paired takes carry the same loss difference: resampled one by one, the standard error
    # would count each gesture twice; resampled by gesture it is sqrt(2) larger
    d = np.repeat(np.random.default_rng(1).normal(0.02, 0.05, 40), 2)
    per_run = _bootstrap_se(d, 0)
    per_gesture = _bootstrap_se(d, 0, clusters=np.repeat(np.arange(40), 2))
    assert per_gesture / per_run == pytest.approx(math.sqrt(2), rel=0.15)
    # singleton clusters are the plain bootstrap
    assert _bootstrap_se(d, 0, clusters=np.arange(d.size)) == per_run


# --------------------------------------------------------------------------------------------
# Naming the hidden effect (slow: one diagnosis per session)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def diagnoses(tmp_path_factory) -> dict:
    """Lazily diagnose each test session once (shared by the tests below)."""
    cache: dict = {}

    def get(effect: str):
        if effect not in cache:
            from playmap.diagnose import diagnose

            root = tmp_path_factory.mktemp(f"s{len(cache)}")
            folder = make_session(root, effect)
            report = diagnose(
                folder,
                root / "out" / "report.json",
                out_config=root / "out" / "improved.toml",
                workers=2,  # a local Dask cluster: the results equal a serial run's
            )
            cache[effect] = (folder, root / "out", report)
        return cache[effect]

    return get


@pytest.mark.slow
@pytest.mark.parametrize("effect", list(MACHINE_EFFECTS))
def test_diagnose_names_the_hidden_effect(diagnoses, effect):
    folder, out, report = diagnoses(effect)
    # nothing in the folder names the effect
    names = ("torsion", "thermal", "contact", "hair", "bending")
    text = " ".join(p.name for p in folder.rglob("*")) + (folder / "runs.csv").read_text()
    text += (folder / "instrument.toml").read_text()
    assert not any(n in text for n in names)

    data = json.loads((out / "report.json").read_text())
    for key in (
        "metric",
        "error_before",
        "best_effect",
        "effect_params",
        "error_after",
        "candidates",
        "components",
    ):
        assert key in data
    assert data["best_effect"] == report.best_effect
    assert {c["effect"] for c in data["candidates"]} == {
        "torsion",
        "thermal",
        "contact_growth",
        "bow_hair_compliance",
        "bending_stiffness",
    }
    for c in data["candidates"]:
        assert 0.0 <= c["error_after"] <= 1.0
    # calibration first: the calibrated base beats the nominal model (friction unlike defaults)
    assert data["error_before"] < data["error_nominal"]
    expected = effect
    assert data["best_effect"] == expected, data["decision"]
    # the machine's Q and sensor are not in instrument.toml: a loss-like or sensor-like verdict
    # says what it rests on
    assert bool(data["caveats"]) == (expected in ("torsion", "bow_hair_compliance", "thermal"))
    if expected == "none":
        assert data["error_after"] == data["error_before"]
        assert data["effect_params"] == {}
        # with nothing hidden, the reported base model is the machine's friction (the
        # calibration, or a fold fit's friction where that fits all runs better)
        fitted = data["calibration"]["params"]
        for name in ("mu_s", "mu_d", "v0_m_s"):
            assert fitted[name] == pytest.approx(MACHINE_FRICTION[f"friction.{name}"], rel=0.05)
    else:
        assert data["error_after"] < data["error_before"]
        chosen = next(c for c in data["candidates"] if c["effect"] == expected)
        assert chosen["error_after"] == pytest.approx(data["error_after"])
        assert chosen["improvement"] > data["noise"]["threshold"]
        assert set(data["effect_params"]) == set(chosen["params"])
        assert data["removed_components"], "the trace names the components the effect removed"


@pytest.mark.slow
def test_report_files_figures_and_improved_config(diagnoses):
    from playmap.plot.diagnosis import draw_diagnosis

    _folder, out, report = diagnoses("torsion")
    summary = (out / "report.md").read_text()
    assert summary.startswith("# Diagnosis")
    # every gesture of the test sessions is recorded once: no takes, so no floor, and the
    # summary says how to measure it
    assert json.loads((out / "report.json").read_text())["noise"]["takes_floor"] is None
    assert "own floor: not measured" in summary
    paths = draw_diagnosis(report)
    for path in paths.values():
        assert path.exists() and path.stat().st_size > 1000
    sweep = load_sweep_config(out / "improved.toml")
    assert {a.name for a in sweep.axes} == {"force", "beta"}
    if report.best_effect != "none":
        assert getattr(sweep.sim.effects, report.best_effect).enabled
    assert sweep.sim.friction.mu_s == pytest.approx(report.base_params["mu_s"])


@pytest.mark.slow
def test_cli_writes_report_summary_figures_and_config(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import playmap.cli.diagnose
    from playmap.cli import app

    # the runner's stderr is no terminal: draw the bars as on one
    monkeypatch.setattr(playmap.cli.diagnose, "progress_enabled", lambda quiet: not quiet)

    folder = make_session(tmp_path, "none", forces=(0.45, 1.1), accels=(1.0, 4.0))
    toml = folder / "instrument.toml"  # the session declares its sensor (the one it used)
    toml.write_text(toml.read_text() + "\n[sensor]\ncutoff_hz = 6000.0\norder = 2\n")
    # and a string Q other than the model's default 500, which the base model must then use
    toml.write_text(toml.read_text().replace("[string]", "[string]\nq_first = 450.0", 1))
    report = tmp_path / "out" / "r.json"
    config = tmp_path / "out" / "improved.toml"
    result = CliRunner().invoke(
        app,
        [
            "diagnose",
            str(folder),
            "--report",
            str(report),
            "--out-config",
            str(config),
            "--workers",
            "0",
            "--budget",
            "0.2",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "best effect:" in result.output
    # a line and a progress bar per stage, each bar completed
    for stage in range(1, 8):
        assert f"diagnose: [{stage}/7]" in result.output
    for bar in ("classify", "calibrate", "noise", "search", "report"):
        assert re.search(rf"diagnose {bar} \[#{{24}}\] (\d+)/\1 ", result.output), bar
    data = json.loads(report.read_text())
    assert data["best_effect"] in {
        "none",
        "torsion",
        "thermal",
        "contact_growth",
        "bow_hair_compliance",
        "bending_stiffness",
    }
    for name in ("r.md", "r-waveforms.png", "r-regimes.png", "r-residuals.png"):
        assert (report.parent / name).exists(), name
    # the report simulates each run before and after; after a `none` verdict both are one
    # model, simulated once
    done = re.search(r"diagnose report \[#{24}\] (\d+)/", result.output)
    models = 1 if data["best_effect"] == "none" else 2
    assert int(done.group(1)) == models * len(data["runs"])
    assert load_sweep_config(config).shape == (16, 8)
    # the declared sensor was applied to the simulated steady shapes, and the report says so
    assert data["settings"]["sensor_rolloff_hz"] == {"before": 6000.0, "after": 6000.0}
    assert data["weights"]["sensor_rolloff"]["cutoff_hz"] == 6000.0
    assert "Sensor roll-off applied" in (report.parent / "r.md").read_text()
    # the declared losses set the base model, the improved config and the summary
    losses = data["settings"]["nominal_losses"]
    assert (losses["q_first"], losses["from_instrument_toml"]) == (450.0, ["q_first"])
    assert load_sweep_config(config).sim.string.q_first == 450.0
    assert "from instrument.toml (q_first)" in (report.parent / "r.md").read_text()


@pytest.mark.slow
@pytest.mark.integration
def test_diagnose_on_an_existing_cluster_equals_the_serial_diagnosis(tmp_path):
    from playmap import executor
    from playmap.diagnose import diagnose

    folder = make_session(tmp_path, "none", forces=(0.45, 1.1), accels=(4.0,))
    serial = diagnose(folder, tmp_path / "serial.json", workers=0, budget=0.05)
    with executor.open_client(workers=2) as client:
        from distributed import get_task_stream

        address = client.scheduler.address
        with get_task_stream(client) as stream:
            remote = diagnose(
                folder, tmp_path / "remote.json", workers=0, scheduler=address, budget=0.05
            )
    # the cluster's workers ran the simulations (workers=0 alone would compute here)
    assert any("simulate_features" in str(task["key"]) for task in stream.data)
    assert remote.settings["scheduler"] == address
    assert remote.settings["run_simulations"] == serial.settings["run_simulations"] > 0
    assert remote.best_effect == serial.best_effect
    assert remote.error_before == serial.error_before
    assert [c["error_after"] for c in remote.candidates] == [
        c["error_after"] for c in serial.candidates
    ]


def test_close_the_loop_pipeline_runs_pruned(tmp_path):
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "pipelines" / "close_the_loop.py"
    spec = importlib.util.spec_from_file_location("close_the_loop", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    # the two gestures at 0.45 N are each recorded twice (takes differing in their noise)
    folder = make_session(tmp_path, "none", forces=(0.45, 0.45, 1.1), accels=(1.0, 4.0))
    written = module.main(folder, tmp_path / "loop", prune=2)
    for name in ("report", "config", "improved_map", "measured_map", "figure_regimes"):
        assert written[name].exists(), name
    assert written["comparison"].stat().st_size > 10_000  # the runs drawn on the model's map
    data = json.loads(written["report"].read_text())
    floor = data["noise"]["takes_floor"]
    assert (floor["pairs"], floor["gestures"]) == (2, 2)
    assert 0.0 <= floor["error"] < data["error_before"]
    assert floor["excess_before"] == pytest.approx(data["error_before"] - floor["error"])


class _NominalIsBestEvaluator(_FrictionOnlyEvaluator):
    """Every run's loss is the distance of the friction from the nominal (default) one."""

    base = None  # set per test

    def losses(self, key, config, runs):
        fr = config.friction
        self.simulations += len(runs)
        miss = abs(fr.mu_s - 0.8) + abs(fr.mu_d / fr.mu_s - 0.375) + abs(fr.v0_m_s - 0.2)
        return np.full(len(runs), miss)

    def space_objective(self, space, base, runs, component_weights=None):
        def objective(u):
            return float(np.mean(self.losses(None, space.config(base, u), runs)))

        return objective, lambda fn, points: [fn(u) for u in points]


def test_a_calibration_never_ends_worse_than_the_nominal_model():
    """A short search can end worse than where it began (seen at --budget 0.05 on a session of
    the nominal model itself): the nominal model is then kept, and the stages say so."""
    from playmap.diagnose.calibrate import calibrate_base

    ev = _NominalIsBestEvaluator()
    ev.base = sim_config({})
    cal = calibrate_base(ev, grid_points=5, popsize=2, maxiter=2)
    assert cal.error == cal.error_nominal < 1e-12
    assert cal.config.friction == ev.base.friction
    assert cal.params["mu_s"] == pytest.approx(0.8) and cal.params["mu_d"] == pytest.approx(0.3)
    assert "nominal model fits better" in cal.stages[-1]


def test_a_fit_at_the_edge_of_its_range_is_flagged():
    from playmap.diagnose.calibrate import Param, ParamSpace
    from playmap.diagnose.search import params_at_bounds

    space = ParamSpace(
        "torsion",
        (
            Param("speed_ratio", "effects.torsion.speed_ratio", 4.0, 8.0),
            Param("q", "effects.torsion.q", 3.0, 300.0, log=True),
        ),
    )
    inside = np.array([6.0, 1.5])
    assert params_at_bounds(space, inside) == []
    at_low = np.array([4.001, np.log10(299.0)])  # 4.001 of 4..8; 299 of 3..300 (log)
    assert params_at_bounds(space, at_low) == ["speed_ratio", "q"]


def test_an_edge_where_the_effect_vanishes_is_told_from_a_limit():
    import types

    from playmap.diagnose.search import CANDIDATES, candidate_space, params_at_weak_end

    calibration = types.SimpleNamespace(params={"mu_s": 0.8, "mu_d_over_mu_s": 0.4, "v0_m_s": 0.1})
    by_name = {c.name: c for c in CANDIDATES}
    growth = by_name["contact_growth"]  # growth 0..1, weak at 0
    space = candidate_space(growth, calibration)
    base = list(space.coords(sim_config())[2:])
    assert params_at_weak_end(growth, space, np.array([0.001, -3.0, *base])) == ["growth"]
    assert params_at_weak_end(growth, space, np.array([0.999, -3.0, *base])) == []  # a limit
    assert params_at_weak_end(growth, space, np.array([0.5, -3.0, *base])) == []
    hair = by_name["bow_hair_compliance"]  # weak at the stiffest, most damped end
    space = candidate_space(hair, calibration)
    stiff = np.array([np.log10(5e5), np.log10(30.0), *base])
    assert params_at_weak_end(hair, space, stiff) == ["stiffness_n_m", "damping_kg_s"]
    soft = np.array([np.log10(5e3), np.log10(30.0), *base])
    assert params_at_weak_end(hair, space, soft) == ["damping_kg_s"]


def _summary_report(**changes):
    from playmap.diagnose.report import Report

    fields = {
        "session": "s",
        "metric": "m",
        "error_nominal": 0.5,
        "error_before": 0.4,
        "error_before_fit": 0.38,
        "error_after": 0.2,
        "best_effect": "torsion",
        "effect_params": {"speed_ratio": 4.001},
        "base_params": {},
        "calibrated_params": {"mu_s": 0.8},
        "candidates": [
            {
                "effect": "torsion",
                "error_after": 0.2,
                "improvement": 0.2,
                "improvement_se": 0.01,
                "params": {"speed_ratio": 4.001, "q": 20.0},
                "at_bounds": ["speed_ratio"],
            }
        ],
        "components_before": {"steady_shape": 0.3, "regime": 0.25},
        "components_after": {"steady_shape": 0.1, "regime": 0.75},
        "removed": [],
        "worsened": [{"component": "regime", "before": 0.25, "after": 0.75}],
        "noise": {},
        "decision": "d",
        "weights": {"weights": {"steady_shape": 0.35, "regime": 0.0}},
        "calibration_stages": [],
        "runs": [],
        "folds": [],
        "timings_s": {},
        "settings": {},
    }
    fields.update(changes)
    return Report(**fields)


def test_the_summary_flags_edge_fits_and_components_the_effect_made_worse():
    text = _summary_report().summary_markdown()
    assert "speed_ratio = 4.001*" in text and "q = 20*" not in text
    assert "at an edge of its search range" in text
    assert "Made worse by the chosen effect: regime (0.250 → 0.750, weight 0" in text
    quiet = _summary_report(worsened=[], candidates=[]).summary_markdown()
    assert "Made worse" not in quiet and "edge of its search range" not in quiet
    assert "vanishes" not in text and "vanishes" not in quiet
    inert = {
        "effect": "contact_growth",
        "error_after": 0.4,
        "improvement": 0.0,
        "improvement_se": 0.0,
        "params": {"growth": 0.0, "time_constant_s": 1e-3},
        "at_bounds": ["growth"],
        "at_weak_end": ["growth"],
    }
    text = _summary_report(candidates=[inert]).summary_markdown()
    assert "growth = 0†" in text and "growth = 0*" not in text
    assert "where the effect vanishes" in text and "edge of its search range:" not in text


@pytest.mark.parametrize(
    ("best", "declared", "warned"),
    [
        ("torsion", [], True),
        ("bow_hair_compliance", ["rigid_at_dc"], True),
        ("torsion", ["q_first", "q_ref"], False),  # a measured Q: nothing to warn of
        ("thermal", [], False),  # does not delay the first slip as a loss does
        ("none", [], False),
    ],
)
def test_a_loss_like_verdict_on_undeclared_losses_carries_a_caveat(best, declared, warned):
    losses = {"q_first": 500.0, "q_ref": 120.0, "q_ref_hz": 2000.0, "rigid_at_dc": False}
    losses["from_instrument_toml"] = declared
    report = _summary_report(best_effect=best, settings={"nominal_losses": losses})
    caveats = report.as_dict()["caveats"]
    assert bool(caveats) is warned
    text = report.summary_markdown()
    assert ("**caveat:**" in text) is warned
    if warned:
        assert "default 500" in caveats[0] and best in caveats[0] and "q_first" in caveats[0]
    # a report that does not say where its losses came from warns of nothing it cannot know
    assert _summary_report(best_effect=best).caveats == []


@pytest.mark.parametrize(
    ("best", "modelled", "warned"),
    [
        ("bow_hair_compliance", False, True),
        ("thermal", False, True),
        ("thermal", True, False),  # a declared (or profiled) sensor: nothing to warn of
        ("torsion", False, False),
        ("none", False, False),
    ],
)
def test_a_sensor_like_verdict_without_a_sensor_carries_a_caveat(best, modelled, warned):
    # a control session of 32 runs, its 6 kHz sensor undeclared, was named hair compliance
    # from the steady shape alone (docs/design/residual-metric.md)
    report = _summary_report(best_effect=best, settings={"sensor_modelled": modelled})
    caveats = report.as_dict()["caveats"]
    assert bool(caveats) is warned
    if warned:
        assert "no sensor roll-off was declared" in caveats[0] and best in caveats[0]
        assert "[sensor]" in caveats[0] and "**caveat:**" in report.summary_markdown()
    assert _summary_report(best_effect=best).caveats == []


def test_a_session_of_one_gesture_or_a_floor_of_one_pair_carries_a_caveat():
    # a black-box user's five takes of one gesture printed "held-out error 0.2449 (in-sample
    # 0.2449)", and one pair of takes was reported as the recordings' floor, without a word
    from playmap.diagnose.report import RunRecord

    def run(i: int, force_n: float) -> RunRecord:
        return RunRecord(f"r{i}", force_n, 0.09, 0.1, 1.0, "helmholtz", "helmholtz",
                         "helmholtz", 0.1, 0.1, {})  # fmt: skip

    floor = {"error": 0.05, "error_se": None, "pairs": 1, "gestures": 1}
    one = _summary_report(runs=[run(i, 1.0) for i in range(5)], noise={"takes_floor": floor})
    caveats = one.as_dict()["caveats"]
    assert len(caveats) == 2
    assert "every run is a take of one gesture" in caveats[0]
    assert "from 1 pair of takes only" in caveats[1]
    assert "1 pair of 1 gesture)" in one.summary_markdown()
    floor = {**floor, "pairs": 3, "gestures": 3}
    many = _summary_report(runs=[run(i, 0.5 + i) for i in range(5)], noise={"takes_floor": floor})
    assert many.caveats == []
    assert "3 pairs of 3 gestures)" in many.summary_markdown()


def test_declared_rigid_ends_have_their_yield_calibrated(tmp_path):
    """``rigid_at_dc = true`` under ``[string]``: the ends hold a static deflection, and how
    far they yield to it and how the loss splits between bridge and nut are fitted with the
    friction (a body's stiffness is not in a session); the report, the summary and the
    improved config carry both."""
    from playmap.config import load_sweep_config
    from playmap.diagnose import diagnose
    from playmap.diagnose.calibrate import BRIDGE_SHARE, END_CORNER

    folder = make_session(tmp_path, "none", forces=(0.45, 1.1), accels=(4.0,))
    toml = folder / "instrument.toml"
    toml.write_text(toml.read_text().replace("[string]", "[string]\nrigid_at_dc = true"))
    config = tmp_path / "improved.toml"
    report = diagnose(folder, tmp_path / "r.json", workers=0, budget=0.05, out_config=config)
    corner = report.calibrated_params["end_corner_f0"]
    share = report.calibrated_params["bridge_loss_share"]
    assert END_CORNER.lo <= corner <= END_CORNER.hi
    assert BRIDGE_SHARE.lo <= share <= BRIDGE_SHARE.hi
    assert report.settings["nominal_losses"]["rigid_at_dc"] is True
    summary = (tmp_path / "r.md").read_text()
    assert "The string's ends hold a static deflection" in summary
    assert "end_corner_f0" in summary and "bridge_loss_share" in summary
    string = load_sweep_config(config).sim.string
    assert string.rigid_at_dc and string.dc_corner_f0 == pytest.approx(corner)
    assert string.bridge_loss_share == pytest.approx(share)


def test_a_regime_that_disagrees_on_two_more_runs_is_made_worse_at_any_session_size():
    from playmap.diagnose import worsened_components
    from playmap.diagnose.residual import COMPONENTS

    def means(**given: float) -> dict[str, float]:
        return {c: given.get(c, 0.1) for c in COMPONENTS}

    def worse(before: dict, after: dict, n: int) -> list[str]:
        return [w["component"] for w in worsened_components(before, after, n)]

    # 1 of 32 runs disagreeing, then 4: the mean rises by 0.094 only, under the 0.1 bar
    before, after = means(regime=1 / 32), means(regime=4 / 32)
    assert worse(before, after, 32) == ["regime"]
    assert worse(before, means(regime=2 / 32), 32) == []  # one more run is not enough
    # at 16 runs two more runs are 0.125, over the bar either way; one more is not
    assert worse(means(regime=0.0), means(regime=2 / 16), 16) == ["regime"]
    assert worse(means(regime=0.0), means(regime=1 / 16), 16) == []
    # a continuous component keeps the 0.1 bar whatever the number of runs
    assert worse(means(pre_helmholtz=0.2), means(pre_helmholtz=0.29), 48) == []
    assert worse(means(pre_helmholtz=0.2), means(pre_helmholtz=0.31), 48) == ["pre_helmholtz"]
