"""The McIntyre-Schumacher-Woodhouse travelling-wave loop, jit-compiled.

numba ``nopython``, ``cache=True``, ``nogil=True``: arrays and scalars in, preallocated output
and work arrays filled, an integer status out; no Python objects or I/O inside, no allocation
in the loops (the specialised loops allocate their ring once, before the loop). The wrapper
(:mod:`playmap.simulate`) validates, allocates and checks the status.

Per sample ``t``:

1. incoming velocity waves at the bow: ``w_b`` from the bridge side (fractional delay),
   ``w_n`` from the nut side (fractional delay, loss filter, optional dispersion allpasses),
   torsional ``w_tb``, ``w_tn`` when torsion is on; ``v_h`` is their sum;
2. the friction solve with the stick/slip hysteresis rule, in terms of ``fy = f Y`` (the
   velocity the friction force adds at the bow): sticking ``fy = x0 = v_c - v_h``, slipping
   ``fy = sign(x0) (|x0| - D)`` with ``D`` the largest root of ``D + Y F mu(D) = |x0|``
   (:mod:`.friction_solve`; for the hyperbolic law spelled out here), so no division is left
   in the loop;
3. outgoing waves ``u = w + f Y_i``; the bridge-side wave reaches the bridge after an integer
   delay, is reflected by ``-H_b`` and travels back (fractional delay);
4. outputs: bridge force ``Z0 (a - r)`` (``a`` arriving, ``r`` reflected velocity wave),
   contact velocity, friction force, stick state, temperature, hair deflection.

Buffers are rings of power-of-two length; sample ``t - j`` of a line lives at ``(t - j) & mask``.
The specialised loops copy them, before the loop, into one interleaved buffer and back at the
end: the torsion/thermal loop into a ring with its first positions mirrored past the end
(:func:`_ring_in`), the base loop into a linear buffer that it refills chunk by chunk
(:func:`_lin_in`), so its reads never wrap. docs/design/kernel.md, "Kernel speed", gives the
reasons for the loops' form.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from playmap.kernels.friction_solve import (
    HYPERBOLIC,
    THERMAL,
    curve_mu,
    slip_root,
)

#: The torsion/thermal loop's compile-time families (:func:`_run_tt`): read from ``ints`` at
#: run time, torsion alone, the thermal law (lumped heat), thermal scaling (lumped heat).
TT_GENERIC, TT_TORSION, TT_LAW, TT_SCALING = 0, 1, 2, 3

#: Status codes (negative: failure at sample ``-status - 1`` is not used; see simulate.py).
STATUS_NONFINITE = -1


@njit(cache=True, nogil=True, inline="always")
def _u(i: int) -> np.uint64:
    """A ring index as unsigned: numba then skips the negative-index wraparound test."""
    return np.uint64(i)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _older(buf: np.ndarray, mask: int, t: int, m: int, h1: float, h2: float, h3: float) -> float:
    """The three older taps (``m .. m+2`` samples back) of a Lagrange-3 read, oldest first."""
    return (h3 * buf[_u((t - m - 2) & mask)] + h2 * buf[_u((t - m - 1) & mask)]) + h1 * buf[
        _u((t - m) & mask)
    ]


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _frac(
    buf: np.ndarray, mask: int, t: int, m: int, h0: float, h1: float, h2: float, h3: float
) -> float:
    """Lagrange-3 read of ``x[t - delay]`` with taps at ``m-1 .. m+2`` samples back (the taps
    are passed as scalars, hoisted out of the loop: the buffers could alias an array). The
    newest sample is added last: in a feedback loop it is the one the sum waits for."""
    return _older(buf, mask, t, m, h1, h2, h3) + h0 * buf[_u((t - m + 1) & mask)]


# ---- exp for the thermal friction level, inline (a libm call would spill every register) ---
@intrinsic
def _fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (``llvm.fma``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        f64 = ir.DoubleType()
        fn = builder.module.declare_intrinsic(
            "llvm.fma", [f64], ir.FunctionType(f64, [f64, f64, f64])
        )
        return builder.call(fn, args)

    return sig, codegen


@intrinsic
def _likely(typingctx, cond):
    """``cond``, marked as almost always true (``llvm.expect``): LLVM then keeps the branch
    on it rather than computing both sides and selecting."""
    sig = types.boolean(types.boolean)

    def codegen(context, builder, signature, args):
        i1 = ir.IntType(1)
        fn = builder.module.declare_intrinsic("llvm.expect", [i1], ir.FunctionType(i1, [i1, i1]))
        return builder.call(fn, [args[0], ir.Constant(i1, 1)])

    return sig, codegen


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _clamp(m: float, hi: float) -> float:
    """``min(max(m, 0), hi)``, with the test that it changes nothing on the likely branch:
    ``m`` is the slip solve's ``k mu(D)``, in ``(0, hi]`` but for rounding (or no bow force),
    so the usual path waits for no max/min (bit for bit the same result)."""
    if _likely(m > 0.0 and m <= hi):
        return m
    return min(max(m, 0.0), hi)


@intrinsic
def _bits(typingctx, x):
    """The bit pattern of a float64, as an int64."""
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


@intrinsic
def _from_bits(typingctx, i):
    """The float64 with the bit pattern ``i`` (an int64)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


def _exp_constants(n: int) -> tuple[np.ndarray, float, tuple[float, ...]]:
    """:func:`_exp2n`'s table and constants for ``n`` steps per octave: the bit patterns of
    ``2^(j/n)``, ``j = 0 .. n-1``, correctly rounded (a 160-bit fixed-point product chain,
    whose error is far below a tie); ``n / ln 2``; the Taylor coefficients of ``exp(r) - 1``
    in units of ``ln 2 / n``, ``(ln 2 / n)^i / i!`` for ``i = 1 .. 3``."""
    from decimal import Decimal, localcontext

    with localcontext() as ctx:
        ctx.prec = 80
        step_up = int(Decimal(2) ** (Decimal(1) / n) * Decimal(2) ** 160)
        ln2 = Decimal(2).ln()
        step = ln2 / n
        inv = float(n / ln2)
        coeffs = tuple(float(step**i / math.factorial(i)) for i in range(1, 4))
    fixed = 1 << 160
    values = []
    for _ in range(n):
        values.append(float(fixed) / 2.0**160)  # int -> float rounds correctly
        fixed = (fixed * step_up) >> 160
    return np.array(values).view(np.int64), inv, coeffs


_EXP_BITS = 12  # log2 of the table steps per octave
_EXP_N = 1 << _EXP_BITS
_EXP_TABLE_BITS, _EXPN_INV, _EXPN_C = _exp_constants(_EXP_N)
_EXPN_C1, _EXPN_C2, _EXPN_C3 = _EXPN_C
_EXP_SHIFT = 6755399441055744.0  # 1.5 * 2**52: adding it rounds to an integer, kept in the low bits
_EXP_SHIFT_BITS = 0x4338000000000000  # its bit pattern
#: 2^(w / 4096) below this ``w`` is returned as 2^-1009, at or above the upper one as inf
EXPN_LOW = -1009.0 * _EXP_N
EXPN_HIGH = 1023.0 * _EXP_N


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _exp_tail(a: float, r: float, c1: float, c2: float, c3: float) -> float:
    """``2^(k/4096) (1 + p(r))`` with ``k`` the integer held in the low bits of
    ``a = k + _EXP_SHIFT`` and ``p(r) = c1 r + c2 r^2 + c3 r^3`` (``exp - 1`` of the
    remainder, two operations deep). The power of two is the table entry with ``k >> 12``
    added to its exponent field."""
    k = _bits(a) - _EXP_SHIFT_BITS
    t = _from_bits(_EXP_TABLE_BITS[k & (_EXP_N - 1)] + ((k >> _EXP_BITS) << 52))
    return _fma(t, _fma(r * r, _fma(r, c3, c2), c1 * r), t)


@intrinsic
def _pow2(typingctx, m):
    """``2.0 ** m`` for an int64 ``m`` in ``-1022 .. 1023`` (the exponent bits, bitcast)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        bits = builder.shl(builder.add(args[0], ir.Constant(i64, 1023)), ir.Constant(i64, 52))
        return builder.bitcast(bits, ir.DoubleType())

    return sig, codegen


_EXP_TABLE = np.array([2.0 ** (j / 64) for j in range(64)])  # 2^(j/64), correctly rounded
_EXP_INV = 92.33248261689366  # 64 / ln 2
_EXP_HI = 0.010830424696223417  # ln 2 / 64 to 36 bits: k * _EXP_HI is exact
_EXP_LO = 2.572804622327669e-14  # the rest of ln 2 / 64


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _exp(x: float) -> float:
    """``exp(x)`` within 1 ulp for ``-700 <= x < 709`` (its exponent clamp halves it from
    709.09 to 709.77, where the logistic term is below 1e-308 either way), inline: ``x = (64 m + j)
    ln2 / 64 + r`` with ``|r| <= ln2 / 128``, ``exp(x) = 2^m 2^(j/64) exp(r)``, ``exp(r) - 1``
    by its Taylor series to ``r^6`` (truncation below 1e-19). Below -700 it returns
    ``exp(-700)``, above 709.77 ``inf``: for the friction level, ``1 + exp(x)`` is then 1,
    and the logistic term 0 (or below the smallest normal), as with libm's exp."""
    kf = _fma(x, _EXP_INV, _EXP_SHIFT) - _EXP_SHIFT  # nearest integer to x 64 / ln 2
    r = _fma(-kf, _EXP_HI, x)
    r = _fma(-kf, _EXP_LO, r)
    k = min(max(int(kf), -64 * 1010), 64 * 1023)  # exponents in range (|x| large: see below)
    r2 = r * r
    p_lo = _fma(r, 1.0 / 6.0, 0.5)
    p_hi = _fma(r2, 1.0 / 720.0, _fma(r, 1.0 / 120.0, 1.0 / 24.0))
    t = _EXP_TABLE[k & 63] * _pow2(k >> 6)
    y = _fma(t, _fma(r2, _fma(r2, p_hi, p_lo), r), t)
    if x < -700.0:
        y = 9.85967654375977e-305  # exp(-700)
    return math.inf if x >= 709.77 else y


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _exp2n(w: float) -> float:
    """``2^(w / 4096)`` (that is ``exp(w ln2 / 4096)``) within 1.02 ulp of the exact value
    (tested) for ``EXPN_LOW <= w < EXPN_HIGH``; ``2^-1009`` below, ``inf`` above. The lumped
    thermal state is carried in these units, so the reduction is exact and short: ``k`` the
    nearest integer, the remainder ``w - k`` (exact), then :func:`_exp_tail` with the
    coefficients scaled."""
    a = w + _EXP_SHIFT
    r = w - (a - _EXP_SHIFT)
    y = _exp_tail(a, r, _EXPN_C1, _EXPN_C2, _EXPN_C3)
    if _likely(w >= EXPN_LOW and w < EXPN_HIGH):  # the range tests off the exp's chain
        return y
    if w < EXPN_LOW:
        return 1.8227805048890994e-304  # 2^-1009
    return math.inf if w >= EXPN_HIGH else y  # (NaN stays NaN)


# ---- the specialised loops' ring: the lines interleaved, the first positions mirrored --------
@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _ring_in(ring: np.ndarray, nl: int, line: int, buf: np.ndarray, mask: int) -> None:
    """Copy the caller's ring ``buf`` (length ``mask + 1``) into slot ``line`` of the
    interleaved ring (``nl`` slots per position), positions ``0 .. mask + 3``: the three past
    the end mirror the first three, so a Lagrange read never wraps."""
    for i in range(mask + 4):
        ring[i * nl + line] = buf[i & mask]


EXPONENT = np.uint64(0x7FF0000000000000)


@njit(cache=True, nogil=True, error_model="numpy")
def _all_finite(x: np.ndarray, n: int) -> bool:
    """Whether ``x[:n]`` is all finite: an exponent field of all ones is inf or NaN (a
    branch-free min over the bit patterns, which LLVM vectorises)."""
    bits = x.view(np.uint64)
    low = EXPONENT
    for i in range(n):
        low = min(low, ~bits[i] & EXPONENT)
    return low != 0


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _ring_out(ring: np.ndarray, nl: int, line: int, buf: np.ndarray, mask: int) -> None:
    """Copy slot ``line`` of the interleaved ring back into the caller's ring ``buf``."""
    for i in range(mask + 1):
        buf[i] = ring[i * nl + line]


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _restoration(reals: np.ndarray) -> tuple[float, ...]:
    """The ends' DC restoration (:class:`playmap.physics.string.ReflectionFilter`), ``y = g y1
    + (1 - g) s`` with ``s = p s + (1 - p) y1``: ``(g, 1 - g, p, 1 - p)`` of the bridge, then
    of the nut (``g`` 1 and ``p`` 0: the plain one-pole)."""
    g_b = reals[18]
    g_n = reals[19]
    p_b = reals[20]
    p_n = reals[21]
    return g_b, 1.0 - g_b, p_b, 1.0 - p_b, g_n, 1.0 - g_n, p_n, 1.0 - p_n


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _torsion_restoration(reals: np.ndarray) -> tuple[bool, tuple[float, ...]]:
    """The torsional lines' DC restoration, as :func:`_restoration` gives the ends':
    ``(on, coefficients)`` for :func:`_torsion_outputs`. ``on`` is False where both lines keep
    the plain one-pole (``p`` 0 and ``g`` 1)."""
    g_tb = reals[22]
    g_tn = reals[23]
    p_tb = reals[24]
    p_tn = reals[25]
    gs_tb = 1.0 - g_tb
    ps_tb = 1.0 - p_tb
    # the bridge-side line's output g y1 + gs (p s + ps y1), split as the solve needs it:
    # ct1 y1 + ct2 s_old
    ct1 = g_tb + gs_tb * ps_tb
    ct2 = gs_tb * p_tb
    on = p_tb != 0.0 or p_tn != 0.0
    return on, (ct1, ct2, g_tb, gs_tb, p_tb, ps_tb, g_tn, 1.0 - g_tn, p_tn, 1.0 - p_tn)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _torsion_outputs(
    on: bool,
    tr: tuple[float, ...],
    wtb_r1: float,
    wtb1: float,
    wtn1: float,
    stb: float,
    stn: float,
) -> tuple[float, float, float, float, float]:
    """The torsional lines' outputs from their one-pole outputs ``wtb1``, ``wtn1`` (and
    ``wtb_r1``, the bridge side's part that does not depend on the newest tap):
    ``(wtb_r, wtb, wtn, stb, stn)`` with the restoration states ``stb``, ``stn`` advanced.
    Without the restoration the one-poles' own, and no arithmetic."""
    if not on:
        return wtb_r1, wtb1, wtn1, stb, stn
    ct1, ct2, g_tb, gs_tb, p_tb, ps_tb, g_tn, gs_tn, p_tn, ps_tn = tr
    wtb_r = ct1 * wtb_r1 + ct2 * stb
    stb = p_tb * stb + ps_tb * wtb1
    stn = p_tn * stn + ps_tn * wtn1
    return wtb_r, g_tb * wtb1 + gs_tb * stb, g_tn * wtn1 + gs_tn * stn, stb, stn


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _checked(out_v: np.ndarray, out_f: np.ndarray, result: int) -> int:
    """``result`` (the samples simulated), or ``STATUS_NONFINITE`` if any recorded ``v`` or
    ``f`` is not finite: the specialised loops test the recorded outputs once, at the end,
    instead of every sample."""
    if not (_all_finite(out_v, result) and _all_finite(out_f, result)):
        return STATUS_NONFINITE
    return result


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _lin_in(lin: np.ndarray, line: int, buf: np.ndarray, mask: int) -> None:
    """The caller's ring ``buf`` into slot ``line`` of the base loop's linear buffer: position
    ``i`` holds sample ``i - (mask + 1)``, which the ring keeps at ``i``."""
    for i in range(mask + 1):
        lin[4 * i + line] = buf[i]


@njit(cache=True, nogil=True, error_model="numpy")
def _lin_back(
    lin: np.ndarray,
    p0: int,
    done: int,
    buf_a: np.ndarray,
    buf_n: np.ndarray,
    buf_b: np.ndarray,
    mask: int,
    out_v: np.ndarray,
    out_f: np.ndarray,
    out_bridge: np.ndarray,
    vf_on: bool,
) -> int:
    """The base loop's exit after ``done`` samples: positions ``p0 .. p0 + mask`` of its
    linear buffer (samples ``done - mask - 1 .. done - 1``, slots 0 a, 1 n, 2 b of 4) back
    into the caller's rings, and ``done`` checked (:func:`_checked`). Without the ``v`` and
    ``f`` records (``vf_on`` false) the check reads the bridge force and the lines' last
    ``mask + 1`` samples instead: a non-finite ``v`` or ``f`` is a non-finite outgoing wave,
    which stays non-finite and reaches the bridge ``n_to_bridge`` samples later (and is still
    in the lines at the end if the run stops first)."""
    for i in range(mask + 1):
        j = (done + i) & mask  # sample done - (mask + 1) + i lives at this ring index
        q = 4 * (p0 + i)
        buf_a[j] = lin[q]
        buf_n[j] = lin[q + 1]
        buf_b[j] = lin[q + 2]
    if vf_on:
        return _checked(out_v, out_f, done)
    if not _all_finite(out_bridge, done):
        return STATUS_NONFINITE
    for i in range(mask + 1):  # slots 0-2 (slot 3 of each position is unused, unset)
        q = 4 * (p0 + i)
        if not (math.isfinite(lin[q]) and math.isfinite(lin[q + 1]) and math.isfinite(lin[q + 2])):
            return STATUS_NONFINITE
    return done


@njit(cache=True, nogil=True, error_model="numpy")
def _tt_back(
    ring: np.ndarray,
    buf_a: np.ndarray,
    buf_n: np.ndarray,
    buf_b: np.ndarray,
    buf_tb: np.ndarray,
    buf_tn: np.ndarray,
    mask: int,
    out_v: np.ndarray,
    out_f: np.ndarray,
    result: int,
) -> int:
    """:func:`_run_tt`'s exit: its ring (slots 0 a, 1 n, 2 b, 3 tb, 4 tn of 8) back into the
    caller's buffers, and ``result`` checked (:func:`_checked`)."""
    _ring_out(ring, 8, 0, buf_a, mask)
    _ring_out(ring, 8, 1, buf_n, mask)
    _ring_out(ring, 8, 2, buf_b, mask)
    _ring_out(ring, 8, 3, buf_tb, mask)
    _ring_out(ring, 8, 4, buf_tn, mask)
    return _checked(out_v, out_f, result)


# ---- early stopping: online slip bookkeeping shared by the loops ----------------------------
# es[0:8] ring of the last slip times; es[8] slips seen; es[9] the pattern's slips per period m
# (0: none); es[10] consecutive slips fitting that pattern; es[11] time of the last slip.
ES_SIZE = 12
#: A friction level computed while sticking, less this relative margin, bounds the later
#: sticking samples' levels from below (rounding in exp and the logistic is far smaller).
LEVEL_MARGIN = 1.0 - 1e-9


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _es_slip(es: np.ndarray, t: int, period: float, tol: float) -> None:
    """Record a stick -> slip at sample ``t`` and update the periodic-pattern count: the slip
    fits pattern ``m`` when the slip ``m`` slips back was one period earlier (within ``tol``)."""
    n = int(es[8])
    es[n % 8] = t
    n += 1
    es[8] = n
    m_found = 0
    for m in range(1, 5):
        if n > m and abs(t - es[(n - 1 - m) % 8] - period) < tol * period:
            m_found = m
            break
    if m_found > 0 and m_found == int(es[9]):
        es[10] += 1.0
    else:
        es[10] = 1.0 if m_found > 0 else 0.0
    es[9] = m_found
    es[11] = t


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _es_stop(
    es: np.ndarray,
    t: int,
    stop_periods: int,
    stop_other: int,
    min_stop: int,
    min_stop_h: int,
    period: float,
) -> bool:
    """Whether the classification is settled at sample ``t``.

    - Helmholtz (one slip per period) held for ``stop_periods`` periods, after ``min_stop_h``
      (also while the bow still accelerates: established Helmholtz motion persists);
    - no slip for ``stop_other`` periods after ``min_stop`` (the gesture has settled).

    Multiple-slip motion never stops a run early: near the lower force limit it can hold a
    steady-looking pattern for over a hundred periods and then turn into Helmholtz motion.
    """
    if int(es[9]) == 1 and es[10] >= stop_periods and t >= min_stop_h:
        return True
    return t >= min_stop and t - es[11] > stop_other * period


@njit(cache=True, nogil=True, error_model="numpy")
def _run_full(
    bow_speed: np.ndarray,
    bow_force: np.ndarray,
    z0: float,
    ints: np.ndarray,
    reals: np.ndarray,
    h_bridge: np.ndarray,
    h_nut: np.ndarray,
    h_tb: np.ndarray,
    h_tn: np.ndarray,
    fparams: np.ndarray,
    tparams: np.ndarray,
    heat_decay: np.ndarray,
    heat_gain: np.ndarray,
    buf_a: np.ndarray,
    buf_b: np.ndarray,
    buf_n: np.ndarray,
    buf_tb: np.ndarray,
    buf_tn: np.ndarray,
    heat_state: np.ndarray,
    ap_state: np.ndarray,
    out_bridge: np.ndarray,
    out_v: np.ndarray,
    out_f: np.ndarray,
    out_stuck: np.ndarray,
    out_temp: np.ndarray,
    out_hair: np.ndarray,
) -> int:
    """Simulate ``len(bow_speed)`` samples (or fewer with early stopping).

    ``ints`` (int64): ``[mask, n_to_bridge, m_bridge, m_nut, friction_code, thermal_mode,
    torsion, m_tb, m_tn, n_allpass, contact_growth, hair_mode, stop_periods, min_stop_sample,
    record, min_stop_helmholtz_sample, stop_periods_other]``. ``reals`` (float64):
    ``[b0_bridge, a1_bridge, b0_nut, a1_nut, zt, b0_tb, a1_tb, b0_tn, a1_tn, a_allpass,
    growth, growth_tau_samples, hair_k, hair_r, hair_m, dt, period_samples, stop_tol,
    gain_bridge, gain_nut, restore_pole_bridge, restore_pole_nut, gain_tb, gain_tn,
    restore_pole_tb, restore_pole_tn]`` (the ends' and the torsional lines' reflections as
    :class:`playmap.physics.string.ReflectionFilter` computes them).
    ``record``: 0 nothing, 1 every output, 2 the bridge force (the base loop then leaves
    ``out_v``, ``out_f`` and ``out_stuck`` untouched; the other loops record everything as
    for 1, so those must be full length either way). ``thermal_mode``: 0 none, 1 the thermal
    law, 2 thermal
    scaling of a curve law. ``hair_mode``: 0 none, 1 massless spring-dashpot, 2 with mass.
    Buffers are zeroed by the caller (string at rest). Returns the number of samples simulated,
    or ``STATUS_NONFINITE`` if the state became non-finite.
    """
    n_total = bow_speed.shape[0]
    mask = ints[0]
    n_tb = ints[1]
    m_b = ints[2]
    m_n = ints[3]
    code = ints[4]
    thermal_mode = ints[5]
    torsion = ints[6]
    m_tb = ints[7]
    m_tn = ints[8]
    n_ap = ints[9]
    growth_on = ints[10]
    hair_mode = ints[11]
    stop_periods = ints[12]
    min_stop = ints[13]
    min_stop_h = ints[15]
    stop_other = ints[16]
    record = ints[14]

    nb0_b = -reals[0]
    a1_b = reals[1]
    nb0_n = -reals[2]
    a1_n = reals[3]
    zt = reals[4]
    nb0_tb = -reals[5]
    a1_tb = reals[6]
    nb0_tn = -reals[7]
    a1_tn = reals[8]
    a_ap = reals[9]
    growth = reals[10]
    growth_tau = reals[11]
    hair_k = reals[12]
    hair_r = reals[13]
    hair_m = reals[14]
    dt = reals[15]
    period = reals[16]
    stop_tol = reals[17]
    g_b, gs_b, p_b, ps_b, g_n, gs_n, p_n, ps_n = _restoration(reals)

    hb0, hb1, hb2, hb3 = h_bridge[0], h_bridge[1], h_bridge[2], h_bridge[3]
    hn0, hn1, hn2, hn3 = h_nut[0], h_nut[1], h_nut[2], h_nut[3]
    # the bridge-side torsional line's loss filter folded into its taps (see _run_tt)
    gtb0, gtb1, gtb2, gtb3 = nb0_tb * h_tb[0], nb0_tb * h_tb[1], nb0_tb * h_tb[2], nb0_tb * h_tb[3]
    htn0, htn1, htn2, htn3 = h_tn[0], h_tn[1], h_tn[2], h_tn[3]
    tor_rigid, tr = _torsion_restoration(reals)
    ktb0 = tr[0] * gtb0  # the newest tap's weight in the output (gtb0 without restoration)

    y_trans = 0.5 / z0
    y_tors = 0.5 / zt if torsion == 1 else 0.0
    y_str = y_trans + y_tors
    y_eff = y_str + 1.0 / hair_r if hair_mode == 1 else y_str
    # the solve gives fy = f y_eff (the velocity the force adds); these turn it into the rest
    inv_y = 1.0 / y_eff
    c_s = y_str / y_eff
    c_t = y_trans / y_eff
    c_tt = y_tors / y_eff

    # filter and state (wave states are the negated loss-filter outputs)
    rb = 0.0
    rb1 = 0.0
    sb = 0.0
    wn = 0.0
    wn1 = 0.0
    sn = 0.0
    wtb = 0.0
    wtn = 0.0
    wtb1 = 0.0  # the torsional lines' one-pole states, and their DC restorations
    wtn1 = 0.0
    stb = 0.0
    stn = 0.0
    slip_dir = 0  # 0 sticking, else the sign of x0 while slipping
    stick_samples = 0
    hair_x = 0.0
    hair_xd = 0.0
    hair_decay = math.exp(-hair_k * dt / hair_r) if hair_mode == 1 else 0.0
    hair_kr = hair_k / hair_r if hair_mode == 1 else 0.0
    inv_hair_k = 1.0 / hair_k if hair_mode == 1 else 0.0
    inv_hair_m = 1.0 / hair_m if hair_mode == 2 else 0.0
    ambient = tparams[4] if thermal_mode > 0 else 0.0
    # mu(T) = mu_hot + dmu / (1 + exp((T - t_soft) / width)), with the loop-invariant parts
    # hoisted (the temperature -> friction -> heat chain is the thermal loop's critical path)
    t_mu_hot = tparams[1] if thermal_mode > 0 else 0.0
    t_dmu = tparams[0] - tparams[1] if thermal_mode > 0 else 0.0
    t_soft = tparams[2] if thermal_mode > 0 else 0.0
    t_inv_width = 1.0 / tparams[3] if thermal_mode > 0 else 0.0
    mu_amb = 1.0
    if thermal_mode == 2:
        mu_amb = tparams[1] + (tparams[0] - tparams[1]) / (
            1.0 + math.exp((ambient - tparams[2]) / tparams[3])
        )
    inv_mu_amb = 1.0 / mu_amb
    s_hot = t_mu_hot * inv_mu_amb
    s_dmu = t_dmu * inv_mu_amb
    n_modes = heat_decay.shape[0]
    heat0 = heat_state[0] if n_modes >= 1 else 0.0
    decay0 = heat_decay[0] if n_modes >= 1 else 0.0
    gain0 = heat_gain[0] if n_modes >= 1 else 0.0
    # lumped: the exponent z = (T - t_soft) / width is a state of its own (the thermal
    # feedback loop, heat -> z -> mu -> slip -> heat, then skips the temperature), carried
    # with thermal scaling in units of ln 2 / 4096, so that exp(z) is _exp2n's short
    # reduction (the thermal law keeps z and _exp bit for bit: its motion is chaotic)
    w_inv_width = _EXPN_INV / tparams[3] if thermal_mode == 2 else t_inv_width
    z0c = (ambient - t_soft) * w_inv_width
    z_heat = ((ambient + heat0) - t_soft) * w_inv_width
    zc = z0c * (1.0 - decay0)
    gw = gain0 * w_inv_width

    # online slip bookkeeping for early stopping
    es = np.zeros(ES_SIZE)  # early-stop state, allocated once before the loop
    es[11] = -1.0

    mu_s_curve = 0.0
    if code != THERMAL:
        mu_s_curve, _ = curve_mu(code, fparams, 0.0)
    hyp_s = fparams[0] if code == HYPERBOLIC else 0.0
    hyp_d = fparams[1] if code == HYPERBOLIC else 0.0
    hyp_v = fparams[2] if code == HYPERBOLIC else 0.0
    hyp_v4 = 4.0 * hyp_v
    hyp_sv4 = hyp_s * hyp_v4
    hyp_smax = hyp_s * (s_hot + s_dmu) if thermal_mode == 2 else hyp_s

    for t in range(n_total):
        ut = _u(t)
        vb = bow_speed[ut]
        fb = bow_force[ut]

        # 1. incoming waves (the newest tap of the shortest loop is subtracted last)
        xb = buf_b[_u((t - m_b + 1) & mask)]
        wb_r = _older(buf_b, mask, t, m_b, hb1, hb2, hb3)
        wb = wb_r + hb0 * xb
        x_n = _frac(buf_n, mask, t, m_n, hn0, hn1, hn2, hn3)
        for i in range(n_ap):  # dispersion: first-order allpasses (a + z^-1)/(1 + a z^-1)
            y_ap = a_ap * x_n + ap_state[i]
            ap_state[i] = x_n - a_ap * y_ap
            x_n = y_ap
        wn1 = nb0_n * x_n + a1_n * wn1
        sn = p_n * sn + ps_n * wn1
        wn = g_n * wn1 + gs_n * sn
        vh = wb + wn
        xtb = 0.0
        wtb_r = 0.0
        if torsion == 1:
            xtb = buf_tb[_u((t - m_tb + 1) & mask)]
            wtb_r1 = _older(buf_tb, mask, t, m_tb, gtb1, gtb2, gtb3) + a1_tb * wtb1
            wtb1 = wtb_r1 + gtb0 * xtb
            wtn1 = nb0_tn * _frac(buf_tn, mask, t, m_tn, htn0, htn1, htn2, htn3) + a1_tn * wtn1
            wtb_r, wtb, wtn, stb, stn = _torsion_outputs(
                tor_rigid, tr, wtb_r1, wtb1, wtn1, stb, stn
            )
            vh += wtb + wtn

        # contact temperature and the friction levels it sets
        temp = ambient
        scale = 1.0
        mu_thermal = 0.0
        if thermal_mode > 0:
            if n_modes == 1:
                temp += heat0
            else:
                for i in range(n_modes):
                    temp += heat_state[i]
            if n_modes == 1:  # the scaled state's exp, or (the thermal law) the old one
                e_z = _exp2n(z_heat) if thermal_mode == 2 else _exp(z_heat)
            else:
                e_z = _exp((temp - t_soft) * t_inv_width)
            e1 = 1.0 + e_z
            u = 1.0 / e1
            if thermal_mode == 1:
                mu_thermal = t_mu_hot + t_dmu * u
            else:
                scale = s_hot + s_dmu * u  # mu(T) / mu(ambient)

        # 2. friction solve (hair compliance changes the contact velocity and admittance)
        vc = vb
        if hair_mode == 1:
            vc = vb - hair_kr * hair_x
        elif hair_mode == 2:
            vc = vb + hair_xd
        if torsion == 1:
            x0 = ((((vc - wn) - wtn) - wb) - wtb_r) - ktb0 * xtb
        else:
            x0 = ((vc - wn) - wb_r) - hb0 * xb
        if code == THERMAL:
            mu_stat = mu_thermal
        else:
            mu_stat = mu_s_curve * scale
        if growth_on == 1:
            mu_stat *= 1.0 + growth * math.log(1.0 + stick_samples / growth_tau)

        ax = abs(x0)
        direction = 1 if x0 >= 0.0 else -1
        go_slip = True
        if direction != slip_dir:
            # sticking (slip_dir 0), or the slip velocity would cross the contact velocity:
            # stick if the limit allows (|f_stick| = |x0| / y_eff against mu_s F)
            go_slip = ax > (mu_stat * y_eff) * fb
        q_heat = 0.0
        q_za = 0.0  # the exponent's heat input is q_za q_zb
        q_zb = 0.0
        fy = x0  # f y_eff: sticking, the force cancels the velocity difference
        slipping = False
        if go_slip:
            kk = y_eff * fb
            k = kk * scale
            if code == THERMAL:
                km = kk * mu_thermal
                d = ax - km
                if d > 0.0:
                    slipping = True
                    fy = math.copysign(km, x0)
                    q_heat = mu_thermal * d
                    q_za = gw
                    q_zb = q_heat
            elif code == HYPERBOLIC:
                # largest root D = s/2 - b/2 of D + k mu(D) = ax (hyperbolic_root, spelled
                # out; a NaN s means no root); f y_eff = sign (ax - D) as k mu(D) = ax - D
                if thermal_mode == 2:
                    # k = kk (s_hot + s_dmu u), u = 1/e1, spread out; the quadratic times e1
                    # (p = b e1, its discriminant e1^2 disc): no wait for the division
                    ks = kk * s_hot
                    kd = kk * s_dmu
                    p = _fma((hyp_v - ax) + ks * hyp_d, e1, kd * hyp_d)
                    disc = _fma(p, p, -(_fma(hyp_v4 * (ks * hyp_s - ax), e1, kd * hyp_sv4) * e1))
                    s = math.sqrt(disc)  # NaN: no root
                    if s > p:
                        slipping = True
                        hu = 0.5 * u  # 1 / (2 e1)
                        sp = s - p  # 2 D e1
                        # k mu(D) = ax - D in [0, the static level] (0 without bow force)
                        m = _clamp(_fma(sp, -hu, ax), kk * hyp_smax)
                        fy = math.copysign(m, x0)
                        if fb > 0.0:
                            ikk = 1.0 / kk
                            dd = sp * hu  # D
                            q_heat = (m * dd) * ikk  # mu(D) scale D = (ax - D) D / kk
                            q_za = ((gw * ikk) * hu) * sp  # the exponent's input waits for m alone
                            q_zb = m
                else:
                    b = (hyp_v + k * hyp_d) - ax
                    s = math.sqrt(b * b - hyp_v4 * (k * hyp_s - ax))  # NaN: no root
                    if s > b:
                        slipping = True
                        # k mu(D) = ax - D = (ax + b/2) - s/2 in [0, the static level] (exactly 0
                        # without bow force); s/2 is exact, so one fma rounds it as (ax + hb) - hs
                        m = _clamp(_fma(s, -0.5, ax + 0.5 * b), kk * hyp_smax)
                        fy = math.copysign(m, x0)
            else:
                d = slip_root(code, fparams, k, ax)
                if d > 0.0:
                    slipping = True
                    mu_now, _ = curve_mu(code, fparams, d)
                    mu_now *= scale
                    fy = ((1.0 if x0 >= 0.0 else -1.0) * fb * mu_now) * y_eff
                    q_heat = mu_now * d
                    q_za = gw
                    q_zb = q_heat
        if slipping:
            if slip_dir == 0 and stop_periods > 0:  # stick -> slip transition
                _es_slip(es, t, period, stop_tol)
            slip_dir = direction
        else:
            slip_dir = 0
        stuck = slip_dir == 0
        if stuck:
            stick_samples += 1
        else:
            stick_samples = 0
        f = fy * inv_y
        v = vh + fy * c_s

        # hair state update
        if hair_mode == 1:
            fk = f * inv_hair_k
            hair_x = -fk + (hair_x + fk) * hair_decay
        elif hair_mode == 2:
            hair_xd += dt * (-f - hair_k * hair_x - hair_r * hair_xd) * inv_hair_m
            hair_x += dt * hair_xd

        # heat input: |f dv| / F (the heat capacity scales with F)
        if thermal_mode > 0 and fb > 0.0:
            q = q_heat  # |f dv| / F: mu d while slipping, 0 while sticking
            if n_modes == 1:  # lumped: the state stays in a register
                heat0 = heat0 * decay0 + gain0 * q
                z_heat = _fma(q_za, q_zb, z_heat * decay0 + zc)
            else:
                for i in range(n_modes):
                    heat_state[i] = heat_state[i] * heat_decay[i] + heat_gain[i] * q

        # 3. outgoing waves
        ft = fy * c_t
        buf_a[_u(t & mask)] = wn + ft
        buf_n[_u(t & mask)] = wb + ft
        if torsion == 1:
            ftt = fy * c_tt
            buf_tb[_u(t & mask)] = wtn + ftt
            buf_tn[_u(t & mask)] = wtb + ftt
        a = buf_a[_u((t - n_tb) & mask)]
        rb1 = nb0_b * a + a1_b * rb1
        sb = p_b * sb + ps_b * rb1
        rb = g_b * rb1 + gs_b * sb
        buf_b[_u(t & mask)] = rb

        if not math.isfinite(v) or not math.isfinite(f):
            return STATUS_NONFINITE

        # 4. outputs
        if record >= 1:
            out_bridge[ut] = z0 * (a - rb)
            out_v[ut] = v
            out_f[ut] = f
            out_stuck[ut] = 1 if stuck else 0
            if thermal_mode > 0:
                out_temp[ut] = temp
            if hair_mode > 0:
                out_hair[ut] = hair_x

        # early stop: a steady periodic pattern held for stop_periods periods after settling
        if stop_periods > 0 and _es_stop(
            es, t, stop_periods, stop_other, min_stop, min_stop_h, period
        ):
            return t + 1
    return n_total


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _tt_loop(args: tuple, torsion_on: bool, spec: int) -> int:
    """:func:`_run_full` for torsion and thermal friction (law or effect) with the hyperbolic
    or the thermal law: no hair, no contact growth, no dispersion, recording on; the same
    arithmetic in the same order (identical results) with those branches and their state out
    of the loop, and the lines in an interleaved mirrored ring (:func:`_ring_in`; slots 0 a,
    1 n, 2 b, 3 tb, 4 tn of 8).

    With torsion on, the bridge-side torsional line is the shortest feedback loop (one sample
    near the bridge: the force at ``t`` comes back at ``t + 1``). Its loss filter is folded
    into the reader's taps, ``w_tb = sum g_i x_i + a1 w_tb`` with ``g_i = -b0 h_i``, and the
    newest tap enters ``x0`` last, so that loop's latency is a store, a load, a multiply, a
    subtraction and the solve.

    The friction level ``mu(T)`` (an ``exp``) is only evaluated where the sticking test
    needs it: while sticking, the lumped heat only decays, so the level can only rise, and a
    lower bound of the limit (the global ``mu_hot``, or the last level computed while
    sticking, less a 1e-9 margin for rounding) decides most sticking samples alone. The
    samples so decided are exactly those the full loop decides as sticking.
    """
    (
        bow_speed,
        bow_force,
        z0,
        ints,
        reals,
        h_bridge,
        h_nut,
        h_tb,
        h_tn,
        fparams,
        tparams,
        heat_decay,
        heat_gain,
        buf_a,
        buf_b,
        buf_n,
        buf_tb,
        buf_tn,
        heat_state,
        _ap_state,
        out_bridge,
        out_v,
        out_f,
        out_stuck,
        out_temp,
        _out_hair,
    ) = args  # the arguments of run_msw, in its order (one tuple: see _run_tt)

    n_total = bow_speed.shape[0]
    mask = ints[0]
    n_tb = ints[1]
    m_b = ints[2]
    m_n = ints[3]
    # the copy's compile-time family (TT_*); TT_GENERIC reads it from ints at run time
    code = ints[4] if spec == TT_GENERIC else (THERMAL if spec == TT_LAW else HYPERBOLIC)
    thermal_mode = ints[5] if spec == TT_GENERIC else (spec - 1 if spec > TT_TORSION else 0)
    m_tb = ints[7]
    m_tn = ints[8]
    stop_periods = ints[12]
    es_on = stop_periods > 0
    min_stop = ints[13]
    min_stop_h = ints[15]
    stop_other = ints[16]

    nb0_b = -reals[0]
    a1_b = reals[1]
    nb0_n = -reals[2]
    a1_n = reals[3]
    zt = reals[4]
    nb0_tb = -reals[5]
    a1_tb = reals[6]
    nb0_tn = -reals[7]
    a1_tn = reals[8]
    period = reals[16]
    stop_tol = reals[17]
    g_b, gs_b, p_b, ps_b, g_n, gs_n, p_n, ps_n = _restoration(reals)

    hb0, hb1, hb2, hb3 = h_bridge[0], h_bridge[1], h_bridge[2], h_bridge[3]
    hn0, hn1, hn2, hn3 = h_nut[0], h_nut[1], h_nut[2], h_nut[3]
    gtb0, gtb1, gtb2, gtb3 = nb0_tb * h_tb[0], nb0_tb * h_tb[1], nb0_tb * h_tb[2], nb0_tb * h_tb[3]
    htn0, htn1, htn2, htn3 = h_tn[0], h_tn[1], h_tn[2], h_tn[3]
    tor_rigid, tr = _torsion_restoration(reals)
    ktb0 = tr[0] * gtb0

    y_trans = 0.5 / z0
    y_tors = 0.5 / zt if torsion_on else 0.0
    y_str = y_trans + y_tors
    inv_y = 1.0 / y_str
    c_t = y_trans / y_str
    c_tt = y_tors / y_str

    # filter and state (wave states are the negated loss-filter outputs)
    rb = 0.0
    rb1 = 0.0
    sb = 0.0
    wn = 0.0
    wn1 = 0.0
    sn = 0.0
    wtb = 0.0
    wtn = 0.0
    wtb1 = 0.0  # the torsional lines' one-pole states, and their DC restorations
    wtn1 = 0.0
    stb = 0.0
    stn = 0.0
    slip_dir = 0
    ambient = tparams[4] if thermal_mode > 0 else 0.0
    t_mu_hot = tparams[1] if thermal_mode > 0 else 0.0
    t_dmu = tparams[0] - tparams[1] if thermal_mode > 0 else 0.0
    t_soft = tparams[2] if thermal_mode > 0 else 0.0
    t_inv_width = 1.0 / tparams[3] if thermal_mode > 0 else 0.0
    mu_amb = 1.0
    if thermal_mode == 2:
        mu_amb = tparams[1] + (tparams[0] - tparams[1]) / (
            1.0 + math.exp((ambient - tparams[2]) / tparams[3])
        )
    inv_mu_amb = 1.0 / mu_amb
    s_hot = t_mu_hot * inv_mu_amb
    s_dmu = t_dmu * inv_mu_amb
    n_modes = heat_decay.shape[0]
    lumped = n_modes == 1 if spec == TT_GENERIC else spec > TT_TORSION  # one heat state
    heat0 = heat_state[0] if n_modes >= 1 else 0.0
    decay0 = heat_decay[0] if n_modes >= 1 else 0.0
    gain0 = heat_gain[0] if n_modes >= 1 else 0.0
    # lumped: the exponent z = (T - t_soft) / width is a state of its own (the thermal
    # feedback loop, heat -> z -> mu -> slip -> heat, then skips the temperature), carried
    # with thermal scaling in units of ln 2 / 4096, so that exp(z) is _exp2n's short
    # reduction (the thermal law keeps z and _exp bit for bit: its motion is chaotic)
    w_inv_width = _EXPN_INV / tparams[3] if thermal_mode == 2 else t_inv_width
    z0c = (ambient - t_soft) * w_inv_width
    z_heat = ((ambient + heat0) - t_soft) * w_inv_width
    zc = z0c * (1.0 - decay0)
    gw = gain0 * w_inv_width

    es = np.zeros(ES_SIZE)  # early-stop state, allocated once before the loop
    es[11] = -1.0

    mu_s_curve = 0.0
    if code != THERMAL:
        mu_s_curve, _ = curve_mu(code, fparams, 0.0)
    hyp_s = fparams[0] if code == HYPERBOLIC else 0.0
    hyp_d = fparams[1] if code == HYPERBOLIC else 0.0
    hyp_v = fparams[2] if code == HYPERBOLIC else 0.0
    hyp_v4 = 4.0 * hyp_v
    hyp_sv4 = hyp_s * hyp_v4
    hyp_smax = hyp_s * (s_hot + s_dmu) if thermal_mode == 2 else hyp_s

    # lower bound of the friction level (mu(T) for the thermal law, mu(T) / mu(ambient) for
    # thermal scaling, 1 without) and of the sticking limit's factor c_lb (limit = c_lb F)
    c_mu = 1.0 if code == THERMAL else mu_s_curve
    lb_glob = 1.0
    if thermal_mode == 1:
        lb_glob = t_mu_hot if t_dmu >= 0.0 else -math.inf
    elif thermal_mode == 2:
        lb_glob = s_hot if s_dmu >= 0.0 else -math.inf
    adaptive = (  # with the lumped heat decaying while sticking
        thermal_mode > 0
        and lumped
        and t_dmu >= 0.0
        and t_inv_width > 0.0
        and 0.0 <= decay0 <= 1.0
        and gain0 >= 0.0
    )
    c_lb = (c_mu * lb_glob) * y_str

    ring = np.empty((mask + 4) * 8)
    _ring_in(ring, 8, 0, buf_a, mask)
    _ring_in(ring, 8, 1, buf_n, mask)
    _ring_in(ring, 8, 2, buf_b, mask)
    _ring_in(ring, 8, 3, buf_tb, mask)
    _ring_in(ring, 8, 4, buf_tn, mask)
    mask8 = mask * 8
    size8 = mask8 + 8
    off_b = 8 * (m_b + 2)
    off_n = 8 * (m_n + 2)
    off_tb = 8 * (m_tb + 2)
    off_tn = 8 * (m_tn + 2)
    off_a = 8 * n_tb

    for t in range(n_total):
        ut = _u(t)
        vb = bow_speed[ut]
        fb = bow_force[ut]
        t8 = 8 * t

        # 1. incoming waves (the newest tap of the shortest loop is subtracted last)
        ib = (t8 - off_b) & mask8
        xb = ring[_u(ib + 26)]
        wb_r = (hb3 * ring[_u(ib + 2)] + hb2 * ring[_u(ib + 10)]) + hb1 * ring[_u(ib + 18)]
        wb = wb_r + hb0 * xb
        i_n = (t8 - off_n) & mask8
        x_n = (
            (hn3 * ring[_u(i_n + 1)] + hn2 * ring[_u(i_n + 9)]) + hn1 * ring[_u(i_n + 17)]
        ) + hn0 * ring[_u(i_n + 25)]
        wn1 = nb0_n * x_n + a1_n * wn1
        sn = p_n * sn + ps_n * wn1
        wn = g_n * wn1 + gs_n * sn
        vh = wb + wn
        if torsion_on:
            itb = (t8 - off_tb) & mask8
            xtb = ring[_u(itb + 27)]
            wtb_r1 = (
                (gtb3 * ring[_u(itb + 3)] + gtb2 * ring[_u(itb + 11)]) + gtb1 * ring[_u(itb + 19)]
            ) + a1_tb * wtb1
            wtb1 = wtb_r1 + gtb0 * xtb
            itn = (t8 - off_tn) & mask8
            x_tn = (
                (htn3 * ring[_u(itn + 4)] + htn2 * ring[_u(itn + 12)]) + htn1 * ring[_u(itn + 20)]
            ) + htn0 * ring[_u(itn + 28)]
            wtn1 = nb0_tn * x_tn + a1_tn * wtn1
            wtb_r, wtb, wtn, stb, stn = _torsion_outputs(
                tor_rigid, tr, wtb_r1, wtb1, wtn1, stb, stn
            )
            vh += wtb + wtn
            x0 = ((((vb - wn) - wtn) - wb) - wtb_r) - ktb0 * xtb
        else:
            x0 = ((vb - wn) - wb_r) - hb0 * xb

        # contact temperature
        temp = ambient
        if thermal_mode > 0:
            if lumped:
                temp += heat0
            else:
                for i in range(n_modes):
                    temp += heat_state[i]

        # 2. friction solve
        ax = abs(x0)
        direction = 1 if x0 >= 0.0 else -1
        q_heat = 0.0
        q_za = 0.0  # the exponent's heat input is q_za q_zb
        q_zb = 0.0
        fy = x0
        slipping = False
        if slip_dir != 0 or ax > c_lb * fb:  # else sticking whatever mu(T) is
            scale = 1.0
            mu_thermal = 0.0
            u = 0.0
            e1 = 1.0
            if thermal_mode > 0:
                if lumped:  # the scaled state's exp, or (the thermal law) the old one
                    e_z = _exp2n(z_heat) if thermal_mode == 2 else _exp(z_heat)
                else:
                    e_z = _exp((temp - t_soft) * t_inv_width)
                e1 = 1.0 + e_z
                u = 1.0 / e1
                if thermal_mode == 1:
                    mu_thermal = t_mu_hot + t_dmu * u
                    level = mu_thermal
                else:
                    scale = s_hot + s_dmu * u
                    level = scale
                if adaptive and slip_dir == 0 and z_heat >= z0c:
                    c_lb = (c_mu * max(lb_glob, level * LEVEL_MARGIN)) * y_str
            if code == THERMAL:
                mu_stat = mu_thermal
            else:
                mu_stat = mu_s_curve * scale
            go_slip = True
            if direction != slip_dir:
                go_slip = ax > (mu_stat * y_str) * fb
            if go_slip:
                kk = y_str * fb
                k = kk * scale
                if code == THERMAL:
                    km = kk * mu_thermal
                    d = ax - km
                    if d > 0.0:
                        slipping = True
                        fy = math.copysign(km, x0)
                        q_heat = mu_thermal * d
                        q_za = gw
                        q_zb = q_heat
                else:
                    if thermal_mode == 2:
                        # k = kk (s_hot + s_dmu u), u = 1/e1, spread out; the quadratic times e1
                        # (p = b e1, its discriminant e1^2 disc): no wait for the division
                        ks = kk * s_hot
                        kd = kk * s_dmu
                        p = _fma((hyp_v - ax) + ks * hyp_d, e1, kd * hyp_d)
                        disc = _fma(
                            p, p, -(_fma(hyp_v4 * (ks * hyp_s - ax), e1, kd * hyp_sv4) * e1)
                        )
                        s = math.sqrt(disc)  # NaN: no root
                        if s > p:
                            slipping = True
                            hu = 0.5 * u  # 1 / (2 e1)
                            sp = s - p  # 2 D e1
                            # k mu(D) = ax - D in [0, the static level] (0 without bow force)
                            m = _clamp(_fma(sp, -hu, ax), kk * hyp_smax)
                            fy = math.copysign(m, x0)
                            if fb > 0.0:
                                ikk = 1.0 / kk
                                dd = sp * hu  # D
                                q_heat = (m * dd) * ikk  # mu(D) scale D = (ax - D) D / kk
                                q_za = (
                                    (gw * ikk) * hu
                                ) * sp  # the exponent's input waits for m alone
                                q_zb = m
                    else:
                        b = (hyp_v + k * hyp_d) - ax
                        s = math.sqrt(b * b - hyp_v4 * (k * hyp_s - ax))  # NaN: no root
                        if s > b:
                            slipping = True
                            # k mu(D) = ax - D = (ax + b/2) - s/2 in [0, the static level] (0
                            # without bow force); s/2 is exact: one fma rounds as (ax + hb) - hs
                            m = _clamp(_fma(s, -0.5, ax + 0.5 * b), kk * hyp_smax)
                            fy = math.copysign(m, x0)
        if slipping:
            if es_on and slip_dir == 0:  # stick -> slip transition
                _es_slip(es, t, period, stop_tol)
            slip_dir = direction
        else:
            slip_dir = 0
        f = fy * inv_y
        v = vh + fy

        # heat input: |f dv| / F (the heat capacity scales with F)
        if thermal_mode > 0 and fb > 0.0:
            q = q_heat
            if lumped:  # the state stays in a register
                heat0 = heat0 * decay0 + gain0 * q
                z_heat = _fma(q_za, q_zb, z_heat * decay0 + zc)
            else:
                for i in range(n_modes):
                    heat_state[i] = heat_state[i] * heat_decay[i] + heat_gain[i] * q
            if q > 0.0:  # heating: the level may fall below the last one computed
                c_lb = (c_mu * lb_glob) * y_str

        # 3. outgoing waves
        ft = fy * c_t
        iw = t8 & mask8
        un = wb + ft
        ring[_u(iw)] = wn + ft
        ring[_u(iw + 1)] = un
        if torsion_on:
            ftt = fy * c_tt
            utb = wtn + ftt
            utn = wtb + ftt
            ring[_u(iw + 3)] = utb
            ring[_u(iw + 4)] = utn
        a = ring[_u((t8 - off_a) & mask8)]
        rb1 = nb0_b * a + a1_b * rb1
        sb = p_b * sb + ps_b * rb1
        rb = g_b * rb1 + gs_b * sb
        ring[_u(iw + 2)] = rb
        if iw < 24:  # the first three positions are mirrored past the end
            ring[_u(iw + size8 + 1)] = un
            ring[_u(iw + size8 + 2)] = rb
            if torsion_on:
                ring[_u(iw + size8 + 3)] = utb
                ring[_u(iw + size8 + 4)] = utn

        # 4. outputs
        out_bridge[ut] = z0 * (a - rb)
        out_v[ut] = v
        out_f[ut] = f
        out_stuck[ut] = 1 if slip_dir == 0 else 0
        if thermal_mode > 0:
            out_temp[ut] = temp

        # early stop: a steady periodic pattern held for stop_periods periods after settling
        if es_on and _es_stop(es, t, stop_periods, stop_other, min_stop, min_stop_h, period):
            return _tt_back(ring, buf_a, buf_n, buf_b, buf_tb, buf_tn, mask, out_v, out_f, t + 1)
    return _tt_back(ring, buf_a, buf_n, buf_b, buf_tb, buf_tn, mask, out_v, out_f, n_total)


@njit(cache=True, nogil=True, error_model="numpy")
def _tt_torsion(args: tuple) -> int:
    """:func:`_tt_loop` for torsion alone (the hyperbolic law)."""
    return _tt_loop(args, True, TT_TORSION)


@njit(cache=True, nogil=True, error_model="numpy")
def _tt_law_torsion(args: tuple) -> int:
    """:func:`_tt_loop` for the thermal law (lumped heat) with torsion."""
    return _tt_loop(args, True, TT_LAW)


@njit(cache=True, nogil=True, error_model="numpy")
def _tt_law(args: tuple) -> int:
    """:func:`_tt_loop` for the thermal law (lumped heat)."""
    return _tt_loop(args, False, TT_LAW)


@njit(cache=True, nogil=True, error_model="numpy")
def _tt_scaling_torsion(args: tuple) -> int:
    """:func:`_tt_loop` for thermal scaling (lumped heat) with torsion."""
    return _tt_loop(args, True, TT_SCALING)


@njit(cache=True, nogil=True, error_model="numpy")
def _tt_scaling(args: tuple) -> int:
    """:func:`_tt_loop` for thermal scaling (lumped heat)."""
    return _tt_loop(args, False, TT_SCALING)


@njit(cache=True, nogil=True, error_model="numpy")
def _tt_generic(args: tuple) -> int:
    """:func:`_tt_loop` with the family read from ``ints`` (diffusion heat)."""
    return _tt_loop(args, args[3][6] == 1, TT_GENERIC)


@njit(cache=True, nogil=True, error_model="numpy")
def _run_tt(args: tuple) -> int:
    """:func:`_tt_loop`, compiled for each family (each copy a function of its own): torsion
    alone; the thermal law and thermal scaling with the lumped heat model, each with torsion
    and without; and one copy that reads the family from ``ints`` at run time (the diffusion
    heat model).

    ``args`` are :func:`run_msw`'s arguments as one tuple: each family's copy is a function of
    its own, and one tuple keeps their calls from repeating the 26 names."""
    ints = args[3]
    heat_decay = args[11]
    torsion = ints[6] == 1
    if heat_decay.shape[0] == 1 or ints[5] == 0:
        if ints[5] == 0 and torsion:
            return _tt_torsion(args)
        if ints[5] == 1 and ints[4] == THERMAL:
            if torsion:
                return _tt_law_torsion(args)
            return _tt_law(args)
        if ints[5] == 2 and ints[4] == HYPERBOLIC:
            if torsion:
                return _tt_scaling_torsion(args)
            return _tt_scaling(args)
    return _tt_generic(args)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _base_loop(args: tuple, es_on: bool, vf_on: bool) -> int:
    """The base model's loop (the hyperbolic law, no effect, recording on): :func:`_run_full`
    with every effect branch removed, the same arithmetic in the same order (so bit-identical
    results: the factors that are exactly 1 there are left out here), and no loop-invariant
    flag tests left in the loop (``es_on``, early stopping, is a compile-time constant of the
    copies :func:`_run_base` inlines; so is ``vf_on``, whether ``v``, ``f`` and the stick/slip
    state are stored: record mode 2 keeps the bridge force alone, for sweeps and diagnosis).

    The three lines live interleaved in one linear buffer (:func:`_lin_in`), a chunk of
    ``4 (mask + 1)`` samples at a time behind the ``mask + 1`` samples before it (copied to
    its front after each chunk), so each Lagrange read is one index without a wrap and four
    loads at fixed offsets, and each write needs no mirror; the finiteness of ``v`` and ``f``
    is tested on the recorded outputs at the end (:func:`_checked`)."""
    (
        bow_speed,
        bow_force,
        z0,
        ints,
        reals,
        h_bridge,
        h_nut,
        _h_tb,
        _h_tn,
        fparams,
        _tparams,
        _heat_decay,
        _heat_gain,
        buf_a,
        buf_b,
        buf_n,
        _buf_tb,
        _buf_tn,
        _heat_state,
        _ap_state,
        out_bridge,
        out_v,
        out_f,
        out_stuck,
        _out_temp,
        _out_hair,
    ) = args  # run_msw's arguments, in its order (one tuple: see _run_tt)

    n_total = bow_speed.shape[0]
    mask = ints[0]
    n_tb = ints[1]
    m_b = ints[2]
    m_n = ints[3]
    stop_periods = ints[12]
    min_stop = ints[13]
    min_stop_h = ints[15]
    stop_other = ints[16]
    nb0_b = -reals[0]
    a1_b = reals[1]
    nb0_n = -reals[2]
    a1_n = reals[3]
    period = reals[16]
    stop_tol = reals[17]
    g_b, gs_b, p_b, ps_b, g_n, gs_n, p_n, ps_n = _restoration(reals)
    hb0, hb1, hb2, hb3 = h_bridge[0], h_bridge[1], h_bridge[2], h_bridge[3]
    hn0, hn1, hn2, hn3 = h_nut[0], h_nut[1], h_nut[2], h_nut[3]

    y_trans = 0.5 / z0
    y_str = y_trans + 0.0
    inv_y = 1.0 / y_str
    rb = 0.0
    rb1 = 0.0
    sb = 0.0
    wn = 0.0
    wn1 = 0.0
    sn = 0.0
    slip_dir = 0  # 0 sticking, else the sign of x0 while slipping
    es = np.zeros(ES_SIZE)  # early-stop state, allocated once before the loop
    es[11] = -1.0
    mu_s_curve, _ = curve_mu(HYPERBOLIC, fparams, 0.0)
    mu_s_y = mu_s_curve * y_str  # the sticking limit on |x0| is mu_s y F
    hyp_s = fparams[0]
    hyp_d = fparams[1]
    hyp_v = fparams[2]
    hyp_v4 = 4.0 * hyp_v

    # the lines interleaved in one linear buffer, chunk by chunk: position p of line L at
    # lin[4 p + L] (L: 0 a, 1 n, 2 b); positions 0 .. h-1 hold the h samples before the chunk,
    # sample t of the chunk starting at t0 sits at position h + t - t0 (no wrap in the loop)
    h = mask + 1
    chunk = 4 * h
    lin = np.empty(4 * (h + chunk))
    _lin_in(lin, 0, buf_a, mask)
    _lin_in(lin, 1, buf_n, mask)
    _lin_in(lin, 2, buf_b, mask)
    off_b = 4 * (m_b + 2)
    off_n = 4 * (m_n + 2)
    off_a = 4 * n_tb

    t0 = 0
    while True:
        t1 = min(t0 + chunk, n_total)
        qoff = 4 * (h - t0)  # sample t at position t + h - t0
        for t in range(t0, t1):
            ut = _u(t)
            vb = bow_speed[ut]
            fb = bow_force[ut]
            q = 4 * t + qoff
            ib = q - off_b
            xb = lin[_u(ib + 14)]
            wb_r = (hb3 * lin[_u(ib + 2)] + hb2 * lin[_u(ib + 6)]) + hb1 * lin[_u(ib + 10)]
            wb = wb_r + hb0 * xb
            i_n = q - off_n
            x_n = (
                (hn3 * lin[_u(i_n + 1)] + hn2 * lin[_u(i_n + 5)]) + hn1 * lin[_u(i_n + 9)]
            ) + hn0 * lin[_u(i_n + 13)]
            wn1 = nb0_n * x_n + a1_n * wn1
            sn = p_n * sn + ps_n * wn1
            wn = g_n * wn1 + gs_n * sn
            vh = wb + wn

            x0 = ((vb - wn) - wb_r) - hb0 * xb
            ax = abs(x0)
            direction = 1 if x0 >= 0.0 else -1
            # sticking (slip_dir 0) or about to cross the contact velocity: stick if it can
            go_slip = True
            if direction != slip_dir:
                go_slip = ax > mu_s_y * fb
            fy = x0
            slipping = False
            if go_slip:
                kk = y_str * fb
                b = (hyp_v + kk * hyp_d) - ax
                s = math.sqrt(b * b - hyp_v4 * (kk * hyp_s - ax))  # NaN: no root
                if s > b:
                    slipping = True
                    # sign (ax - D), |.| in [0, the static level] (exactly 0 without bow
                    # force); (ax + b/2) - s/2 with s/2 exact, so one fma rounds it alike
                    m = _clamp(_fma(s, -0.5, ax + 0.5 * b), kk * hyp_s)
                    fy = math.copysign(m, x0)
            if slipping:
                if es_on and slip_dir == 0:  # stick -> slip transition
                    _es_slip(es, t, period, stop_tol)
                slip_dir = direction
            else:
                slip_dir = 0
            f = fy * inv_y
            v = vh + fy

            un = wb + fy
            lin[_u(q)] = wn + fy
            lin[_u(q + 1)] = un
            a = lin[_u(q - off_a)]
            rb1 = nb0_b * a + a1_b * rb1
            sb = p_b * sb + ps_b * rb1
            rb = g_b * rb1 + gs_b * sb
            lin[_u(q + 2)] = rb
            out_bridge[ut] = z0 * (a - rb)
            if vf_on:
                out_v[ut] = v
                out_f[ut] = f
                out_stuck[ut] = 1 if slip_dir == 0 else 0
            if es_on and _es_stop(es, t, stop_periods, stop_other, min_stop, min_stop_h, period):
                return _lin_back(
                    lin,
                    t + 1 - t0,
                    t + 1,
                    buf_a,
                    buf_n,
                    buf_b,
                    mask,
                    out_v,
                    out_f,
                    out_bridge,
                    vf_on,
                )
        if t1 >= n_total:
            return _lin_back(
                lin, t1 - t0, t1, buf_a, buf_n, buf_b, mask, out_v, out_f, out_bridge, vf_on
            )
        src = 4 * (t1 - t0)  # the chunk's last h positions become the next one's history
        for i in range(4 * h):
            lin[_u(i)] = lin[_u(src + i)]
        t0 = t1


@njit(cache=True, nogil=True, error_model="numpy")
def _run_base(args: tuple) -> int:
    """:func:`_base_loop`, compiled with and without early stopping, and with and without
    the ``v``, ``f`` and stick/slip records (record mode 2 leaves them out).

    ``args``: :func:`run_msw`'s arguments as one tuple."""
    ints = args[3]
    es_on = ints[12] > 0
    if ints[14] == 2:  # the bridge force alone
        if es_on:
            return _base_loop(args, True, False)
        return _base_loop(args, False, False)
    if es_on:
        return _base_loop(args, True, True)
    return _base_loop(args, False, True)


@njit(cache=True, nogil=True, error_model="numpy")
def run_msw(
    bow_speed: np.ndarray,
    bow_force: np.ndarray,
    z0: float,
    ints: np.ndarray,
    reals: np.ndarray,
    h_bridge: np.ndarray,
    h_nut: np.ndarray,
    h_tb: np.ndarray,
    h_tn: np.ndarray,
    fparams: np.ndarray,
    tparams: np.ndarray,
    heat_decay: np.ndarray,
    heat_gain: np.ndarray,
    buf_a: np.ndarray,
    buf_b: np.ndarray,
    buf_n: np.ndarray,
    buf_tb: np.ndarray,
    buf_tn: np.ndarray,
    heat_state: np.ndarray,
    ap_state: np.ndarray,
    out_bridge: np.ndarray,
    out_v: np.ndarray,
    out_f: np.ndarray,
    out_stuck: np.ndarray,
    out_temp: np.ndarray,
    out_hair: np.ndarray,
) -> int:
    """Simulate ``len(bow_speed)`` samples (or fewer with early stopping).

    ``ints`` (int64): ``[mask, n_to_bridge, m_bridge, m_nut, friction_code, thermal_mode,
    torsion, m_tb, m_tn, n_allpass, contact_growth, hair_mode, stop_periods, min_stop_sample,
    record, min_stop_helmholtz_sample, stop_periods_other]``. ``reals`` (float64):
    ``[b0_bridge, a1_bridge, b0_nut, a1_nut, zt, b0_tb, a1_tb, b0_tn, a1_tn, a_allpass,
    growth, growth_tau_samples, hair_k, hair_r, hair_m, dt, period_samples, stop_tol,
    gain_bridge, gain_nut, restore_pole_bridge, restore_pole_nut, gain_tb, gain_tn,
    restore_pole_tb, restore_pole_tn]`` (the ends' and the torsional lines' reflections as
    :class:`playmap.physics.string.ReflectionFilter` computes them).
    ``record``: 0 nothing, 1 every output, 2 the bridge force (the base loop then leaves
    ``out_v``, ``out_f`` and ``out_stuck`` untouched; the other loops record everything as
    for 1, so those must be full length either way). ``thermal_mode``: 0 none, 1 the thermal
    law, 2 thermal
    scaling of a curve law. ``hair_mode``: 0 none, 1 massless spring-dashpot, 2 with mass.
    Buffers are zeroed by the caller (string at rest). Returns the number of samples simulated,
    or ``STATUS_NONFINITE`` if the state became non-finite.

    Three loops, one per family, with identical arithmetic: the base model (the hyperbolic
    law, no effect) runs :func:`_run_base`; torsion and/or thermal friction with the
    hyperbolic or the thermal law, without hair, growth or dispersion, :func:`_run_tt`;
    anything else (other curve laws, recording off) :func:`_run_full`. Flags that are off
    leave no branches (or live state) in the specialised loops. A non-finite state returns
    ``STATUS_NONFINITE`` from every loop (the specialised ones find it in the recorded ``v``
    and ``f`` at the end, the general one at the sample).
    """
    args = (
        bow_speed,
        bow_force,
        z0,
        ints,
        reals,
        h_bridge,
        h_nut,
        h_tb,
        h_tn,
        fparams,
        tparams,
        heat_decay,
        heat_gain,
        buf_a,
        buf_b,
        buf_n,
        buf_tb,
        buf_tn,
        heat_state,
        ap_state,
        out_bridge,
        out_v,
        out_f,
        out_stuck,
        out_temp,
        out_hair,
    )
    recording = ints[14] != 0  # else only the general loop (it tests every sample)
    if recording and (
        ints[4] == HYPERBOLIC
        and ints[5] == 0
        and ints[6] == 0
        and ints[9] == 0
        and (ints[10] == 0 and ints[11] == 0)
    ):
        return _run_base(args)
    if recording and (
        ints[9] == 0
        and ints[10] == 0
        and ints[11] == 0
        and (ints[4] == HYPERBOLIC or ints[4] == THERMAL)
    ):
        return _run_tt(args)
    return _run_full(*args)
