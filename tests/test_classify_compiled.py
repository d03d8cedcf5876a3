"""The classifier's compiled pieces against their numpy definitions, bit for bit.

The detector's peak picking (``drop_filter.drop_peaks``), the exact medians behind the noise
floor and the per-period baseline, the pattern search and the periodicity score were numpy
code; the definitions below are that code, kept here as the reference. Each compiled piece
must give exactly the same numbers on records of every kind: noise, quantised (many equal
values), sawtooth, short.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from playmap.classify import ClassifierConfig
from playmap.classify.pattern_kernels import EXPLAINED_FRACTION
from playmap.classify.slips import detect_drops, range_max

# ---------------------------------------------------------------------------------------------
# the numpy definitions
# ---------------------------------------------------------------------------------------------


def ref_stick_level(raw: np.ndarray, peak: np.ndarray, w: int, points: int = 5) -> np.ndarray:
    off = w + (w // 2 * np.arange(points)) // (points - 1)
    idx = np.clip(peak[:, None] + np.concatenate([-off, off]), 0, raw.size - 1)
    side = np.sort(raw[idx].reshape(peak.size, 2, points), axis=2)[:, :, points // 2]
    return side.min(axis=1)


def ref_drop_peaks(
    raw: np.ndarray, q: np.ndarray, floor: float, w: int, span: int, thr: float, fs: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    inner = q[1:-1]
    peak = np.flatnonzero((inner > floor) & (inner >= q[:-2]) & (inner > q[2:])) + 1
    if peak.size == 0:
        return np.empty(0), np.empty(0), np.empty(0)
    group = np.concatenate([[0], np.cumsum(np.diff(peak) > w)])
    order = np.lexsort((-q[peak], group))
    first = np.concatenate([[True], group[order][1:] != group[order][:-1]])
    peak = np.sort(peak[order[first]])
    vals = raw[peak] - ref_stick_level(raw, peak, w)
    ok = vals > floor
    peak, vals = peak[ok], vals[ok]
    if peak.size == 0:
        return np.empty(0), np.empty(0), np.empty(0)
    lo = np.searchsorted(peak, peak - span, side="left")
    hi = np.searchsorted(peak, peak + span, side="right")
    relative = vals / range_max(vals, lo, hi)
    keep = relative >= thr
    peak, relative = peak[keep], relative[keep]
    y0, y1, y2 = q[peak - 1], q[peak], q[peak + 1]
    curv = y0 - 2.0 * y1 + y2
    frac = np.where(curv < 0.0, 0.5 * (y0 - y2) / np.where(curv < 0.0, curv, -1.0), 0.0)
    slip_s = (peak + w + np.clip(frac, -0.5, 0.5)) / fs
    return slip_s, vals[keep], relative


def ref_find_pattern(t: np.ndarray, f0_hz: float, c: ClassifierConfig) -> tuple[int, int, float]:
    period_nom_s = 1.0 / f0_hz
    for m in range(1, c.max_slips_per_pattern + 1):
        if t.size < m + 2:
            break
        rep = t[m:] - t[:-m]
        med = float(np.median(rep))
        p = int(round(med / period_nom_s))
        if p < 1 or p > c.max_pattern_periods:
            continue
        if abs(med / (p * period_nom_s) - 1.0) > c.f0_search_tolerance:
            continue
        fit = np.abs(rep - med) <= c.period_tolerance * med
        if fit.mean() < c.pattern_fraction:
            continue
        g = math.gcd(m, p)
        if g > 1 and t.size - m - 1 >= 2 and t.size >= 2 * m:
            # the reduced pattern, jittered, unless the longer one's extra positions explain
            # most of the timing residual that the reduced one leaves
            reduced, full = ref_timing_residual(t, m // g), ref_timing_residual(t, m)
            if reduced <= 0.0 or reduced - full < EXPLAINED_FRACTION * reduced:
                continue
        return m, p, med / p
    return 0, 0, math.nan


def ref_timing_residual(t: np.ndarray, m: int) -> float:
    """Least squares of t[i] = P (i // m) + c[i % m]."""
    i = np.arange(t.size)
    design = np.column_stack([i // m] + [(i % m == r).astype(float) for r in range(m)])
    coef, *_ = np.linalg.lstsq(design, t - t[0], rcond=None)
    return float(np.sum((t - t[0] - design @ coef) ** 2))


def ref_correlation(x: np.ndarray, lag: int, length: int) -> float:
    if lag < 1 or x.size < lag + 8:
        return math.nan
    length = min(length, x.size - lag)
    a = x[x.size - length :]
    b = x[x.size - length - lag : x.size - lag]
    a = a - a.mean()
    b = b - b.mean()
    den = math.sqrt(float(np.sum(a * a)) * float(np.sum(b * b)))
    return float(np.sum(a * b)) / den if den > 0.0 else math.nan


# ---------------------------------------------------------------------------------------------
# records of every kind
# ---------------------------------------------------------------------------------------------


def records(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    saw = 0.3 * (np.arange(n) % 97) + rng.normal(scale=0.5, size=n)
    return [
        rng.normal(size=n),
        np.round(rng.normal(scale=3.0, size=n)),  # quantised: many equal values
        saw,
        -saw,
        np.round(saw * 4.0) / 4.0,
        np.zeros(n),
    ]


SIZES = [0, 1, 2, 3, 7, 8, 9, 64, 127, 128, 129, 301, 2045, 2046, 5000, 22050]


@pytest.mark.parametrize("n", SIZES)
def test_exact_medians_match_numpy(n: int) -> None:
    from playmap.classify.drop_filter import _median_bracketed, block_baseline, median_inplace

    if n == 0:
        return
    for x in records(n, n):
        want = float(np.median(x))
        assert median_inplace(x.copy()) == want
        assert _median_bracketed(x, np.empty(n)) == want  # bracket and fallback paths
        block = 300
        nb = n // block
        if nb:
            med = np.median(x[: nb * block].reshape(nb, block)[:, :: block // 32], axis=1)
            tail = np.full(n - nb * block, med[-1])
            assert np.array_equal(
                block_baseline(x, block, 32), np.concatenate([np.repeat(med, block), tail])
            )
    x = np.arange(float(max(n, 3)))
    x[1] = np.nan
    assert math.isnan(block_baseline(x, 3, 32)[0])


@pytest.mark.parametrize("n", SIZES)
def test_linear_quantile_matches_numpy(n: int) -> None:
    from playmap.classify.drop_filter import quantile_linear

    if n == 0:
        return
    rng = np.random.default_rng(n)
    for x in records(n, n + 1):
        for q in (0.0, 0.1, 0.25, 0.5, 0.9, 1.0, float(rng.random())):
            before = x.copy()
            assert quantile_linear(x, q) == float(np.quantile(x, q))  # bit for bit
            assert np.array_equal(x, before)  # the input is left as it was
    x = np.arange(float(n))
    x[n // 2] = np.nan
    assert math.isnan(quantile_linear(x, 0.9)) and math.isnan(np.quantile(x, 0.9))


@pytest.mark.parametrize("n", SIZES)
def test_pairwise_sum_and_correlation_match_numpy(n: int) -> None:
    from playmap.classify.pattern_kernels import correlation, pairwise_sum

    rng = np.random.default_rng(n + 1)
    for x in records(n, n + 1):
        x = x * 10 ** rng.uniform(-3, 3) + rng.normal()
        assert pairwise_sum(x) == np.sum(x)
        for lag in (0, 1, 5, max(1, n // 3)):
            for length in (1, 50, n):
                got, want = correlation(x, lag, length), ref_correlation(x, lag, length)
                assert got == want or (math.isnan(got) and math.isnan(want))


@pytest.mark.parametrize("seed", range(6))
def test_pattern_search_matches_numpy(seed: int) -> None:
    from playmap.classify.pattern_kernels import slip_pattern

    rng = np.random.default_rng(seed)
    c = ClassifierConfig()
    f0 = 146.8
    patterns = [
        np.arange(40) / f0 * (1 + rng.normal(scale=0.005)),  # Helmholtz, slightly off-pitch
        np.sort(np.concatenate([np.arange(30), np.arange(30) + 0.37]) / f0),  # double slip
        np.arange(20) * 2.0 / f0,  # one slip every two periods
        np.sort(rng.uniform(0.0, 0.1, 35)),  # aperiodic
        np.arange(40) / f0 + rng.normal(scale=0.03 / f0, size=40),  # jittered
        np.arange(12) / f0 + rng.normal(scale=0.025 / f0, size=12),  # jittered, a short window
        np.concatenate([[0.0], np.cumsum(np.tile([0.9, 1.1], 8))]) / f0,  # two-period intervals
        np.arange(3) / f0,
        np.empty(0),
    ]
    for t in patterns:
        args = (1.0 / f0, c.max_slips_per_pattern, c.max_pattern_periods)
        tols = (c.f0_search_tolerance, c.period_tolerance, c.pattern_fraction)
        got = slip_pattern(np.ascontiguousarray(t), *args, *tols)
        want = ref_find_pattern(t, f0, c)
        assert got[:2] == want[:2]
        assert got[2] == want[2] or (math.isnan(got[2]) and math.isnan(want[2]))


@pytest.mark.parametrize("n", [64, 301, 5000, 22050])
def test_peak_picking_matches_numpy(n: int) -> None:
    from playmap.classify.drop_filter import drop_filter, drop_peaks

    for x in records(n, n + 2):
        for w in (1, 5, 27):
            if n < 2 * w + 3:
                continue
            raw, q, _, _ = drop_filter(x, w, 97, 32)
            for floor in (0.0, 0.3, 2.0):
                for span in (1, 50, 97):
                    got = drop_peaks(raw, q, floor, w, span, 0.15, 44100.0)
                    want = ref_drop_peaks(raw, q, floor, w, span, 0.15, 44100.0)
                    for g, r in zip(got, want, strict=True):
                        assert np.array_equal(g, r)


def test_detector_matches_numpy_on_a_helmholtz_like_record() -> None:
    """The whole detector, compiled pieces included, against the numpy definitions."""
    from playmap.classify.drop_filter import drop_filter

    rng = np.random.default_rng(3)
    n, period, w = 22050, 300, 27
    x = 1.2 * (np.arange(n) % period) / period + rng.normal(scale=0.01, size=n)
    det = detect_drops(
        x,
        44100.0,
        147.0,
        window_s=w / 44100.0,
        local_threshold=0.15,
        local_window_periods=1.0,
        scale_quantile=0.9,
        min_drop_snr=6.0,
        min_drop_scale=0.03,
    )
    raw, q, _, block_max = drop_filter(x, w, period, 32)
    floor = max(6.0 * det.noise, 0.03 * float(np.quantile(block_max, 0.9)))
    want = ref_drop_peaks(raw, q, floor, w, period, 0.15, 44100.0)
    assert det.slip_s.size == pytest.approx(n / period, abs=2)  # one slip per period
    for g, r in zip((det.slip_s, det.drop, det.relative), want, strict=True):
        assert np.array_equal(g, r)


def test_compiled_classifier_survives_loading_from_the_numba_cache(tmp_path: Path) -> None:
    """The classifier in two fresh processes sharing a numba cache: the first compiles and
    caches, the second loads the machine code. (A recursive compiled function is loaded
    wrongly by numba's cache and segfaults the second process, numba issue 6061.)"""
    script = (
        "import numpy as np\n"
        "from playmap.classify import classify\n"
        "noise = np.random.default_rng(0).normal(0.0, 0.01, 22050)\n"
        "x = 1.2 * (np.arange(22050) % 300) / 300 + noise\n"
        "c = classify(x, 44100.0, 147.0, beta=0.1)\n"
        "print(c.regime.name, round(c.periodicity, 6))\n"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    outs = []
    for _ in range(2):
        done = subprocess.run(
            [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, done.stderr[-2000:]
        outs.append(done.stdout)
    assert outs[0] == outs[1]
    assert outs[0].split()[0] == "helmholtz"
