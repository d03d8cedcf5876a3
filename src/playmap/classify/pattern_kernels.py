"""Compiled pieces of the regime judgement (:mod:`playmap.classify.regimes`).

The periodicity score and the pattern search each make dozens of numpy calls on short
arrays per run, and the call overhead, not the arithmetic, was most of their 0.15 ms on a
0.5 s record. Here each is one compiled function doing the numpy code's arithmetic in the
numpy code's order: sums pairwise exactly as ``np.add.reduce`` sums a contiguous float64
array, medians as order statistics. So every result is bit for bit the numpy one
(``tests/test_classify.py`` checks both against their numpy definitions).

Imported lazily: ``import playmap.classify`` does not load numba.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from playmap.classify.drop_filter import median_inplace

__all__ = ["correlation", "pairwise_sum", "slip_pattern"]

#: numpy's pairwise-summation block (``PW_BLOCKSIZE``): below it, 8 interleaved partial sums.
_BLOCK = 128


@njit(cache=True, nogil=True)
def _block_sum(a: np.ndarray, start: int, n: int) -> float:
    """numpy's sum of ``a[start : start + n]`` for ``n <= 128`` (no further split)."""
    if n < 8:
        res = 0.0
        for i in range(start, start + n):
            res += a[i]
        return res
    r0 = a[start]
    r1 = a[start + 1]
    r2 = a[start + 2]
    r3 = a[start + 3]
    r4 = a[start + 4]
    r5 = a[start + 5]
    r6 = a[start + 6]
    r7 = a[start + 7]
    i = 8
    while i < n - n % 8:
        j = start + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[start + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def pairwise_sum(a: np.ndarray) -> float:
    """``np.sum(a)`` of a contiguous float64 array, in numpy's pairwise order: a stretch
    longer than 128 is split at half its length (rounded down to a multiple of 8) and the
    two halves' sums are added.

    The split is walked with an explicit stack, not by recursion: numba's cache loads a
    recursive function's machine code wrongly (numba issue 6061; the second process
    segfaults).
    """
    n = a.size
    if n <= _BLOCK:
        return _block_sum(a, 0, n)
    # each stack entry: a stretch and how far it is (0: new, 1: left half done, 2: both)
    starts = np.empty(64, dtype=np.int64)
    sizes = np.empty(64, dtype=np.int64)
    stage = np.zeros(64, dtype=np.int64)
    sums = np.empty(64)
    top = 0
    starts[0] = 0
    sizes[0] = n
    done = 0  # sums of finished stretches awaiting their sibling
    while top >= 0:
        s = starts[top]
        m = sizes[top]
        if m <= _BLOCK:
            sums[done] = _block_sum(a, s, m)
            done += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if stage[top] == 0:
            stage[top] = 1
            top += 1
            starts[top], sizes[top], stage[top] = s, half, 0
        elif stage[top] == 1:
            stage[top] = 2
            top += 1
            starts[top], sizes[top], stage[top] = s + half, m - half, 0
        else:
            done -= 1
            sums[done - 1] = sums[done - 1] + sums[done]
            top -= 1
    return sums[0]


@njit(cache=True, nogil=True)
def correlation(x: np.ndarray, lag: int, length: int) -> float:
    """Correlation of the last ``length`` samples of ``x`` with the same stretch ``lag``
    samples earlier (means removed); NaN if ``lag < 1``, ``x`` is too short or flat."""
    if lag < 1 or length < 2 or x.size < lag + 8:
        return np.nan
    length = min(length, x.size - lag)
    end = x.size
    a = x[end - length :].copy()
    b = x[end - length - lag : end - lag].copy()
    mean_a = pairwise_sum(a) / length
    mean_b = pairwise_sum(b) / length
    for i in range(length):
        a[i] = a[i] - mean_a
        b[i] = b[i] - mean_b
    aa = np.empty(length)
    bb = np.empty(length)
    ab = np.empty(length)
    for i in range(length):
        aa[i] = a[i] * a[i]
        bb[i] = b[i] * b[i]
        ab[i] = a[i] * b[i]
    den = math.sqrt(pairwise_sum(aa) * pairwise_sum(bb))
    return pairwise_sum(ab) / den if den > 0.0 else np.nan


@njit(cache=True, nogil=True)
def slip_pattern(
    t: np.ndarray,
    period_nom_s: float,
    max_slips: int,
    max_periods: int,
    f0_search_tolerance: float,
    period_tolerance: float,
    pattern_fraction: float,
) -> tuple[int, int, float]:
    """The search of :func:`playmap.classify.regimes.find_pattern`: ``(m, p, period_s)``,
    m slips every p periods of ``period_s``; ``m = 0`` if the slip times are aperiodic."""
    n = t.size
    rep = np.empty(max(n, 1))
    for m in range(1, max_slips + 1):
        if n < m + 2:
            break
        k = n - m
        for i in range(k):
            rep[i] = t[m + i] - t[i]
        med = median_inplace(rep[:k].copy())
        p = int(np.rint(med / period_nom_s))
        if p < 1 or p > max_periods:
            continue
        if abs(med / (p * period_nom_s) - 1.0) > f0_search_tolerance:
            continue
        fits = 0
        for i in range(k):
            fits += abs(rep[i] - med) <= period_tolerance * med
        if fits / k < pattern_fraction:
            continue
        g = _gcd(m, p)
        if g > 1 and _jitter_only(t, m, m // g):
            continue
        return m, p, med / p
    return 0, 0, np.nan


@njit(cache=True, nogil=True)
def _gcd(a: int, b: int) -> int:
    while b:
        a, b = b, a % b
    return a


#: A pattern with a common factor (2 slips in 2 periods) is the reduced one (1 in 1) with
#: jittered slip times unless its extra positions explain at least this share of the timing
#: residual that the reduced pattern leaves (:func:`_jitter_only`).
EXPLAINED_FRACTION = 0.8


@njit(cache=True, nogil=True)
def _timing_residual(t: np.ndarray, m: int) -> float:
    """Least-squares residual of ``t[i] = P (i // m) + c[i % m]``: slip times of a pattern
    of m slips a repeat, one repeat length P and a time for each of its m positions (the
    pooled within-position regression), s^2."""
    n = t.size
    sx = np.zeros(m)
    st = np.zeros(m)
    count = np.zeros(m)
    for i in range(n):
        r = i % m
        sx[r] += i // m
        st[r] += t[i] - t[0]
        count[r] += 1.0
    sxx = 0.0
    sxt = 0.0
    for i in range(n):
        r = i % m
        dx = i // m - sx[r] / count[r]
        sxx += dx * dx
        sxt += dx * (t[i] - t[0] - st[r] / count[r])
    slope = sxt / sxx if sxx > 0.0 else 0.0
    rss = 0.0
    for i in range(n):
        r = i % m
        e = (t[i] - t[0] - st[r] / count[r]) - slope * (i // m - sx[r] / count[r])
        rss += e * e
    return rss


@njit(cache=True, nogil=True)
def _jitter_only(t: np.ndarray, m: int, m_reduced: int) -> bool:
    """Whether a pattern of m slips in p periods with a common factor (2 in 2, 3 in 3, 4 in 2)
    is only the reduced one (m/g slips in p/g periods) with jittered slip times.

    Jitter moves a repeat's length by the same amount however many periods it spans, while
    the relative tolerance grows with the span, so a jittered Helmholtz run can fit "2 slips
    every 2 periods" by chance. The slip times are fitted with each pattern (a repeat length
    and a time for each position in the repeat; the reduced pattern is the longer one with its
    g parts alike), and the longer pattern is kept only where its extra positions explain at
    least :data:`EXPLAINED_FRACTION` of the reduced fit's residual: nearly all of it for a
    real pattern (intervals of 0.9 and 1.1 periods in turn), about ``(m - m/g) / n`` for
    jitter. With too few slips to tell (under two repeats and two spare), it is kept."""
    n = t.size
    if n - m - 1 < 2 or n < 2 * m:
        return False
    reduced = _timing_residual(t, m_reduced)
    if reduced <= 0.0:
        return True
    full = _timing_residual(t, m)
    return (reduced - full) < EXPLAINED_FRACTION * reduced
