"""``prepare(config) -> KernelInputs``: the only place where configs become kernel numbers.

Delay bookkeeping (all in samples, ``P = fs / f0 = 2L/c``): the bridge round trip ``beta P`` is an
integer stretch to the bridge, the bridge filter's phase delay at f0, and a fractional return
stretch; the nut round trip ``(1 - beta) P`` is one fractional stretch, the nut filter's and
the dispersion allpasses' phase delays at f0. Both therefore realise beta and f0 exactly at the
fundamental (to the accuracy of the Lagrange reader, far better than 0.1 %).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from playmap.config import SimConfig
from playmap.errors import InputError
from playmap.physics import friction as fr
from playmap.physics.gesture import bow_force_n, bow_speed_m_s, settle_time_s
from playmap.physics.string import (
    Dispersion,
    ReflectionFilter,
    design_dispersion,
    design_loss_filter,
    lagrange3,
    reflection_phase_delays,
)

#: Early stop: periods that another pattern (multiple slip, or no slip at all) must hold after
#: the gesture has settled.
STOP_PERIODS_OTHER = 150
#: Early stop: slip-interval tolerance, as a fraction of the nominal period.
STOP_TOLERANCE = 0.03


class KernelInputs(NamedTuple):
    """Arrays and scalars for :func:`playmap.kernels.msw.run_msw` (see its docstring)."""

    bow_speed_m_s: np.ndarray
    bow_force_n: np.ndarray
    z0_kg_s: float
    ints: np.ndarray
    reals: np.ndarray
    h_bridge: np.ndarray
    h_nut: np.ndarray
    h_tb: np.ndarray
    h_tn: np.ndarray
    fparams: np.ndarray
    tparams: np.ndarray
    heat_decay: np.ndarray
    heat_gain: np.ndarray
    buffer_size: int
    n_allpass: int
    f0_hz: float
    sample_rate_hz: float
    bridge_filter: ReflectionFilter
    nut_filter: ReflectionFilter


def _end_filter(
    cfg: SimConfig, fs: float, loss_f0_np: float, loss_ref_np: float
) -> ReflectionFilter:
    """One end's reflection for the given losses (nepers) at f0 and ``q_ref_hz``, with the
    string's DC behaviour (``rigid_at_dc``, ``dc_corner_f0``)."""
    s = cfg.string
    return design_loss_filter(
        loss_f0_np,
        loss_ref_np,
        s.fundamental_hz,
        s.q_ref_hz,
        fs,
        "string.q_ref",
        s.rigid_at_dc,
        s.dc_corner_f0,
    )


@functools.lru_cache(maxsize=256)
def _dispersion(
    inharmonicity: float,
    period: float,
    f0: float,
    fs: float,
    bridge: ReflectionFilter,
    nut: ReflectionFilter,
) -> Dispersion:
    """The dispersion allpass chain, compensating the loss filters' own dispersion (cached:
    the fit takes milliseconds to a second and a sweep asks for the same one in every cell)."""

    def excess_delay(omega: np.ndarray) -> np.ndarray:
        w = np.concatenate([[2.0 * math.pi * f0 / fs], omega])
        d = reflection_phase_delays(bridge, w) + reflection_phase_delays(nut, w)
        return np.asarray(d[1:] - d[0])

    return design_dispersion(inharmonicity, period, f0, fs, excess_delay=excess_delay)


def gesture_samples(config: SimConfig) -> int:
    """Samples the gesture lasts (duration times sample rate, at least one): what a run
    simulates unless early stopping ends it sooner."""
    return max(1, int(round(config.gesture.duration_s * config.simulation.sample_rate_hz)))


def prepare(config: SimConfig) -> KernelInputs:
    """Turn a validated config into kernel inputs (delays, filters, friction vectors, gesture)."""
    s = config.string
    g = config.gesture
    fs = config.simulation.sample_rate_hz
    f0 = s.fundamental_hz
    z0 = s.impedance_kg_s
    period = fs / f0
    n = gesture_samples(config)
    eff = config.effects

    share = s.bridge_loss_share
    l0, l2 = s.loss_coefficients()
    loss_f0 = l0 + l2  # per round trip, nepers
    loss_ref = l0 + l2 * (s.q_ref_hz / f0) ** 2
    bridge = _end_filter(config, fs, share * loss_f0, share * loss_ref)
    nut = _end_filter(config, fs, (1.0 - share) * loss_f0, (1.0 - share) * loss_ref)
    if g.beta * period - bridge.phase_delay_f0 < 2.0:
        # Very near the bridge the low-pass's own delay would not fit in the bow-bridge round
        # trip: the bridge then reflects with its share of the loss at f0, flat in frequency
        # above the DC restoration's corner, and the nut end takes all the frequency-dependent
        # loss (the loop's loss is unchanged).
        flat = share * loss_f0
        bridge = _end_filter(config, fs, flat, flat)
        nut = _end_filter(config, fs, loss_f0 - flat, loss_ref - flat)

    # bridge side: integer stretch to the bridge, filter, fractional stretch back
    round_b = g.beta * period - bridge.phase_delay_f0
    if round_b < 2.0:
        raise InputError(
            "simulation.sample_rate_hz",
            f"too low for beta = {g.beta:g}: the bow-bridge round trip beta fs/f0 = "
            f"{g.beta * period:.2f} samples must exceed the bridge filter's delay "
            f"({bridge.phase_delay_f0:.2f}) by 2",
        )
    # the bridge tap sits half-way; very near the bridge it moves towards the bow (>= 0)
    n_tb = max(
        0, int(math.floor(min(0.5 * g.beta * period - 0.5 * bridge.phase_delay_f0, round_b - 2.0)))
    )
    m_b, h_b = lagrange3(round_b - n_tb)

    # nut side: fractional stretch, optional dispersion allpasses, filter
    round_n = (1.0 - g.beta) * period - nut.phase_delay_f0
    disp = (
        _dispersion(eff.bending_stiffness.inharmonicity, period, f0, fs, bridge, nut)
        if eff.bending_stiffness.enabled
        else Dispersion(0, 0.0, 0.0)
    )
    if disp.sections:
        # the fitted constant replaces the plain delay that the allpass chain takes up
        round_n -= disp.delay_correction
    if round_n < 2.0:
        raise InputError(
            "effects.bending_stiffness.inharmonicity",
            "too large for this string and sample rate (the nut delay would be negative)",
        )
    m_n, h_n = lagrange3(round_n)

    # torsion: its own round trips, c_t = speed_ratio c, Q_t constant over the first modes
    tor = eff.torsion
    zt = z0 * tor.impedance_ratio
    m_tb = m_tn = 2
    h_tb = h_tn = np.zeros(4)
    tb = tn = ReflectionFilter(0.0, 0.0, 1.0, 0.0, 0.0)
    if tor.enabled:
        ft0 = tor.speed_ratio * f0
        loss1 = math.pi / tor.q
        f_ref = min(3.0 * ft0, 0.3 * fs)
        loss_ref = loss1 * f_ref / ft0
        tb = design_loss_filter(
            0.5 * loss1, 0.5 * loss_ref, ft0, f_ref, fs, "effects.torsion.q", tor.rigid_at_dc
        )
        if tor.rigid_at_dc and tb.restore_pole == 0.0:
            # the design fell back to the plain one-pole: say so rather than leak in silence
            raise InputError(
                "effects.torsion.q",
                f"{tor.q:g} is too low for rigid_at_dc: a loss of {0.5 * loss1:.2f} neper a "
                "reflection cannot be restored to unit gain at DC (raise q, or set "
                "effects.torsion.rigid_at_dc = false)",
            )
        tn = tb
        d_tb = g.beta * period / tor.speed_ratio - tb.phase_delay_f0
        d_tn = (1.0 - g.beta) * period / tor.speed_ratio - tn.phase_delay_f0
        # Near the bridge the torsional round trip can be shorter than the reader's 2-sample
        # minimum (beta P / speed_ratio < 2 + filter delay): it is then held at 2 samples. That
        # short segment acts almost as a rigid end either way; the nut side stays exact.
        d_tb = max(d_tb, 2.0)
        m_tb, h_tb = lagrange3(d_tb)
        m_tn, h_tn = lagrange3(d_tn)

    # friction
    fric = config.friction
    code = fr.CODES[fric.law]
    fparams = fr.curve_params(fric) if code != fr.THERMAL else np.zeros(1)
    thermal_mode = 0
    tparams = np.zeros(5)
    heat_decay = np.zeros(0)
    heat_gain = np.zeros(0)
    if code == fr.THERMAL:
        thermal_mode = 1
        tp = fric.thermal
    elif eff.thermal.enabled:
        thermal_mode = 2
        tp = eff.thermal
    if thermal_mode:
        tparams = fr.thermal_params(tp)
        heat_decay, heat_gain = fr.heat_modes(tp, fs)

    cg = eff.contact_growth
    hair = eff.bow_hair_compliance
    hair_mode = 0
    if hair.enabled:
        hair_mode = 2 if hair.mass_kg > 0 else 1

    # Helmholtz motion held for N periods ends a run, even while the bow still accelerates
    # (counting them once it has settled was measured and not adopted: docs/design/kernel.md);
    # other patterns and silence count only once the gesture has settled
    hold = config.simulation.early_stop_periods
    stop_periods = hold if config.simulation.early_stop else 0
    min_stop = int(math.ceil(settle_time_s(g) * fs + STOP_PERIODS_OTHER * period))
    min_stop_helmholtz = int(math.ceil(hold * period))

    longest = max(round_b, round_n, float(n_tb)) + 8
    size = 1 << int(math.ceil(math.log2(longest)))
    ints = np.array(
        [
            size - 1,
            n_tb,
            m_b,
            m_n,
            code,
            thermal_mode,
            1 if tor.enabled else 0,
            m_tb,
            m_tn,
            disp.sections,
            1 if cg.enabled else 0,
            hair_mode,
            stop_periods,
            min_stop,
            1,
            min_stop_helmholtz,
            STOP_PERIODS_OTHER,
        ],
        dtype=np.int64,
    )
    reals = np.array(
        [
            bridge.b0,
            bridge.a1,
            nut.b0,
            nut.a1,
            zt,
            tb.b0,
            tb.a1,
            tn.b0,
            tn.a1,
            disp.a,
            cg.growth,
            cg.time_constant_s * fs,
            hair.stiffness_n_m,
            hair.damping_kg_s,
            max(hair.mass_kg, 1e-12),
            1.0 / fs,
            period,
            STOP_TOLERANCE,
            bridge.gain,
            nut.gain,
            bridge.restore_pole,
            nut.restore_pole,
            tb.gain,
            tn.gain,
            tb.restore_pole,
            tn.restore_pole,
        ]
    )
    return KernelInputs(
        bow_speed_m_s=bow_speed_m_s(g, fs, n),
        bow_force_n=bow_force_n(g, fs, n),
        z0_kg_s=z0,
        ints=ints,
        reals=reals,
        h_bridge=h_b,
        h_nut=h_n,
        h_tb=h_tb,
        h_tn=h_tn,
        fparams=fparams,
        tparams=tparams,
        heat_decay=heat_decay,
        heat_gain=heat_gain,
        buffer_size=size,
        n_allpass=disp.sections,
        f0_hz=f0,
        sample_rate_hz=fs,
        bridge_filter=bridge,
        nut_filter=nut,
    )
