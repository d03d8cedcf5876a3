"""Compiled O(n) passes of the bridge-force slip detector (:mod:`playmap.classify.slips`).

The step filter, its polarity, the per-period baseline and maxima, the noise floor and the
candidate peaks each read the whole record. In numpy that is a dozen passes, each with its
temporary arrays, and together they cost about 0.4 ms on a 0.5 s record at 44.1 kHz, half
the classifier's time. Here each is one loop, with no temporaries. The arithmetic is the numpy
code's, operation for operation: sequential sums as in ``np.cumsum``, and medians as order
statistics. So every output is bit for bit the numpy one, except the record mean, which only
decides the sign of the skew (``tests/test_classify.py`` checks the identity).

Imported lazily by :mod:`playmap.classify.slips`: ``import playmap.classify`` does not load
numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "block_baseline",
    "candidate_peaks",
    "drop_filter",
    "drop_peaks",
    "median_inplace",
    "noise_sigma",
    "quantile_linear",
    "step_filter",
]


@njit(cache=True, nogil=True)
def step_filter(x: np.ndarray, w: int) -> np.ndarray:
    """``d[k] = mean(x[k + w : k + 2 w]) - mean(x[k : k + w])`` for ``k = 0 .. n - 2 w``
    (see :func:`playmap.classify.slips.drop_signal`); empty if ``n < 2 w + 1``."""
    n = x.size
    if n < 2 * w + 1:
        return np.empty(0)
    c = np.empty(n + 1)
    c[0] = 0.0
    acc = 0.0
    for i in range(n):
        acc += x[i]
        c[i + 1] = acc
    m = n - 2 * w + 1
    d = np.empty(m)
    for k in range(m):
        d[k] = (c[2 * w + k] - 2.0 * c[w + k] + c[k]) / w
    return d


@njit(cache=True, nogil=True)
def _strided_median(q: np.ndarray, start: int, stop: int, stride: int, buf: np.ndarray) -> float:
    """``np.median(q[start:stop:stride])`` (NaN if any is NaN), from ranks.

    Each value's rank (values below it, plus equal ones before it) is counted without a
    branch, so a block's few dozen points cost no mispredicted jumps (a selection on fresh
    data mispredicts about every other comparison); the order statistics, and so the result,
    are those of any sort.
    """
    n = 0
    for i in range(start, stop, stride):
        v = q[i]
        if v != v:
            return np.nan
        buf[n] = v
        n += 1
    h = n // 2
    lower = upper = 0.0
    for i in range(n):
        v = buf[i]
        rank = 0
        for j in range(n):
            rank += (buf[j] < v) | ((buf[j] == v) & (j < i))
        if rank == h:
            upper = v
        elif rank == h - 1:
            lower = v
    if n % 2:
        return upper
    return (lower + upper) / 2


@njit(cache=True, nogil=True)
def _block_medians(q: np.ndarray, block: int, max_points: int) -> np.ndarray:
    """The per-block medians of :func:`block_baseline` (``n // block`` of them)."""
    nb = q.size // block
    stride = max(1, block // max_points)
    buf = np.empty((block + stride - 1) // stride)
    med = np.empty(nb)
    for b in range(nb):
        med[b] = _strided_median(q, b * block, (b + 1) * block, stride, buf)
    return med


@njit(cache=True, nogil=True)
def block_baseline(q: np.ndarray, block: int, max_points: int) -> np.ndarray:
    """Per-block median of ``q`` (every ``max(1, block // max_points)``-th sample of each
    block), spread back over the samples; a trailing partial block takes the last median."""
    n = q.size
    out = np.empty(n)
    nb = n // block
    if nb == 0:
        out[:] = np.median(q)
        return out
    med = _block_medians(q, block, max_points)
    for b in range(nb):
        out[b * block : (b + 1) * block] = med[b]
    out[nb * block :] = med[nb - 1]
    return out


@njit(cache=True, nogil=True)
def _select(a: np.ndarray, k: int) -> float:
    """The ``k``-th smallest of ``a`` (no NaN), reordering ``a`` so that
    ``a[:k] <= a[k] <= a[k + 1:]``: quickselect, median-of-three pivot, two-sided partition
    (equal values split evenly, so repeated values cost nothing extra)."""
    lo = 0
    hi = a.size - 1
    while hi > lo:
        mid = (lo + hi) >> 1
        if a[mid] < a[lo]:
            a[mid], a[lo] = a[lo], a[mid]
        if a[hi] < a[lo]:
            a[hi], a[lo] = a[lo], a[hi]
        if a[hi] < a[mid]:
            a[hi], a[mid] = a[mid], a[hi]
        pivot = a[mid]
        i = lo
        j = hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]


@njit(cache=True, nogil=True)
def _middle(a: np.ndarray, k: int, odd: bool) -> float:
    """The ``k``-th smallest of ``a`` if ``odd``, else its mean with the ``(k - 1)``-th
    (``k >= 1``), as ``np.median`` averages the two middle values; reorders ``a``."""
    upper = _select(a, k)
    if odd:
        return upper
    return (_largest_left(a, k) + upper) / 2


@njit(cache=True, nogil=True)
def _largest_left(a: np.ndarray, k: int) -> float:
    """The ``(k - 1)``-th smallest of ``a`` (``k >= 1``) once :func:`_select` has put the
    ``k``-th at ``a[k]``: the largest of ``a[:k]``."""
    lower = a[0]
    for i in range(1, k):
        if a[i] > lower:
            lower = a[i]
    return lower


@njit(cache=True, nogil=True)
def quantile_linear(a: np.ndarray, q: float) -> float:
    """``np.quantile(a, q)`` (its default ``linear`` method) of a non-empty 1-D array, for
    ``0 <= q <= 1``; NaN if any value is. The same two order statistics and numpy's own
    interpolation (``_lerp``: from the upper one when the weight is 1/2 or more), so the
    value is bit for bit numpy's, without its 20-100 us of Python per call."""
    n = a.size
    for i in range(n):
        if a[i] != a[i]:
            return np.nan
    work = a.copy()
    v = (n - 1) * q
    if v >= n - 1:  # numpy takes the last value twice, with the weight v + 1
        hi = n - 1
        lo = hi
        gamma = v + 1.0
    else:
        prev = np.floor(v)
        lo = int(prev)
        hi = lo + 1
        gamma = v - prev
    upper = _select(work, hi)
    lower = _largest_left(work, hi) if lo < hi else upper
    diff = upper - lower
    if gamma >= 0.5:
        return upper - diff * (1.0 - gamma)
    return lower + diff * gamma


@njit(cache=True, nogil=True)
def median_inplace(a: np.ndarray) -> float:
    """``np.median(a)`` of a non-empty array without NaN, reordering ``a``."""
    return _middle(a, a.size // 2, a.size % 2 == 1)


#: Sample size of :func:`_median_bracketed`'s bracket, and its half-width in sample ranks.
_BRACKET_SAMPLE = 511
_BRACKET_HALF = 32


@njit(cache=True, nogil=True)
def _median_bracketed(a: np.ndarray, work: np.ndarray) -> float:
    """``np.median(a)`` of an array without NaN (``a`` unchanged; ``work``: scratch, a.size).

    Selection on fresh data is bound by mispredicted branches, so the median is bracketed
    first (Floyd-Rivest): two order statistics of an evenly strided sample of 511 that should
    lie either side of the middle; one branch-free pass counts what lies below the bracket
    and gathers what lies in it (a few per cent of the values), and only those are selected.
    If the middle falls outside the bracket (unlikely; or few values), the whole array is.
    The order statistics, and so the value, are exact either way.
    """
    n = a.size
    k = n // 2
    if n > 4 * _BRACKET_SAMPLE:
        step = n // _BRACKET_SAMPLE
        sample = np.empty(_BRACKET_SAMPLE)
        for i in range(_BRACKET_SAMPLE):
            sample[i] = a[i * step]
        mid = _BRACKET_SAMPLE // 2
        high = _select(sample, mid + _BRACKET_HALF)
        low = _select(sample[: mid + _BRACKET_HALF], mid - _BRACKET_HALF)
        below = 0
        m = 0
        for i in range(n):
            v = a[i]
            below += v < low
            work[m] = v
            m += (v >= low) & (v <= high)
        # the middle one (two when n is even) must be among the gathered values
        first = k - 1 if n % 2 == 0 else k
        if below <= first and k < below + m:
            return _middle(work[:m], k - below, n % 2 == 1)
    work[:n] = a
    return median_inplace(work[:n])


@njit(cache=True, nogil=True)
def noise_sigma(x: np.ndarray, max_samples: int) -> float:
    """Broadband noise of ``x`` from its second difference, on at most ``max_samples``
    evenly strided points (see :func:`playmap.classify.slips.white_noise_sigma`)."""
    n = x.size
    if n < 3:
        return 0.0
    stride = max(1, (n - 2) // max_samples)
    count = (n - 2 + stride - 1) // stride
    sub = np.empty(count)
    for k in range(count):
        j = k * stride
        sub[k] = x[j + 2] - 2.0 * x[j + 1] + x[j]
    for k in range(count):
        if sub[k] != sub[k]:
            return np.nan
    work = np.empty(count)
    med = _median_bracketed(sub, work)
    dev = np.empty(count)
    for k in range(count):
        dev[k] = np.abs(sub[k] - med)
    return 1.4826 * _median_bracketed(dev, work) / np.sqrt(6.0)


@njit(cache=True, nogil=True)
def drop_filter(
    x: np.ndarray, w: int, block: int, max_points: int
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """The detector's filtering: ``(raw, q, polarity, block_max)``.

    ``raw``: the step filter with drops positive (``polarity`` -1 if the record was
    inverted, read from the sign of the filter output's skew); ``q``: ``raw`` less its
    per-period baseline; ``block_max``: the largest ``q`` of each whole period (of an empty
    record's one partial period: its maximum, at least 0). Empty arrays when the record is
    shorter than the filter.
    """
    d = step_filter(x, w)
    m = d.size
    if m < 3:
        return d, d, 1, np.zeros(1)
    mean = d.mean()
    skew = 0.0
    for k in range(m):
        dc = d[k] - mean
        skew += dc * dc * dc
    polarity = -1 if skew > 0.0 else 1
    raw = -d if polarity == 1 else d
    nb = m // block
    if nb == 0:
        q = raw - block_baseline(raw, block, max_points)
        return raw, q, polarity, np.array([max(q.max(), 0.0)])
    # q = raw - block_baseline(raw, ...), and each whole block's maximum, in one pass
    med = _block_medians(raw, block, max_points)
    q = np.empty(m)
    block_max = np.empty(nb)
    for b in range(nb):
        top = -np.inf
        for k in range(b * block, (b + 1) * block):
            v = raw[k] - med[b]
            q[k] = v
            if v > top or v != v:
                top = v
        block_max[b] = top
    for k in range(nb * block, m):
        q[k] = raw[k] - med[nb - 1]
    return raw, q, polarity, block_max


@njit(cache=True, nogil=True)
def candidate_peaks(q: np.ndarray, floor: float) -> np.ndarray:
    """Indices ``i`` (1 .. n-2) where ``q[i] > floor``, ``q[i] >= q[i - 1]`` and
    ``q[i] > q[i + 1]``: the local maxima above the floor, first sample of a plateau."""
    out = np.empty(q.size, dtype=np.int64)
    k = 0
    for i in range(1, q.size - 1):
        v = q[i]
        if v > floor and v >= q[i - 1] and v > q[i + 1]:
            out[k] = i
            k += 1
    return out[:k]


@njit(cache=True, nogil=True)
def _median5(a: np.ndarray) -> float:
    """``np.sort(a)[2]`` of five values, in place (NaN sorts last, as in numpy)."""
    k = 0  # the non-NaN values, insertion-sorted into a[:k]
    for i in range(5):
        v = a[i]
        if v != v:
            continue
        j = k
        while j > 0 and a[j - 1] > v:
            a[j] = a[j - 1]
            j -= 1
        a[j] = v
        k += 1
    return a[2] if k >= 3 else np.nan


@njit(cache=True, nogil=True)
def drop_peaks(
    raw: np.ndarray,
    q: np.ndarray,
    floor: float,
    w: int,
    span: int,
    local_threshold: float,
    sample_rate_hz: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The detector's peak picking, from the filter outputs to ``(slip_s, drop, relative)``
    (see :func:`playmap.classify.slips.detect_drops`).

    In order: local maxima of ``q`` above ``floor``; peaks closer than ``w`` merged, the
    largest kept (the first of equals); each drop's height over the ramp beside it (the lower
    of the medians of 5 ``raw`` samples over ``[w, 1.5 w]`` either side), kept above
    ``floor``; each over the largest within ``span`` samples either side, kept at
    ``local_threshold`` or more; the time of each from a parabola through the three samples
    round its peak. The same arithmetic as the numpy definitions in ``tests``, in one pass
    over the peaks and no temporaries per peak but the 5-sample medians.
    """
    cand = candidate_peaks(q, floor)
    n_cand = cand.size
    # merge: a peak further than w from the previous one starts a new group
    merged = np.empty(n_cand, dtype=np.int64)
    n = 0
    for i in range(n_cand):
        p = cand[i]
        if i == 0 or p - cand[i - 1] > w:
            merged[n] = p
            n += 1
        elif q[p] > q[merged[n - 1]]:
            merged[n - 1] = p
    # height over the ramp beside each drop
    last = raw.size - 1
    side = np.empty(5)
    peak = np.empty(n, dtype=np.int64)
    vals = np.empty(n)
    m = 0
    for i in range(n):
        p = merged[i]
        for j in range(5):
            side[j] = raw[min(max(p - (w + (w // 2 * j) // 4), 0), last)]
        left = _median5(side)
        for j in range(5):
            side[j] = raw[min(max(p + (w + (w // 2 * j) // 4), 0), last)]
        right = _median5(side)
        if left != left or right != right:
            level = np.nan
        else:
            level = min(left, right)
        v = raw[p] - level
        if v > floor:
            peak[m] = p
            vals[m] = v
            m += 1
    # each over the largest within +-span (the windows only move right: two pointers)
    slip_s = np.empty(m)
    drop = np.empty(m)
    relative = np.empty(m)
    k = 0
    lo = 0
    hi = 0
    for i in range(m):
        while peak[lo] < peak[i] - span:
            lo += 1
        while hi < m and peak[hi] <= peak[i] + span:
            hi += 1
        top = vals[lo]
        for j in range(lo + 1, hi):
            if vals[j] > top:
                top = vals[j]
        rel = vals[i] / top
        if rel >= local_threshold:
            p = peak[i]
            y0 = q[p - 1]
            y1 = q[p]
            y2 = q[p + 1]
            curv = y0 - 2.0 * y1 + y2
            frac = 0.5 * (y0 - y2) / curv if curv < 0.0 else 0.0
            frac = min(max(frac, -0.5), 0.5)
            slip_s[k] = (p + w + frac) / sample_rate_hz
            drop[k] = vals[i]
            relative[k] = rel
            k += 1
    return slip_s[:k], drop[:k], relative[:k]
