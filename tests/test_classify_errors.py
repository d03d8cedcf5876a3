"""The classifier's public functions refuse what they cannot judge, with a ValueError that
says what is wrong, rather than a crash inside the compiled passes or a made-up regime."""

from __future__ import annotations

import numpy as np
import pytest

from playmap import classify, classify_run, classify_stick_slip, load_config, simulate


@pytest.fixture(scope="module")
def run():
    config = load_config(overrides=["gesture.duration_s=0.2", "gesture.force_n=1.2"])
    return simulate(config, record="bridge")


def test_a_dropout_in_the_record_is_refused_not_read_as_a_regime(run):
    x = run.bridge_force_n.copy()
    x[-1000] = np.nan
    with pytest.raises(ValueError, match=r"1 NaN or infinite samples \(first at sample"):
        classify(x, run.sample_rate_hz, run.f0_hz, beta=0.0899)


@pytest.mark.parametrize(
    ("args", "kwargs", "rule"),
    [
        ((88200.0, float("inf")), {}, "f0_hz must be a finite number > 0"),
        ((0.0, 146.8), {}, "sample_rate_hz must be a finite number > 0"),
        ((88200.0, 146.8), {"beta": 0.0}, "beta must be 0 < beta < 0.5"),
        ((88200.0, 146.8), {"beta": 0.7}, "beta must be 0 < beta < 0.5"),
        ((88200.0, 146.8), {"bow_speed_m_s": 0.0}, "bow_speed_m_s must be a finite number > 0"),
        ((88200.0, 146.8), {"z0_kg_s": -0.5}, "z0_kg_s must be a finite number > 0"),
    ],
)
def test_bad_rates_and_gesture_values_are_refused(run, args, kwargs, rule):
    with pytest.raises(ValueError, match=rule):
        classify(run.bridge_force_n, *args, **kwargs)


def test_records_of_the_wrong_shape_are_refused(run):
    with pytest.raises(ValueError, match=r"bridge_force must be 1-D, got shape \(1, "):
        classify(run.bridge_force_n[None, :], run.sample_rate_hz, run.f0_hz)
    stuck = np.zeros(7000, dtype=bool)  # 11.7 periods
    with pytest.raises(ValueError, match="stuck must be 1-D"):
        classify_stick_slip(stuck.reshape(70, 100), 88200.0, 146.8)
    with pytest.raises(ValueError, match="slip_speed_m_s must have the shape of stuck"):
        classify_stick_slip(stuck, 88200.0, 146.8, slip_speed_m_s=np.zeros(6999))
    with pytest.raises(ValueError, match="sample_rate_hz must be a finite number > 0"):
        classify_stick_slip(stuck, -1.0, 146.8)


def test_a_bridge_only_run_says_it_has_no_stick_slip_state_and_still_makes_a_dataset(run):
    with pytest.raises(ValueError, match="record='bridge'"):
        classify_run(run, from_bridge_force=False)
    ds = run.to_dataset()
    assert "bridge_force" in ds and "stuck" not in ds and ds.sizes["time"] == run.n_samples


def test_a_record_shorter_than_the_steady_window_is_refused_not_read_as_no_slips(run):
    # half a period to two periods of Helmholtz motion read as no_stick_slip (a black-box
    # user's probe); ten periods of f0 are the least that the steady window judges
    period = int(run.sample_rate_hz / run.f0_hz)
    rule = r"lasts .* ms, .* periods of f0 = 146.8 Hz; .* so at least 68.1 ms is needed"
    for n in (period // 2, 2 * period, 9 * period):
        with pytest.raises(ValueError, match=rule):
            classify(run.bridge_force_n[-n:], run.sample_rate_hz, run.f0_hz, beta=0.0899)
        with pytest.raises(ValueError, match=rule):
            classify_stick_slip(np.zeros(n, dtype=bool), run.sample_rate_hz, run.f0_hz)
    c = classify(run.bridge_force_n[-11 * period :], run.sample_rate_hz, run.f0_hz, beta=0.0899)
    assert c.regime.name == "helmholtz"


@pytest.mark.parametrize("config", ["configs/smoke.toml", None, {"gesture": {"force_n": 1.2}}])
def test_simulate_of_no_config_says_it_takes_a_sim_config(config):
    # a path, None or a mapping failed with "'str' object has no attribute 'string'"
    with pytest.raises(TypeError, match=r"^simulate\(\) takes a SimConfig \(playmap\.load_co"):
        simulate(config)
    with pytest.raises(TypeError, match=f"got {type(config).__name__}$"):
        simulate(config)


def test_classify_run_of_an_array_says_it_takes_a_run_and_classify_takes_arrays():
    # failed with "'numpy.ndarray' object has no attribute 'bridge_force_n'"
    rule = r"^classify_run\(\) takes a Run from simulate\(\); got ndarray \(classify\("
    with pytest.raises(TypeError, match=rule):
        classify_run(np.zeros(8820))


def test_a_classifier_config_takes_numpy_numbers_and_refuses_what_is_no_number(run):
    from playmap.classify import ClassifierConfig

    given = ClassifierConfig(steady_periods=np.int64(8), min_drop_snr=np.float32(5.0))
    plain = ClassifierConfig(steady_periods=8, min_drop_snr=5.0)
    assert given == plain
    assert type(given.steady_periods) is int and type(given.min_drop_snr) is float
    x = run.bridge_force_n
    fs, f0 = run.sample_rate_hz, run.f0_hz
    assert classify(x, fs, f0, beta=0.1, config=given) == classify(
        x, fs, f0, beta=0.1, config=plain
    )
    for bad, rule in (
        ({"steady_periods": True}, "steady_periods must be an integer >= 2"),
        ({"steady_periods": np.float64(8.0)}, "steady_periods must be an integer >= 2"),
        ({"min_drop_snr": "6"}, "min_drop_snr must be a number"),
        ({"min_drop_snr": False}, "min_drop_snr must be a number"),
    ):
        with pytest.raises(ValueError, match=rule):
            ClassifierConfig(**bad)
