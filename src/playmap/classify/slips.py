"""Slip detection: from the stick/slip state (simulations) or from bridge-force drops.

Numpy in, numpy out. Both detectors return slip times in seconds from the start of the
signal; :mod:`playmap.classify.regimes` turns either list into the same classification.

Bridge force. In Helmholtz motion the bridge force ramps up slowly and falls abruptly by
2 Z0 v_b / beta once per period, when the Helmholtz corner (born at the slip) reflects at the
bridge. Every slip sends such a corner, so a slip is an abrupt drop. The detector is a matched
step filter: the difference of the mean over the next ``w`` samples and the mean over the last
``w`` (one bow-bridge round trip, beta T, when beta is known: that boxcar cancels the
Schelleng ripples of period beta T). It is blind to DC, turns mains hum and the slow ramp into
a small offset (the ramp's is removed per period), averages broadband noise down by sqrt(w),
and reads a step smeared by a sensor roll-off at its full height as long as ``w`` exceeds the
rise time.
Its sign convention is found from the data (a sawtooth has rare large steps one way and long
small ramps the other), and its scale from the data too (a high quantile of the largest drop
per nominal period), so an unknown gain or inverted polarity changes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Samples per period that the per-period baseline's median reads (strided), at most.
BASELINE_POINTS = 32

__all__ = [
    "DropDetection",
    "StuckSlips",
    "detect_drops",
    "drop_signal",
    "range_max",
    "slips_from_stuck",
    "white_noise_sigma",
]


@dataclass(frozen=True)
class StuckSlips:
    """Slips found in the stick/slip state.

    Attributes
    ----------
    slip_s : float64 (k,), slip times, s: the middle of each slipping interval. In Helmholtz
        motion that is when the corner born at the slip reflects at the bridge, i.e. the
        bridge-force drop, so both paths time a slip alike. A fragmented flyback (merged
        fragments) is timed by the distance-weighted mean of its fragments' middles.
    onset_s : float64 (k,), slip onsets (first slipping sample), s.
    duration_s : float64 (k,), slip durations, s.
    relative : float64 (k,), each slip's strength over the strongest within the local window.
    """

    slip_s: np.ndarray
    onset_s: np.ndarray
    duration_s: np.ndarray
    relative: np.ndarray


def slips_from_stuck(
    stuck: np.ndarray,
    sample_rate_hz: float,
    f0_hz: float,
    *,
    min_slip_periods: float,
    min_stick_periods: float,
    min_slip_fraction: float,
    local_window_periods: float,
    slip_speed_m_s: np.ndarray | None = None,
    merge_periods: float = 0.0,
) -> StuckSlips:
    """Slips from the stick/slip state.

    A slip is a stuck -> not-stuck transition. Sticks shorter than ``min_stick_periods``
    nominal periods inside a slip are bridged (one slip, not two: numerical flicker). Slips
    shorter than ``min_slip_periods`` are flicker too. Slips shorter than ``min_slip_fraction``
    of the longest slip starting within ``local_window_periods`` either side are partial
    slips: they hardly move the string, leave no clear drop at the bridge, and are not
    counted. A record that starts sliding has no slip until its first stick ends; a slip
    still in progress when the record ends is incomplete and not counted.

    Parameters
    ----------
    stuck : bool (n,), True while the string sticks to the bow.
    sample_rate_hz, f0_hz : sample rate and nominal fundamental, Hz.
    """
    st = np.asarray(stuck, dtype=bool)
    none = StuckSlips(np.empty(0), np.empty(0), np.empty(0), np.empty(0))
    if st.size < 2:
        return none
    period_samples = sample_rate_hz / f0_hz
    edges = np.diff(st.view(np.int8))
    starts = np.flatnonzero(edges == -1) + 1  # first slipping sample
    ends = np.flatnonzero(edges == 1) + 1  # first stuck sample after a slip
    if not st[0]:
        ends = ends[1:]  # the initial slide is not a slip
    if ends.size < starts.size:
        ends = np.append(ends, st.size)
    if starts.size == 0:
        return none
    # bridge short sticks: the stick between slip i-1 and slip i lasts starts[i] - ends[i-1]
    gap = starts[1:] - ends[:-1]
    keep_start = np.concatenate([[True], gap >= min_stick_periods * period_samples])
    keep_end = np.concatenate([keep_start[1:], [True]])
    starts, ends = starts[keep_start], ends[keep_end]
    dur = (ends - starts).astype(np.float64)
    keep = dur >= min_slip_periods * period_samples
    starts, ends, dur = starts[keep], ends[keep], dur[keep]
    if starts.size == 0:
        return none
    # a slip still sliding when the record ends is incomplete: its middle (the time) and its
    # size are unknown, so it is left out (with any fragments merged into it below)
    open_at_end = bool(not st[-1] and ends[-1] == st.size)
    centre = starts + 0.5 * dur
    if slip_speed_m_s is None:
        strength = dur
    else:
        speed = np.abs(np.asarray(slip_speed_m_s, dtype=np.float64)[: st.size])
        # distance slid during each slip [start, end), in samples x m/s
        bounds = np.stack([starts, ends], axis=1).ravel()
        strength = np.add.reduceat(speed, np.minimum(bounds, speed.size - 1))[::2]
    if merge_periods > 0.0 and starts.size > 1:
        # fragments of one flyback (re-sticks inside it) are one slip: a slip starting less
        # than merge_periods after the previous one joins it
        new_group = np.concatenate([[True], np.diff(starts) >= merge_periods * period_samples])
        first = np.flatnonzero(new_group)
        group = np.cumsum(new_group) - 1
        # the group is timed by the distance-weighted mean of its fragments' middles: the
        # bridge sees one drop, centred where the flyback's sliding is centred
        order = np.lexsort((-strength, group))
        best = order[np.concatenate([[True], group[order][1:] != group[order][:-1]])]
        total = np.add.reduceat(strength, first)
        weight = strength if bool(np.all(total > 0.0)) else np.ones_like(strength)
        centre = np.add.reduceat(centre * weight, first) / np.add.reduceat(weight, first)
        strength = total
        starts, ends = starts[best], ends[best]
        dur = (ends - starts).astype(np.float64)
    if open_at_end:
        starts, dur, centre, strength = starts[:-1], dur[:-1], centre[:-1], strength[:-1]
        if starts.size == 0:
            return none
    span = local_window_periods * period_samples
    lo = np.searchsorted(starts, starts - span, side="left")
    hi = np.searchsorted(starts, starts + span, side="right")
    relative = strength / range_max(strength, lo, hi)
    keep = relative >= min_slip_fraction
    onset, dur = starts[keep], dur[keep]
    return StuckSlips(
        centre[keep] / sample_rate_hz,
        onset / sample_rate_hz,
        dur / sample_rate_hz,
        relative[keep],
    )


def drop_signal(x: np.ndarray, w: int) -> np.ndarray:
    """Step filter ``d[i] = mean(x[i : i + w]) - mean(x[i - w : i])``, for ``i = w .. n - w``.

    Output ``k`` belongs to sample ``k + w``. A step of height ``h`` at sample ``i`` gives a
    triangular response peaking at ``h`` at ``k = i - w``; a ramp of slope ``s`` per sample gives
    ``s w``; a constant gives 0.
    """
    from playmap.classify.drop_filter import step_filter

    return step_filter(np.ascontiguousarray(x, dtype=np.float64), int(w))


@dataclass(frozen=True)
class DropDetection:
    """Slips found as bridge-force drops.

    Attributes
    ----------
    slip_s : float64 (k,), drop times (step centre), s.
    drop : float64 (k,), drop heights in the signal's units (polarity removed), each over
        the filter's level on the ramp beside it.
    relative : float64 (k,), each drop over the largest within the local window.
    polarity : +1 if the signal falls at slips, -1 if it was inverted.
    scale : the typical large drop per period, signal units (the threshold reference).
    noise : standard deviation of the step-filter output due to broadband noise
        (:func:`white_noise_sigma` x sqrt(2 / w)), signal units.
    window_samples : step-filter half-width ``w``.
    drop_signal : the polarity-corrected filter output (positive at drops), aligned so that
        element ``k`` belongs to sample ``k + window_samples``.
    """

    slip_s: np.ndarray
    drop: np.ndarray
    relative: np.ndarray
    polarity: int
    scale: float
    noise: float
    window_samples: int
    drop_signal: np.ndarray


def white_noise_sigma(x: np.ndarray, max_samples: int = 4096) -> float:
    """Standard deviation of the broadband noise in ``x``, from the second difference.

    ``1.4826 MAD(x[i+1] - 2 x[i] + x[i-1]) / sqrt(6)``: the second difference cancels ramps
    and anything smooth at the sample scale, the median ignores the rare sharp drops, and
    sqrt(6) turns it back into the noise of ``x`` for white noise. Computed on at most
    ``max_samples`` evenly strided points (a floor needs no more).
    """
    from playmap.classify.drop_filter import noise_sigma

    return float(noise_sigma(np.ascontiguousarray(x, dtype=np.float64), int(max_samples)))


def detect_drops(
    bridge_force: np.ndarray,
    sample_rate_hz: float,
    f0_hz: float,
    *,
    window_s: float,
    local_threshold: float,
    local_window_periods: float,
    scale_quantile: float,
    min_drop_snr: float,
    min_drop_scale: float,
    absolute_floor: float | None = None,
) -> DropDetection:
    """Find slips as abrupt drops of the bridge force.

    A slip is a local maximum of the (polarity-corrected) step-filter output that is larger
    than ``local_threshold`` times the largest drop within ``local_window_periods`` nominal
    periods either side (so a weak secondary slip next to a strong main one still counts, while
    residual ripple does not), larger than ``min_drop_snr`` noise standard deviations of the
    filter output, larger than ``min_drop_scale`` times the record's typical large drop
    (``scale``: hum and junk in quiet stretches are not slips). A record whose typical large
    drop ``scale`` is below ``absolute_floor`` (if given) has no slips at all. Peaks closer
    than the filter half-width are one slip (the larger kept).

    Parameters
    ----------
    bridge_force : float (n,), any units, gain and sign unknown.
    sample_rate_hz, f0_hz : sample rate and nominal fundamental, Hz.
    window_s : step-filter half-width, s.
    scale_quantile : quantile, over nominal periods, of each period's largest drop that
        defines ``scale`` (reported; a scale below the noise floor means no slips at all).
    """
    from playmap.classify.drop_filter import drop_filter, drop_peaks, quantile_linear

    x = np.ascontiguousarray(bridge_force, dtype=np.float64)
    w = max(1, int(round(window_s * sample_rate_hz)))
    period = sample_rate_hz / f0_hz
    block = max(1, int(round(period)))
    # the step filter, its polarity (sign of the skew: rare large drops), the per-period
    # baseline (the filter's response to the slow ramp between slips, about -beta x drop for
    # a window of beta T, which would otherwise bias every drop down) and per-period maxima
    raw, q, polarity, block_max = drop_filter(x, w, block, BASELINE_POINTS)
    if q.size < 3:
        return DropDetection(np.empty(0), np.empty(0), np.empty(0), 1, 0.0, 0.0, w, q)
    scale = float(quantile_linear(block_max, float(scale_quantile)))  # np.quantile's value
    noise = white_noise_sigma(x) * np.sqrt(2.0 / w)
    detection = DropDetection(np.empty(0), np.empty(0), np.empty(0), polarity, scale, noise, w, q)
    if not scale > min_drop_snr * noise:
        return detection
    if absolute_floor is not None and not scale > absolute_floor:
        return detection
    floor = max(min_drop_snr * noise, min_drop_scale * scale)
    # local maxima above the floor, merged within the filter half-width (the largest kept);
    # each drop's height over the ramp right beside it (the per-period median is only a
    # screen: slips filling much of a period lift it and bias weak drops down), over the
    # largest drop within +-local_window_periods, and timed by a parabola through the three
    # samples round its peak (compiled: drop_filter.drop_peaks)
    span = max(1, int(round(local_window_periods * period)))
    slip_s, drop, relative = drop_peaks(raw, q, floor, w, span, local_threshold, sample_rate_hz)
    return DropDetection(slip_s, drop, relative, polarity, scale, noise, w, q)


def range_max(vals: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``max(vals[lo[i]:hi[i]])`` for every i (non-empty ranges), by a sparse table."""
    n = vals.size
    if n == 0:
        return vals.copy()
    table = [vals]
    k = 1
    while 2 * k <= n:
        prev = table[-1]
        table.append(np.maximum(prev[: prev.size - k], prev[k:]))
        k *= 2
    length = hi - lo
    level = np.floor(np.log2(np.maximum(length, 1))).astype(np.int64)
    out = np.empty(n)
    for j in np.unique(level):
        sel = level == j
        t = table[j]
        a = lo[sel]
        b = hi[sel] - (1 << j)
        out[sel] = np.maximum(t[a], t[b])
    return out
