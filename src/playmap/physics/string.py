"""Derived string quantities and the digital filters of the travelling-wave loop.

Pure numpy/scipy. The loop's losses are given per round trip as ``L0 + L2 (f/f0)^2`` nepers
(see :class:`playmap.config.StringConfig`); each end reflects with ``-H(z)``, by default a
one-pole low-pass ``H(z) = g (1 - a) / (1 - a z^-1)`` whose gain ``g`` and pole ``a`` are solved
so that the loss is exact at the fundamental and at the reference frequency; its DC gain is
``g``, so a static deflection leaks. With ``string.rigid_at_dc`` the one-pole has unit gain at
DC, ``(1 - a) / (1 - a z^-1)``, and is followed by ``M(z) = g + (1 - g) (1 - p) / (1 - p z^-1)``:
the flat gain ``g`` above a corner (``string.dc_corner_f0``, half of f0 by default) and unit gain
at DC, so that a static deflection held by the bow is reflected whole, as by a termination that
is rigid at DC (a body's admittance vanishes there: physics.md, "Body / bridge termination");
``a`` and ``g`` are again solved for the two losses. ``|H| <= 1`` at every frequency either
way, so each reflection is passive and the loop cannot gain energy. The torsional lines always
use the plain one-pole.
"""

from __future__ import annotations

import cmath
import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from playmap.errors import InputError

#: Corner of the DC restoration ``M(z)``, as a fraction of f0. A loss at f0 that vanishes at DC
#: costs, by causality, a delay at DC beyond the one at f0 that the tuning allows for: the
#: termination then yields a little to a static force (as a body's spring does), by about the
#: f0 loss over the corner frequency. A low corner keeps the partials' losses where the
#: ``L0 + L2 (f/f0)^2`` model puts them but yields more; a high one the reverse. At f0 / 2,
#: for the default string (Q 500) the static stiffness is 0.7 % low and the second partial's
#: Q 13 % low (the default one-pole: 9 %); for a lossy one (Q 30 at f0) 15 % and 15 %
#: (at f0 / 4: 26 % and 5 %; at f0: 8 % and 38 %). docs/design/kernel.md, "Losses".
DC_RESTORE_CORNER = 0.5


class ReflectionFilter(NamedTuple):
    """One end's reflection ``H(z)`` (the loop applies ``-H``), in the kernel's steps:
    ``y1[n] = b0 x[n] + a1 y1[n-1]``, ``s[n] = p s[n-1] + (1 - p) y1[n]``, ``y = g y1 + (1 - g) s``
    with ``g`` = ``gain`` and ``p`` = ``restore_pole`` (``gain`` 1: the plain one-pole)."""

    b0: float
    a1: float
    gain: float
    restore_pole: float
    phase_delay_f0: float  # phase delay at the fundamental, samples


def reflection_response(filt: ReflectionFilter, omega: np.ndarray | float) -> np.ndarray:
    """Complex response of the reflection filter ``H`` at ``omega`` (rad/sample)."""
    z1 = np.exp(-1j * np.asarray(omega))
    one_pole = filt.b0 / (1.0 - filt.a1 * z1)
    p = filt.restore_pole
    restore = filt.gain + (1.0 - filt.gain) * (1.0 - p) / (1.0 - p * z1)
    return np.asarray(one_pole * restore)


def reflection_phase_delays(filt: ReflectionFilter, omega: np.ndarray) -> np.ndarray:
    """Phase delay (samples) of the reflection filter at each ``omega`` (rad/sample)."""
    omega = np.asarray(omega, dtype=float)
    if filt.gain == 1.0:  # the plain one-pole, in the closed form it always had
        return onepole_phase_delays(filt.a1, omega)
    return np.asarray(-np.angle(reflection_response(filt, omega)) / omega)


def onepole_phase_delay(a: float, omega: float) -> float:
    """Phase delay of the one-pole low-pass at ``omega`` (rad/sample), in samples."""
    if a == 0.0:
        return 0.0
    return math.atan2(a * math.sin(omega), 1.0 - a * math.cos(omega)) / omega


def onepole_phase_delays(a: float, omega: np.ndarray) -> np.ndarray:
    """Phase delay (samples) of the one-pole low-pass at each ``omega`` (rad/sample)."""
    if a == 0.0:
        return np.zeros_like(omega)
    return np.asarray(np.arctan2(a * np.sin(omega), 1.0 - a * np.cos(omega)) / omega)


def onepole_response(a: float, g: float, omega: np.ndarray | float) -> np.ndarray:
    """Complex response of ``g (1 - a) / (1 - a e^{-j omega})``."""
    z1 = np.exp(-1j * np.asarray(omega))
    return np.asarray(g * (1.0 - a) / (1.0 - a * z1))


def _onepole_pole(target: float, w0: float, wr: float, key: str) -> float:
    """The pole ``a`` of ``(1 - a) / (1 - a z^-1)`` whose loss at ``wr`` exceeds its loss at
    ``w0`` by ``target`` nepers: ``|H|^2 = (1 - a)^2 / (1 - 2 a cos w + a^2)``, so ``a`` is a
    root of ``a^2 - 2 p a + 1 = 0`` with ``p = (E cos w0 - cos wr) / (E - 1)``, ``E = e^{2T}``;
    the root inside (0, 1) is ``1 / (p + sqrt(p^2 - 1))``, computed from ``p - 1``. (A closed
    form: a root search would import ``scipy.optimize`` into every worker, a quarter of a
    second of its start.)"""
    if target <= 1e-15 or wr >= math.pi:
        return 0.0
    hi = 1.0 - 1e-9
    h0 = abs(complex(onepole_response(hi, 1.0, w0)))
    hr = abs(complex(onepole_response(hi, 1.0, wr)))
    if math.log(h0) - math.log(hr) < target:
        raise InputError(
            key,
            "the requested high-frequency loss cannot be realised at this sample rate; "
            "raise the Q at the reference frequency or the sample rate",
        )
    # p - 1 from 1 - cos w = 2 sin^2(w/2) and expm1: exact to rounding as a -> 1
    e_1 = math.expm1(2.0 * target)
    q = (2.0 * math.sin(0.5 * wr) ** 2 - (e_1 + 1.0) * 2.0 * math.sin(0.5 * w0) ** 2) / e_1
    return 1.0 / (1.0 + q + math.sqrt(max(q * (q + 2.0), 0.0)))


def _restore_gain(modulus: float, low_pass: complex) -> float:
    """The flat gain ``g`` for which ``|g + (1 - g) L| = modulus`` (``L`` the restoring
    low-pass's response): the root in (0, 1] of a quadratic in ``g``."""
    u = 1.0 - low_pass
    uu = abs(u) ** 2
    lu = (low_pass * u.conjugate()).real
    disc = lu * lu - uu * (abs(low_pass) ** 2 - modulus * modulus)
    return min(1.0, (-lu + math.sqrt(max(disc, 0.0))) / uu)


@functools.lru_cache(maxsize=1024)
def design_loss_filter(
    loss_f0_np: float,
    loss_ref_np: float,
    f0_hz: float,
    f_ref_hz: float,
    fs_hz: float,
    key: str,
    rigid_at_dc: bool = False,
    corner_f0: float = DC_RESTORE_CORNER,
) -> ReflectionFilter:
    """Reflection filter with ``-ln|H|`` = the given losses (nepers) at f0 and f_ref.

    ``rigid_at_dc``: unit gain at DC (the string's ends), the flat gain restored below a
    corner of ``corner_f0 f0``; else the plain one-pole ``g (1 - a) / (1 - a z^-1)``,
    whose DC gain is ``g`` (the torsional lines). With the restoration the pole and the flat
    gain are found by a few rounds of: the pole for the loss difference that the restoration
    leaves, then the gain that makes the loss at f0 exact (the restoration's own loss
    difference between f0 and f_ref is small, so this converges to rounding in a few rounds).
    Cached: every cell of a sweep and every run of a diagnosis asks for the same few filters."""
    w0 = 2.0 * math.pi * f0_hz / fs_hz
    wr = 2.0 * math.pi * f_ref_hz / fs_hz
    target = loss_ref_np - loss_f0_np
    if not rigid_at_dc:
        a = _onepole_pole(target, w0, wr, key)
        g = min(1.0, math.exp(-loss_f0_np) / abs(complex(onepole_response(a, 1.0, w0))))
        return ReflectionFilter(
            b0=g * (1.0 - a),
            a1=a,
            gain=1.0,
            restore_pole=0.0,
            phase_delay_f0=onepole_phase_delay(a, w0),
        )

    p = math.exp(-2.0 * math.pi * corner_f0 * f0_hz / fs_hz)
    low_0 = (1.0 - p) / (1.0 - p * cmath.exp(-1j * w0))
    low_r = (1.0 - p) / (1.0 - p * cmath.exp(-1j * wr))
    g = math.exp(-loss_f0_np)
    a = 0.0
    for _ in range(8):
        m0 = abs(g + (1.0 - g) * low_0)
        mr = abs(g + (1.0 - g) * low_r)
        a = _onepole_pole(target - (math.log(m0) - math.log(mr)), w0, wr, key)
        h0 = abs(complex(onepole_response(a, 1.0, w0)))
        g = _restore_gain(math.exp(-loss_f0_np) / h0, low_0)
    filt = ReflectionFilter(b0=1.0 - a, a1=a, gain=g, restore_pole=p, phase_delay_f0=0.0)
    got = -np.log(np.abs(reflection_response(filt, np.array([w0, wr]))))
    # without a pole (a loss flat in frequency) the restoration alone sets the loss at f_ref,
    # a little above the one asked for
    ref_ok = a == 0.0 or math.isclose(got[1], loss_ref_np, rel_tol=1e-9, abs_tol=1e-12)
    if not (g > 0.0 and math.isclose(got[0], loss_f0_np, rel_tol=1e-9, abs_tol=1e-12) and ref_ok):
        # a loss of the order of a neper a reflection (Q of a few): no flat gain restores DC
        # and still loses that much at f0; such an end keeps the plain one-pole
        return design_loss_filter(loss_f0_np, loss_ref_np, f0_hz, f_ref_hz, fs_hz, key, False)
    return filt._replace(phase_delay_f0=float(reflection_phase_delays(filt, np.array([w0]))[0]))


def lagrange3(delay: float) -> tuple[int, np.ndarray]:
    """Third-order Lagrange fractional delay: ``(m, h)`` with taps at ``m-1 .. m+2`` samples.

    ``y[t] = sum_k h[k] x[t - (m - 1 + k)]`` approximates ``x[t - delay]``. The reader is
    centred (fractional position in [1, 2) of the four taps), where Lagrange interpolation is
    passive and flattest. Requires ``delay >= 2``.
    """
    if not delay >= 2.0:
        raise ValueError(f"fractional delay {delay} must be >= 2 samples")
    m = int(math.floor(delay))
    d = delay - (m - 1)  # in [1, 2)
    h = np.empty(4)
    for k in range(4):
        c = 1.0
        for j in range(4):
            if j != k:
                c *= (d - j) / (k - j)
        h[k] = c
    return m, h


def allpass_phase_delay(a: float, omega: np.ndarray) -> np.ndarray:
    """Phase delay (samples) of the first-order allpass ``(a + z^-1)/(1 + a z^-1)``."""
    return allpass_phase_delays(np.array([a]), omega)[0]


def allpass_phase_delays(a: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Phase delays (samples), one row per coefficient in ``a``, at each ``omega`` (rad/sample)."""
    z1 = np.exp(-1j * np.asarray(omega))[None, :]
    a_col = np.asarray(a, dtype=float)[:, None]
    h = (a_col + z1) / (1.0 + a_col * z1)
    return np.asarray(-np.unwrap(np.angle(h), axis=-1) / np.asarray(omega)[None, :])


class Dispersion(NamedTuple):
    """A chain of ``sections`` identical first-order allpasses with coefficient ``a``."""

    sections: int
    a: float
    delay_correction: float  # samples to remove from the loop's plain delay


def lagrange_phase_delay(m: int, h: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Phase delay (samples) of the Lagrange reader ``(m, h)`` of :func:`lagrange3`."""
    k = np.arange(4) + (m - 1)
    resp = np.sum(h[None, :] * np.exp(-1j * np.outer(omega, k)), axis=1)
    return np.asarray(-np.angle(resp * np.exp(1j * omega * m)) / omega + m)


#: Dispersion fit tolerance: largest relative error of a partial's loop delay, so of its
#: frequency: 5e-4 = 0.05 % (under a cent). Cello D (B' = 6e-5) then needs 8 sections; large
#: B' (3e-4 and up) takes the 32-section maximum and stays within about 0.1 %.
DISPERSION_TOLERANCE = 5e-4

#: Range of the sections' coefficient (a stable allpass whose delay falls with frequency) and
#: of the delay taken off the loop, samples.
_ALLPASS_A_MIN = -0.95
_MAX_CORRECTION_SAMPLES = 1e4


def design_dispersion(
    inharmonicity: float,
    period_samples: float,
    f0_hz: float,
    fs_hz: float,
    n_partials: int = 20,
    excess_delay: Callable[[np.ndarray], np.ndarray] | None = None,
    tolerance: float = DISPERSION_TOLERANCE,
) -> Dispersion:
    """Allpass chain giving a stiff string's partials ``f_n = n f0 sqrt(1 + B' n^2)``.

    Mode ``n`` of the loop needs a total phase delay ``P / sqrt(1 + B' n^2)`` at ``f_n``
    (``P = fs/f0``). The chain's phase delay, minus a constant taken off the plain delay, is
    fitted to that target by least squares over the first ``n_partials`` partials (those below
    0.4 fs). ``excess_delay(omega)`` is the rest of the loop's phase delay at ``omega`` minus its
    value at the fundamental (the loss filters and fractional-delay readers are slightly
    dispersive themselves); the chain compensates it. The fewest sections (1..32) whose worst
    relative delay error is below ``tolerance`` win, else the best fit.
    """
    if inharmonicity <= 0.0:
        return Dispersion(0, 0.0, 0.0)
    from scipy.optimize import minimize_scalar  # only stiff strings need it

    n = np.arange(1, n_partials + 1, dtype=float)
    fn = n * f0_hz * np.sqrt(1.0 + inharmonicity * n**2)
    keep = fn < 0.4 * fs_hz
    n, fn = n[keep], fn[keep]
    omega = 2.0 * math.pi * fn / fs_hz
    target = period_samples / np.sqrt(1.0 + inharmonicity * n**2)
    excess = np.zeros_like(omega) if excess_delay is None else excess_delay(omega)
    # The delay error is fixed + sections * allpass(a) - correction. For a given a the best
    # correction is the mean of the rest (linear least squares), so only a is searched: on a
    # grid over its range, then by Brent's method between the grid's neighbours of the best.
    fixed = period_samples + excess - target
    grid = np.linspace(_ALLPASS_A_MIN, 0.0, 96)
    grid_delays = allpass_phase_delays(grid, omega)

    def delay_error(a: float, sections: int) -> np.ndarray:
        return np.asarray(fixed + sections * allpass_phase_delay(a, omega))

    def centred_sum_of_squares(a: float, sections: int) -> float:
        e = delay_error(a, sections)
        return float(np.sum((e - e.mean()) ** 2))

    best: tuple[float, Dispersion] | None = None
    for sections in range(1, 33):
        e = fixed[None, :] + sections * grid_delays
        i = int(np.argmin(np.sum((e - e.mean(axis=1, keepdims=True)) ** 2, axis=1)))
        sol = minimize_scalar(
            centred_sum_of_squares,
            bounds=(grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]),
            args=(sections,),
            method="bounded",
            options={"xatol": 1e-12},
        )
        a = float(sol.x)
        e_a = delay_error(a, sections)
        correction = min(max(float(e_a.mean()), 0.0), _MAX_CORRECTION_SAMPLES)
        err = float(np.max(np.abs(e_a - correction) / target))
        cand = Dispersion(sections, a, correction)
        if best is None or err < best[0] - 1e-9:
            best = (err, cand)
        if err < tolerance:
            return cand
    assert best is not None
    return best[1]
