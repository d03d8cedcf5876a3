"""Each measurement artefact, alone, leaves a clear label unchanged.

One simulated run per regime (cello D, 0.5 s at 44.1 kHz), each clear: the bridge-force label
equals the stick/slip truth on the clean signal. Each test then changes one item of the
sensor chain (or the string's true f0) and asserts the bridge-force label stays.
"""

from __future__ import annotations

import numpy as np
import pytest

from playmap.classify import Classification, classify, classify_run
from playmap.config import load_config
from playmap.schema import Regime
from playmap.sensor import SensorModel, apply_sensor
from playmap.simulate import Run, simulate

#: name -> (force N, beta, accel m/s^2 or None for a step start)
CASES = {
    "helmholtz": (0.8, 0.0899, None),
    "helmholtz_attack": (1.2, 0.0899, 2.0),
    "double_slip": (0.3, 0.0899, 3.0),
    "raucous": (5.0, 0.0899, 0.5),
    "subharmonic": (7.97, 0.0452, 1.0),
    "no_stick_slip": (0.01, 0.0899, 1.0),
}

ITEMS: dict[str, SensorModel] = {
    "dc_offset": SensorModel(dc_offset=5.0),
    "noise_30db": SensorModel(snr_db=30.0),
    "lowpass_5khz": SensorModel(cutoff_hz=5000.0),
    "hum_50hz": SensorModel(hum_hz=50.0, hum_rms_ratio=0.1, hum_harmonics=(1.0, 0.5, 0.3)),
    "hum_60hz": SensorModel(hum_hz=60.0, hum_rms_ratio=0.1, hum_harmonics=(1.0, 0.5, 0.3)),
    # hum at a subharmonic of f0 (50 Hz is 0.34 f0 of the cello D) repeats every 3 periods
    "hum_at_f0_over_3": SensorModel(hum_hz=146.8 / 3, hum_rms_ratio=0.1),
    "hum_at_f0_over_2": SensorModel(hum_hz=146.8 / 2, hum_rms_ratio=0.1),
    "gain_x10": SensorModel(gain=10.0),
    "gain_div10": SensorModel(gain=0.1),
    "inverted": SensorModel(invert=True),
    "pre_roll": SensorModel(pre_roll_s=0.1),
    "rate_22k": SensorModel(sample_rate_hz=22050.0),
    "rate_48k": SensorModel(sample_rate_hz=48000.0),
    "rate_96k": SensorModel(sample_rate_hz=96000.0),
    "rate_192k": SensorModel(sample_rate_hz=192000.0),
}


def _simulate(force_n: float, beta: float, accel: float | None, f0_hz: float | None = None) -> Run:
    overrides = [
        f"gesture.force_n={force_n}",
        f"gesture.beta={beta}",
        "gesture.duration_s=0.5",
        "simulation.early_stop=false",
    ]
    if accel is not None:
        overrides.append(f"gesture.accel_m_s2={accel}")
    if f0_hz is not None:
        overrides.append(f"string.f0_hz={f0_hz}")
    return simulate(load_config(overrides=overrides))


@pytest.fixture(scope="module")
def runs() -> dict[str, Run]:
    return {name: _simulate(*params) for name, params in CASES.items()}


def _judge(run: Run, x: np.ndarray, fs_hz: float) -> Classification:
    g = run.config.gesture
    return classify(
        x, fs_hz, run.f0_hz, bow_speed_m_s=g.bow_speed_m_s, beta=g.beta, z0_kg_s=run.z0_kg_s
    )


@pytest.mark.parametrize("case", list(CASES))
def test_cases_are_clear(runs: dict[str, Run], case: str) -> None:
    run = runs[case]
    clean = classify_run(run)
    truth = classify_run(run, from_bridge_force=False)
    assert clean.regime is truth.regime
    assert clean.regime.name == case.removesuffix("_attack")


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("item", list(ITEMS))
def test_one_artefact_does_not_change_the_label(runs: dict[str, Run], case: str, item: str) -> None:
    run = runs[case]
    sensor = ITEMS[item]
    clean = classify_run(run)
    x, fs = apply_sensor(run.bridge_force_n, run.sample_rate_hz, sensor, np.random.default_rng(11))
    judged = _judge(run, x, fs)
    assert judged.regime is clean.regime
    if clean.regime is Regime.helmholtz:
        assert judged.pre_helmholtz_periods == pytest.approx(clean.pre_helmholtz_periods, abs=1.0)
        assert judged.f0_estimated_hz == pytest.approx(clean.f0_estimated_hz, rel=2e-3)
        # the first slip moves with the pre-roll and by nothing else (a quarter period)
        assert judged.first_slip_s - sensor.pre_roll_s == pytest.approx(
            clean.first_slip_s, abs=0.25 / run.f0_hz
        )


@pytest.mark.parametrize("case", ["helmholtz", "double_slip", "raucous", "no_stick_slip"])
@pytest.mark.parametrize("detune", [0.99, 1.01])
def test_true_f0_one_percent_off_nominal(runs: dict[str, Run], case: str, detune: float) -> None:
    nominal = runs[case]
    force_n, beta, accel = CASES[case]
    run = _simulate(force_n, beta, accel, f0_hz=nominal.f0_hz * detune)
    truth = classify_run(run, from_bridge_force=False)
    g = run.config.gesture
    # judged against the nominal f0, not the true one
    judged = classify(
        run.bridge_force_n,
        run.sample_rate_hz,
        nominal.f0_hz,
        bow_speed_m_s=g.bow_speed_m_s,
        beta=g.beta,
        z0_kg_s=run.z0_kg_s,
    )
    assert truth.regime is classify_run(nominal).regime
    assert judged.regime is truth.regime
    if judged.regime is Regime.helmholtz:
        assert judged.f0_estimated_hz == pytest.approx(run.f0_hz, rel=5e-3)
