"""Classifier unit tests on synthetic bridge-force and stick/slip signals (no simulation).

The synthetic bridge force is the ideal Helmholtz observable (physics.md §1.5): a ramp that
rises slowly and falls abruptly by a given drop at each slip, with decaying Schelleng ripples
of period beta T after each slip. Double slip = two drops per period, raucous = drops at
irregular times, ALF = one drop every 2 T.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from playmap.classify import (
    Classification,
    ClassifierConfig,
    classify,
    classify_stick_slip,
)
from playmap.classify.slips import (
    StuckSlips,
    detect_drops,
    drop_signal,
    range_max,
    slips_from_stuck,
    white_noise_sigma,
)
from playmap.schema import VARIABLES, Regime

FS_HZ = 44100.0
F0_HZ = 146.8
Z0_KG_S = 0.55
BETA = 0.0899
V_BOW_M_S = 0.1
DROP_N = 2.0 * Z0_KG_S * V_BOW_M_S / BETA  # Helmholtz drop, about 1.2 N


def sawtooth(
    slip_s: np.ndarray,
    drops_n: np.ndarray,
    duration_s: float = 0.5,
    *,
    fs_hz: float = FS_HZ,
    f0_hz: float = F0_HZ,
    beta: float = BETA,
    ripple: float = 0.05,
    corner_s: float = 2e-5,
) -> np.ndarray:
    """Bridge force with a drop ``drops_n[k]`` at ``slip_s[k]`` and a ramp making up for them.

    The ramp slope is the mean drop rate; each drop is smoothed over ``corner_s`` (a rounded
    Helmholtz corner) and starts a ripple of period beta/f0 and relative size ``ripple``.
    """
    n = int(round(duration_s * fs_hz))
    t = np.arange(n) / fs_hz
    drops = np.asarray(drops_n, dtype=float)
    slips = np.asarray(slip_s, dtype=float)
    x = np.zeros(n)
    if slips.size:
        mean_rate = drops.sum() / max(slips[-1] - slips[0], 1.0 / f0_hz)
        x += mean_rate * (t - slips[0]).clip(0.0)
    ripple_period_s = beta / f0_hz
    for tk, dk in zip(slips, drops, strict=True):
        after = t - tk
        x -= dk * np.clip(after / corner_s, 0.0, 1.0)
        mask = after > 0
        x[mask] += (
            ripple
            * dk
            * np.sin(2 * np.pi * after[mask] / ripple_period_s)
            * np.exp(-after[mask] * f0_hz / 0.3)
        )
    return x


def helmholtz_slips(
    start_s: float = 0.01, duration_s: float = 0.5, f0_hz: float = F0_HZ
) -> np.ndarray:
    return np.arange(start_s, duration_s - 0.2 / f0_hz, 1.0 / f0_hz)


def judge(x: np.ndarray, **kw: object) -> Classification:
    return classify(x, FS_HZ, F0_HZ, bow_speed_m_s=V_BOW_M_S, beta=BETA, z0_kg_s=Z0_KG_S, **kw)


def stuck_from_slips(
    slip_s: np.ndarray, duration_s: float = 0.5, slip_length_s: float = BETA / F0_HZ
) -> np.ndarray:
    n = int(round(duration_s * FS_HZ))
    stuck = np.ones(n, dtype=bool)
    for tk in slip_s:
        a = int(round(tk * FS_HZ))
        stuck[a : a + int(round(slip_length_s * FS_HZ))] = False
    return stuck


def stuck_slips(stuck: np.ndarray, **overrides: Any) -> StuckSlips:
    """:func:`slips_from_stuck` with the classifier's default thresholds."""
    cfg = ClassifierConfig()
    kw: dict[str, Any] = {
        "min_slip_periods": cfg.min_slip_periods,
        "min_stick_periods": cfg.min_stick_periods,
        "min_slip_fraction": cfg.min_slip_fraction,
        "local_window_periods": cfg.local_window_periods,
        **overrides,
    }
    return slips_from_stuck(stuck, FS_HZ, F0_HZ, **kw)


# ---- the step filter -----------------------------------------------------------------------
def test_drop_signal_reads_a_step_at_full_height_and_a_ramp_as_slope_times_window() -> None:
    x = np.concatenate([np.zeros(100), np.full(100, -2.0)])
    d = drop_signal(x, 10)
    assert d.min() == pytest.approx(-2.0)
    assert int(np.argmin(d)) + 10 == 100  # output k belongs to sample k + w
    ramp = 0.01 * np.arange(200.0)
    assert np.allclose(drop_signal(ramp, 10), 0.01 * 10)
    assert np.allclose(drop_signal(np.full(50, 3.0), 5), 0.0)


def test_range_max_matches_brute_force() -> None:
    rng = np.random.default_rng(1)
    vals = rng.random(300)
    lo = rng.integers(0, 300, 300)
    hi = np.minimum(lo + rng.integers(1, 60, 300), 300)
    expected = np.array([vals[a:b].max() for a, b in zip(lo, hi, strict=True)])
    assert np.array_equal(range_max(vals, lo, hi), expected)


# ---- regimes from the bridge force ---------------------------------------------------------
def test_helmholtz_sawtooth_is_helmholtz_with_physical_scores() -> None:
    slips = helmholtz_slips(0.01)
    c = judge(sawtooth(slips, np.full(slips.size, DROP_N)))
    assert c.regime is Regime.helmholtz
    assert c.slips_per_period == 1.0
    assert c.pre_helmholtz_periods == pytest.approx(0.0, abs=1e-9)
    assert c.pre_helmholtz_s == pytest.approx(0.0, abs=1e-9)
    assert c.first_slip_s == pytest.approx(0.01 + 1e-5, abs=1.0 / FS_HZ)  # centre of the drop
    assert c.f0_estimated_hz == pytest.approx(F0_HZ, rel=2e-3)
    # the drop is read against 2 Z0 v_b / beta
    assert c.slip_drop_ratio == pytest.approx(1.0, abs=0.1)
    assert c.periodicity > 0.95


def test_true_f0_off_nominal_is_estimated_from_the_slips() -> None:
    true_f0 = F0_HZ * 1.01
    slips = helmholtz_slips(0.01, f0_hz=true_f0)
    c = judge(sawtooth(slips, np.full(slips.size, DROP_N), f0_hz=true_f0))
    assert c.regime is Regime.helmholtz
    assert c.f0_estimated_hz == pytest.approx(true_f0, rel=2e-3)


@pytest.mark.parametrize("ratio", [0.96, 0.97, 1.04])
def test_a_string_a_few_percent_off_its_declared_f0_is_still_helmholtz(ratio: float) -> None:
    # a black-box user's clean sawtooth 3 % flat of the declared f0 read as raucous
    true_f0 = F0_HZ * ratio
    slips = helmholtz_slips(0.01, f0_hz=true_f0)
    c = judge(sawtooth(slips, np.full(slips.size, DROP_N), f0_hz=true_f0))
    assert c.regime is Regime.helmholtz
    assert c.f0_estimated_hz == pytest.approx(true_f0, rel=2e-3)


def test_drop_ratio_is_nan_without_bow_speed_beta_and_z0() -> None:
    slips = helmholtz_slips()
    c = classify(sawtooth(slips, np.full(slips.size, DROP_N)), FS_HZ, F0_HZ)
    assert c.regime is Regime.helmholtz
    assert math.isnan(c.slip_drop_ratio)


@pytest.mark.parametrize(
    ("offsets", "sizes"), [((0.0, 0.45), (1.0, 0.5)), ((0.0, 0.3, 0.65), (1.0, 0.6, 0.4))]
)
def test_multiple_slips_per_period_are_double_slip(
    offsets: tuple[float, ...], sizes: tuple[float, ...]
) -> None:
    base = helmholtz_slips(0.01)
    slips = np.sort(np.concatenate([base + o / F0_HZ for o in offsets]))
    sizes_n = np.tile(np.array(sizes) * 0.5 * DROP_N, base.size)
    order = np.argsort(np.concatenate([base + o / F0_HZ for o in offsets]), kind="stable")
    x = sawtooth(slips, sizes_n[order][: slips.size])
    c = judge(x)
    assert c.regime is Regime.double_slip
    assert c.slips_per_period == pytest.approx(len(offsets))
    assert math.isnan(c.pre_helmholtz_periods)
    assert c.f0_estimated_hz == pytest.approx(F0_HZ, rel=3e-3)


def test_irregular_slips_are_raucous() -> None:
    rng = np.random.default_rng(7)
    intervals = rng.uniform(0.5, 1.6, 200) / F0_HZ
    slips = 0.01 + np.cumsum(intervals)
    slips = slips[slips < 0.49]
    c = judge(sawtooth(slips, DROP_N * rng.uniform(0.5, 1.5, slips.size)))
    assert c.regime is Regime.raucous
    assert math.isnan(c.f0_estimated_hz)


def test_one_slip_every_two_periods_is_subharmonic() -> None:
    slips = np.arange(0.01, 0.49, 2.0 / F0_HZ)
    c = judge(sawtooth(slips, np.full(slips.size, DROP_N)))
    assert c.regime is Regime.subharmonic
    assert c.slips_per_period == pytest.approx(0.5)


@pytest.mark.parametrize("seed", range(6))
def test_one_jittered_slip_a_period_is_never_a_two_period_pattern(seed: int) -> None:
    # slip times jittered by 2.5 % of a period (rms), nothing repeating every two periods:
    # a repeat over two periods moves by as much as one over one, so it must be held to the
    # same precision (a recording from elsewhere read 2 slips every 2 periods, subharmonic)
    rng = np.random.default_rng(seed)
    slips = helmholtz_slips(0.01) + 0.025 / F0_HZ * rng.standard_normal(helmholtz_slips(0.01).size)
    c = judge(sawtooth(np.sort(slips), np.full(slips.size, DROP_N)))
    assert c.regime in (Regime.helmholtz, Regime.raucous)
    assert c.regime is not Regime.subharmonic


def test_slip_intervals_alternating_every_other_period_are_subharmonic() -> None:
    # a real two-period pattern (intervals 0.9 T and 1.1 T in turn) is still found
    intervals = np.tile([0.9, 1.1], 40) / F0_HZ
    slips = 0.01 + np.concatenate([[0.0], np.cumsum(intervals)])
    slips = slips[slips < 0.49]
    c = judge(sawtooth(slips, np.full(slips.size, DROP_N)))
    assert c.regime is Regime.subharmonic
    assert c.slips_per_period == pytest.approx(1.0)


@pytest.mark.parametrize("kind", ["flat", "noise", "dc_and_hum"])
def test_no_oscillation_is_no_stick_slip(kind: str) -> None:
    rng = np.random.default_rng(3)
    n = int(0.5 * FS_HZ)
    t = np.arange(n) / FS_HZ
    x = {
        "flat": np.zeros(n),
        "noise": 0.01 * rng.standard_normal(n),
        "dc_and_hum": 0.3 + 0.02 * np.sin(2 * np.pi * 50 * t) + 1e-3 * rng.standard_normal(n),
    }[kind]
    c = judge(x)
    assert c.regime is Regime.no_stick_slip
    assert c.slips_per_period == 0.0
    assert math.isnan(c.pre_helmholtz_periods)


def test_pre_helmholtz_counts_periods_from_first_slip_to_the_final_helmholtz_run() -> None:
    # 12 periods of double slip from 10 ms, then Helmholtz to the end
    n_pre = 12
    first = 0.01
    pre = first + np.arange(n_pre) / F0_HZ
    pre_slips = np.sort(np.concatenate([pre, pre + 0.45 / F0_HZ]))
    sizes = np.tile([0.6 * DROP_N, 0.4 * DROP_N], n_pre)
    h = np.arange(first + n_pre / F0_HZ, 0.49, 1.0 / F0_HZ)
    c = judge(
        sawtooth(np.concatenate([pre_slips, h]), np.concatenate([sizes, np.full(h.size, DROP_N)]))
    )
    assert c.regime is Regime.helmholtz
    assert c.first_slip_s == pytest.approx(first, abs=1e-4)
    assert c.pre_helmholtz_periods == pytest.approx(n_pre, abs=1.0)
    assert c.pre_helmholtz_s == pytest.approx(c.pre_helmholtz_periods / F0_HZ)


def test_run_ending_in_double_slip_has_no_pre_helmholtz_duration() -> None:
    h = helmholtz_slips(0.01, 0.3)
    tail = np.arange(0.3, 0.49, 1.0 / F0_HZ)
    slips = np.concatenate([h, np.sort(np.concatenate([tail, tail + 0.5 / F0_HZ]))])
    sizes = np.concatenate([np.full(h.size, DROP_N), np.full(2 * tail.size, 0.5 * DROP_N)])
    c = judge(sawtooth(slips, sizes))
    assert c.regime is Regime.double_slip
    assert math.isnan(c.pre_helmholtz_periods) and math.isnan(c.pre_helmholtz_s)


# ---- the stick/slip path -------------------------------------------------------------------
def test_stick_slip_path_gives_the_same_answer_as_the_bridge_path() -> None:
    slips = helmholtz_slips(0.02)
    from_stuck = classify_stick_slip(stuck_from_slips(slips), FS_HZ, F0_HZ)
    from_force = judge(sawtooth(slips + 0.5 * BETA / F0_HZ, np.full(slips.size, DROP_N)))
    assert from_stuck.regime is from_force.regime is Regime.helmholtz
    assert from_stuck.pre_helmholtz_periods == pytest.approx(from_force.pre_helmholtz_periods)
    # slip time = middle of the slip = the bridge drop
    assert from_stuck.first_slip_s == pytest.approx(from_force.first_slip_s, abs=2 / FS_HZ)
    assert math.isnan(from_stuck.slip_drop_ratio)


def test_stuck_flicker_and_partial_slips_are_not_slips() -> None:
    slips = helmholtz_slips(0.02)
    stuck = stuck_from_slips(slips)
    one_sample = (0.02 + 0.5 * BETA / F0_HZ) * FS_HZ
    stuck[int(one_sample)] = True  # a one-sample stick inside the first slip: flicker
    mid = ((slips[5:-5] + 0.5 / F0_HZ) * FS_HZ).astype(int)
    stuck[mid] = False  # one-sample slips mid-period: partial slips
    res = stuck_slips(stuck)
    assert res.slip_s.size == slips.size
    assert classify_stick_slip(stuck, FS_HZ, F0_HZ).regime is Regime.helmholtz


def test_a_slip_cut_off_by_the_end_of_the_record_is_not_counted() -> None:
    # Helmholtz from the first slip; the record ends a third of the way into a slip, whose
    # middle (its time) is then unknown: counted, it would end the Helmholtz run early
    slips = helmholtz_slips(0.02)
    length = int(round(BETA / F0_HZ * FS_HZ))
    end = int(round(slips[-1] * FS_HZ)) + length // 3
    stuck = stuck_from_slips(slips)[:end]
    assert not stuck[-1]
    res = classify_stick_slip(stuck, FS_HZ, F0_HZ, beta=BETA)
    assert res.regime is Regime.helmholtz
    assert res.pre_helmholtz_periods == pytest.approx(0.0)
    found = stuck_slips(stuck)
    assert found.slip_s.size == slips.size - 1


def test_fragmented_flyback_is_one_slip_when_beta_is_known() -> None:
    # every slip broken by a 3-sample re-stick a third of the way through
    slips = helmholtz_slips(0.02)
    stuck = stuck_from_slips(slips)
    cut = ((slips + 0.3 * BETA / F0_HZ) * FS_HZ).astype(int)
    for k in range(3):
        stuck[cut + k] = True
    assert classify_stick_slip(stuck, FS_HZ, F0_HZ, beta=BETA).regime is Regime.helmholtz
    assert classify_stick_slip(stuck, FS_HZ, F0_HZ).regime is Regime.double_slip


def test_fragmented_flyback_is_timed_by_the_middle_of_its_sliding() -> None:
    # a short first fragment, a 3-sample re-stick, then the rest: the group is timed by the
    # distance-weighted middle of its fragments (the whole flyback), not the larger fragment
    slips = helmholtz_slips(0.02)
    length = int(round(BETA / F0_HZ * FS_HZ))
    stuck = stuck_from_slips(slips)
    cut = np.round(slips * FS_HZ).astype(int) + length // 4
    for k in range(3):
        stuck[cut + k] = True
    res = stuck_slips(
        stuck, min_stick_periods=0.0, slip_speed_m_s=np.where(stuck, 0.0, 1.0), merge_periods=BETA
    )
    assert res.slip_s.size == slips.size
    whole_middle = (np.round(slips * FS_HZ) + 0.5 * length) / FS_HZ
    assert np.max(np.abs(res.slip_s - whole_middle)) * FS_HZ < 2.0


def test_weak_drop_is_read_against_the_ramp_beside_it() -> None:
    # beta 0.18, drops smeared over 0.6 beta T and a secondary of 0.2 at T/2: the slips fill
    # most of each period, so a per-period median would sit above the ramp and read the
    # secondary at about 0.08 of the main drop
    beta = 0.18
    slips = helmholtz_slips(0.01)
    sec = slips[:-1] + 0.45 / F0_HZ
    s = np.sort(np.concatenate([slips, sec]))
    x = sawtooth(
        s, np.where(np.isin(s, sec), 0.2, 1.0), beta=beta, ripple=0.0, corner_s=0.6 * beta / F0_HZ
    )
    det = detect_drops(
        x,
        FS_HZ,
        F0_HZ,
        window_s=beta / F0_HZ,
        local_threshold=0.05,
        local_window_periods=1.0,
        scale_quantile=0.9,
        min_drop_snr=6.0,
        min_drop_scale=0.03,
    )
    weak = det.relative[det.relative < 0.5]
    assert weak.size >= sec.size - 1
    # (the last ones are cut short by the end of the record)
    np.testing.assert_allclose(weak[:-1], 0.2, atol=0.01)


def test_stick_slip_double_slip_and_no_slip() -> None:
    base = helmholtz_slips(0.02)
    double = np.sort(np.concatenate([base, base + 0.5 / F0_HZ]))
    c = classify_stick_slip(
        stuck_from_slips(double, slip_length_s=0.5 * BETA / F0_HZ), FS_HZ, F0_HZ
    )
    assert c.regime is Regime.double_slip and c.slips_per_period == 2.0
    sliding = np.zeros(int(0.5 * FS_HZ), dtype=bool)
    c = classify_stick_slip(sliding, FS_HZ, F0_HZ)
    assert c.regime is Regime.no_stick_slip and math.isnan(c.first_slip_s)


# ---- contracts -----------------------------------------------------------------------------
def test_as_dict_keys_are_schema_variables() -> None:
    slips = helmholtz_slips()
    d = judge(sawtooth(slips, np.full(slips.size, DROP_N))).as_dict()
    assert set(d) <= set(VARIABLES)
    assert set(VARIABLES) - set(d) == {"samples_simulated"}
    assert d["regime"] == int(Regime.helmholtz)
    assert all(isinstance(v, (int, float)) for v in d.values())


def test_config_is_frozen_and_validated() -> None:
    cfg = ClassifierConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.steady_periods = 3  # type: ignore[misc]
    with pytest.raises(ValueError, match="local_threshold"):
        ClassifierConfig(local_threshold=0.0)
    with pytest.raises(ValueError, match="steady_periods"):
        ClassifierConfig(steady_periods=1)
    for bad in (
        {"steady_periods": 2.5},
        {"period_tolerance": -1.0},
        {"max_slips_per_pattern": 0},
        {"max_pattern_periods": 0},
        {"drop_window_beta": 0.0},
        {"major_fraction": -1.0},
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            ClassifierConfig(**bad)


def test_stricter_majority_changes_a_marginal_call() -> None:
    # 10 steady periods, one of them broken by an extra slip: a majority (0.8) calls it
    # Helmholtz; demanding every repeat fit (1.0) does not
    slips = helmholtz_slips(0.01)
    extra = slips[-4] + 0.5 / F0_HZ
    s = np.sort(np.append(slips, extra))
    sizes = np.where(s == extra, 0.6 * DROP_N, DROP_N)
    x = sawtooth(s, sizes)
    assert judge(x).regime is Regime.helmholtz
    assert judge(x, config=ClassifierConfig(pattern_fraction=1.0)).regime is not Regime.helmholtz


@pytest.mark.parametrize("n", [0, 2, 3, 7, 64, 301, 5000, 22050])
def test_compiled_passes_are_the_numpy_definitions_bit_for_bit(n: int) -> None:
    """The detector's compiled O(n) passes (classify/drop_filter.py) give exactly what their
    numpy definitions give: the step filter by cumulative sums, the per-period baseline by
    strided medians, the noise floor from the median absolute second difference."""
    from playmap.classify.drop_filter import block_baseline, candidate_peaks, drop_filter

    rng = np.random.default_rng(n)
    # a sawtooth (slow rise, a fall every 97 samples) with noise
    x = 0.3 * (np.arange(n) % 97) + rng.normal(scale=0.5, size=n)
    for w in (1, 5, 27):
        c = np.concatenate([[0.0], np.cumsum(x)])
        if n >= 2 * w + 1:
            want = (c[2 * w :] - 2.0 * c[w : n - w + 1] + c[: n - 2 * w + 1]) / w
            assert np.array_equal(drop_signal(x, w), want)
        else:
            assert drop_signal(x, w).size == 0
    if n >= 3:
        d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
        sub = d2[:: max(1, d2.size // 4096)]
        want = 1.4826 * float(np.median(np.abs(sub - np.median(sub)))) / np.sqrt(6.0)
        assert white_noise_sigma(x) == want
    block = 300
    nb = n // block
    if nb:
        med = np.median(x[: nb * block].reshape(nb, block)[:, :: block // 32], axis=1)
        want = np.concatenate([np.repeat(med, block), np.full(n - nb * block, med[-1])])
        assert np.array_equal(block_baseline(x, block, 32), want)
    if n >= 2 * 27 + 3:
        raw, q, polarity, block_max = drop_filter(x, 27, block, 32)
        d = drop_signal(x, 27)
        assert polarity == 1  # rare large falls: not inverted
        assert np.array_equal(raw, -d)  # positive at the falls
        assert np.array_equal(q, raw - block_baseline(raw, block, 32))
        nq = q.size // block
        if nq:
            assert np.array_equal(block_max, q[: nq * block].reshape(nq, block).max(axis=1))
        inner = q[1:-1]
        want = np.flatnonzero((inner > 0.5) & (inner >= q[:-2]) & (inner > q[2:])) + 1
        assert np.array_equal(candidate_peaks(q, 0.5), want)
