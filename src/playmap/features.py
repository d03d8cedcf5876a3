"""Robust waveform features shared by tests, the diagnosis and reports (numpy only).

Bowed strings depend sensitively on their parameters (physics.md §6b), so comparisons use
features that survive small changes: the period-averaged, phase-aligned steady waveform rather
than samples.
"""

from __future__ import annotations

import numpy as np


def period_average(
    signal: np.ndarray,
    sample_rate_hz: float,
    period_s: float,
    *,
    n_periods: int = 20,
    n_points: int = 256,
) -> np.ndarray:
    """Average of the last ``n_periods`` periods on ``n_points`` phase points, aligned so the
    centre of the steepest fall (the Helmholtz slip seen at the bridge) is at phase 0.

    The signal is resampled at exact (fractional) period multiples by linear interpolation,
    so the result does not depend on the sample rate beyond the waveform itself.
    """
    x = np.asarray(signal, dtype=float)
    period = period_s * sample_rate_hz
    span = n_periods * period
    if x.size < span + 2:
        raise ValueError("signal shorter than the requested number of periods")
    start = x.size - 1 - span
    phase = np.arange(n_periods * n_points) / n_points  # in periods
    t = start + phase * period
    folded = np.interp(t, np.arange(x.size), x).reshape(n_periods, n_points).mean(axis=0)
    # align: the centre of the fall at index 0, the centroid of the falling slope within a
    # 16th of a period of its steepest point (the steepest point alone jumps between the
    # points of a fall that is nearly as steep over several of them)
    fall = folded - np.roll(folded, -1)  # fall from point i to i + 1
    steepest = int(np.argmax(fall))
    offsets = np.arange(-(n_points // 32), n_points // 32 + 1)
    weight = np.clip(fall[(steepest + offsets) % n_points], 0.0, None)
    centre = steepest + 0.5 + float(np.sum(weight * offsets) / np.sum(weight))
    phase_points = (centre + np.arange(n_points)) % n_points
    return np.interp(phase_points, np.arange(n_points + 1), np.append(folded, folded[0]))


def normalised_rms_difference(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of ``a - b`` over the RMS of ``a`` (``a`` the reference)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(a**2)))
