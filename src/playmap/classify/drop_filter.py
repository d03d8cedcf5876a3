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

__all__ = ["block_baseline", "candidate_peaks", "drop_filter", "noise_sigma", "step_filter"]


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
def block_baseline(q: np.ndarray, block: int, max_points: int) -> np.ndarray:
    """Per-block median of ``q`` (every ``max(1, block // max_points)``-th sample of each
    block), spread back over the samples; a trailing partial block takes the last median."""
    n = q.size
    out = np.empty(n)
    nb = n // block
    if nb == 0:
        out[:] = np.median(q)
        return out
    stride = max(1, block // max_points)
    med = 0.0
    for b in range(nb):
        med = np.median(q[b * block : (b + 1) * block : stride])
        out[b * block : (b + 1) * block] = med
    out[nb * block :] = med
    return out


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
    dev = np.abs(sub - np.median(sub))
    return 1.4826 * np.median(dev) / np.sqrt(6.0)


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
    q = raw - block_baseline(raw, block, max_points)
    nb = m // block
    if nb == 0:
        block_max = np.array([max(q.max(), 0.0)])
    else:
        block_max = np.empty(nb)
        for b in range(nb):
            block_max[b] = q[b * block : (b + 1) * block].max()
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
