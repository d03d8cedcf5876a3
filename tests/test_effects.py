"""Physics of the switchable effects (effects issue): each one does what the literature says,
and with every effect disabled the base model is reproduced bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from physics_helpers import cello_d, helmholtz_at, slip_starts
from playmap.config import load_config
from playmap.features import normalised_rms_difference, period_average
from playmap.physics.model import prepare
from playmap.simulate import Run, run_kernel, simulate

BETA = 0.0899
FS = 88200.0
F0 = 146.8
PERIOD = FS / F0  # samples


def _refine_peak(y: np.ndarray, k: int) -> float:
    """Parabolic interpolation of a peak of ``y`` at index ``k`` (fractional index)."""
    a, b, c = y[k - 1], y[k], y[k + 1]
    return k + 0.5 * (a - c) / (a - 2.0 * b + c)


def _free_inputs(*overrides: str):
    """Kernel inputs with the bow lifted (zero normal force throughout)."""
    inputs = prepare(cello_d("gesture.force_n=1e-12", *overrides))
    return inputs._replace(bow_force_n=np.zeros_like(inputs.bow_force_n))


def _friction_loop_gap(run: Run, periods: int = 10) -> float:
    """Largest difference of mu = f/F between the accelerating and decelerating halves of the
    slip at equal sliding speed, over the last ``periods`` periods (0 for a single curve)."""
    period = int(round(run.sample_rate_hz / run.f0_hz))
    sl = slice(-periods * period, None)
    mu = run.friction_force_n[sl] / run.force_n[sl]
    dv = np.abs(run.bow_speed_m_s[sl] - run.bow_velocity_m_s[sl])
    slipping = ~run.stuck[sl]
    accel = np.gradient(dv) > 0
    top = dv[slipping].max()
    gaps = [0.0]
    for s in np.linspace(0.2, 0.6, 5) * top:
        near = slipping & (np.abs(dv - s) < 0.05 * top)
        up, down = mu[near & accel], mu[near & ~accel]
        if up.size and down.size:
            gaps.append(abs(up.mean() - down.mean()))
    return max(gaps)


# ---- disabled effects ---------------------------------------------------------------------
DISABLED_BUT_CHANGED = [
    "effects.torsion.speed_ratio=3.0",
    "effects.torsion.impedance_ratio=1.5",
    "effects.torsion.q=20.0",
    "effects.thermal.mu_cold=0.9",
    "effects.thermal.cooling_time_s=0.01",
    'effects.thermal.heat_model="diffusion"',
    "effects.contact_growth.growth=0.8",
    "effects.contact_growth.time_constant_s=0.01",
    "effects.bow_hair_compliance.stiffness_n_m=1e4",
    "effects.bow_hair_compliance.mass_kg=0.01",
    "effects.bending_stiffness.inharmonicity=3e-4",
    "effects.creep.stiffness_n_m=1e5",
]


def test_creep_is_refused_until_it_is_implemented():
    # enabled, it ran the base model bit for bit, as if creep had been simulated
    from playmap.errors import InputError

    with pytest.raises(InputError, match=r"creep \(elastic pre-sliding\) is not implemented"):
        cello_d("effects.creep.enabled=true")


@pytest.mark.parametrize("law", ["hyperbolic", "thermal"])
def test_disabled_effects_reproduce_the_base_model_bit_for_bit(law):
    base = simulate(
        cello_d("gesture.force_n=1.0", "gesture.duration_s=0.3", f'friction.law="{law}"')
    )
    other = simulate(
        cello_d(
            "gesture.force_n=1.0",
            "gesture.duration_s=0.3",
            f'friction.law="{law}"',
            *DISABLED_BUT_CHANGED,
        )
    )
    assert other.config.effects.enabled_names() == ()
    assert base.n_samples == other.n_samples
    for name in ("bridge_force_n", "bow_velocity_m_s", "friction_force_n", "stuck"):
        assert np.array_equal(getattr(base, name), getattr(other, name)), name
    assert other.hair_deflection_m is None
    if law == "thermal":
        assert np.array_equal(base.temperature_c, other.temperature_c)
    else:
        assert other.temperature_c is None


# ---- torsion --------------------------------------------------------------------------------
def _torsional_free_decay(beta: float, speed_ratio: float, q: float, rigid_at_dc: str = "false"):
    """Surface velocity at the bow after a torsional pulse leaves it toward the nut, bow lifted:
    ``(v, sample rate, f0)``; there is no transverse motion without bow force."""
    inputs = _free_inputs(
        "gesture.duration_s=0.5",
        f"gesture.beta={beta}",
        "effects.torsion.enabled=true",
        f"effects.torsion.speed_ratio={speed_ratio}",
        f"effects.torsion.q={q}",
        f"effects.torsion.rigid_at_dc={rigid_at_dc}",
    )
    pulse = np.exp(-0.5 * ((np.arange(40) - 20) / 1.5) ** 2)
    _, out = run_kernel(inputs, initial_torsional_nut_wave_m_s=pulse)
    assert np.all(out["bridge"] == 0.0)
    return out["v"], inputs.sample_rate_hz, inputs.f0_hz


def _torsional_period(v: np.ndarray, fs: float, f_t: float) -> float:
    """Full torsional period (samples) from the spectral peak of the torsional fundamental."""
    n = v.size
    spec = np.abs(np.fft.rfft(v * np.hanning(n), 8 * n))
    df = fs / (8 * n)
    lo, hi = int(0.9 * f_t / df), int(1.1 * f_t / df)
    k = lo + int(np.argmax(spec[lo:hi]))
    return fs / (_refine_peak(spec, k) * df)


@pytest.mark.parametrize(("beta", "speed_ratio"), [(BETA, 5.2), (0.15, 3.0)])
def test_torsional_wave_returns_at_the_torsional_delays(beta, speed_ratio):
    """A torsional pulse comes back to the bow from the nut after (1 - beta) P / c_ratio and
    from the bridge after beta P / c_ratio (P = fs / f0): the torsional round trips.

    The full period (the sum) is read from the spectral peak (exact to 0.1 %); the bridge trip
    from the autocorrelation of the pulse pair it makes (the nut arrival, then its inverted
    bridge echo), to 5 % (the loss filter reshapes the echo)."""
    v, fs, f0 = _torsional_free_decay(beta, speed_ratio, 45.0)
    p = fs / f0
    d_bridge, d_nut = beta * p / speed_ratio, (1 - beta) * p / speed_ratio
    period = _torsional_period(v, fs, speed_ratio * f0)
    assert period == pytest.approx(d_bridge + d_nut, rel=1e-3)
    t0 = int(np.argmax(np.abs(v) > 0.05 * np.abs(v).max()))
    win = v[t0 - 8 : t0 + int(d_nut) - 8]
    ac = np.correlate(win, win, "full")[win.size - 1 :]
    lag = 3 + int(np.argmin(ac[3 : int(d_nut) - 20]))
    d_bridge_meas = _refine_peak(-ac, lag)
    assert d_bridge_meas == pytest.approx(d_bridge, rel=0.05)
    assert period - d_bridge_meas == pytest.approx(d_nut, rel=0.01)


@pytest.mark.parametrize("rigid_at_dc", ["false", "true"])
@pytest.mark.parametrize("q", [45.0, 20.0])
def test_torsional_wave_decays_at_its_q(q, rigid_at_dc):
    """The torsional fundamental of the free string decays at sigma = pi f_t / Q_t, whether or
    not the lines' ends hold a static twist."""
    v, fs, f0 = _torsional_free_decay(BETA, 5.2, q, rigid_at_dc)
    f_t = 5.2 * f0
    period = _torsional_period(v, fs, f_t)
    # the filter's phase at f_t is taken off the lines, the restoration's too
    assert period == pytest.approx(fs / f_t, rel=1e-3)
    nw = int(round(4 * period))
    w = np.hanning(nw)
    phasor = np.exp(-2j * np.pi * f_t * np.arange(nw) / fs)
    t0 = int(np.argmax(np.abs(v) > 0.05 * np.abs(v).max()))
    starts = np.arange(t0, t0 + 10 * nw, nw)
    amps = np.array([abs(np.sum(v[s : s + nw] * w * phasor)) for s in starts])
    sigma = -np.polyfit((starts + nw / 2) / fs, np.log(amps), 1)[0]
    assert math.pi * f_t / sigma == pytest.approx(q, rel=0.03)


def _held_bridge_force(*extra: str) -> np.ndarray:
    """A bow that never lets go, at 2 mm/s and 60 N, ends rigid at DC: the period-averaged
    bridge force at 0.1, 0.2 and 0.3 s."""
    run = simulate(
        cello_d(
            "gesture.force_n=60",
            "gesture.bow_speed_m_s=0.002",
            "gesture.duration_s=0.3",
            f"gesture.beta={BETA}",
            "string.rigid_at_dc=true",
            *extra,
        )
    )
    assert run.stuck.all()
    p = int(round(PERIOD))
    return np.array(
        [run.bridge_force_n[int(t * FS) - p : int(t * FS)].mean() for t in (0.1, 0.2, 0.3)]
    )


@pytest.mark.parametrize(
    ("impedance_ratio", "speed_ratio", "q", "tolerance"),
    [(3.3, 5.2, 45.0, 0.01), (1.5, 3.0, 17.0, 0.04)],
)
def test_a_static_twist_held_by_the_bow_does_not_leak(impedance_ratio, speed_ratio, q, tolerance):
    """The string is clamped in rotation at both ends, so a twist held by the bow stays. The
    bow point's displacement is then shared between deflection and twist as their static
    stiffnesses say, Z0 c : Z_t c_t, and the bridge force is 1 / (1 + 1 / (Z_t c_t / Z0 c))
    of the one without torsion, at every instant (``effects.torsion.rigid_at_dc = true``). A
    torsional line whose ends leak at DC (the one-pole alone, the default) lets the twist grow
    without bound instead, and the bridge force falls away over time."""
    params = (
        "effects.torsion.enabled=true",
        f"effects.torsion.impedance_ratio={impedance_ratio}",
        f"effects.torsion.speed_ratio={speed_ratio}",
        f"effects.torsion.q={q}",
    )
    without = _held_bridge_force()
    ratio = _held_bridge_force(*params, "effects.torsion.rigid_at_dc=true") / without
    static = 1.0 / (1.0 + 1.0 / (impedance_ratio * speed_ratio))
    # the loss at f_t makes the line's ends yield a little, more the lossier the line, as the
    # string's ends do (docs/design/kernel.md): the twist is a little larger, never smaller
    assert np.all(ratio <= static + 1e-3) and np.all(ratio >= static - tolerance)
    assert np.ptp(ratio) < 1e-3  # no leak over time
    leaky = _held_bridge_force(*params, "effects.torsion.rigid_at_dc=false") / without
    assert leaky[2] < leaky[0] - 0.1 and leaky[2] < static - 0.2


def test_a_torsional_q_too_low_to_hold_a_twist_is_refused_not_leaked_in_silence():
    from playmap.errors import InputError

    on = ("effects.torsion.enabled=true", "effects.torsion.rigid_at_dc=true")
    with pytest.raises(InputError, match=r"effects\.torsion\.q: 5 is too low for rigid_at_dc"):
        prepare(cello_d(*on, "effects.torsion.q=5"))
    assert prepare(cello_d(*on, "effects.torsion.q=17")).reals[24] > 0.0  # restored
    assert prepare(cello_d("effects.torsion.enabled=true", "effects.torsion.q=5")).reals[24] == 0


def test_torsion_does_not_shrink_the_helmholtz_region():
    """Coarse Schelleng map (14 forces x 3 betas, 1 s step starts): with torsion at least as
    many Helmholtz cells, and the lowest Helmholtz force at each beta no higher (the damped
    torsional waves ease Helmholtz, physics.md §3 [V])."""
    forces = np.geomspace(0.1, 5.0, 14)
    betas = (0.06, BETA, 0.12)
    maps = {}
    for name, extra in (("base", ()), ("torsion", ("effects.torsion.enabled=true",))):
        maps[name] = np.array(
            [[helmholtz_at(f, b, "gesture.duration_s=1.0", *extra) for f in forces] for b in betas]
        )
    assert maps["base"].sum() > 0
    assert maps["torsion"].sum() >= maps["base"].sum()
    for row_base, row_tors in zip(maps["base"], maps["torsion"], strict=True):
        assert np.argmax(row_tors) <= np.argmax(row_base)


# ---- bending stiffness ------------------------------------------------------------------
@pytest.mark.parametrize("inharmonicity", [6e-5, 3e-4])
def test_bending_stiffness_partials_follow_the_stiff_string_law(inharmonicity):
    """Free decay of a pulse (bow lifted): the first 15 partials of the bridge force sit at
    f_n = n f0 sqrt(1 + B' n^2) within 0.3 % (and so are sharp of harmonic n f0)."""
    inputs = _free_inputs(
        "gesture.duration_s=2.0",
        "gesture.beta=0.05",  # no partial up to 15 has a node at the pulse's starting point
        "effects.bending_stiffness.enabled=true",
        f"effects.bending_stiffness.inharmonicity={inharmonicity}",
    )
    pulse = np.exp(-0.5 * ((np.arange(40) - 20) / 2.0) ** 2)
    n, out = run_kernel(inputs, initial_nut_wave_m_s=pulse)
    x = out["bridge"]
    spec = np.log(np.abs(np.fft.rfft(x * np.hanning(n))) + 1e-300)
    df = inputs.sample_rate_hz / n
    f0 = inputs.f0_hz
    for k in range(1, 16):
        expected = k * f0 * math.sqrt(1.0 + inharmonicity * k * k)
        lo, hi = int((expected - 20) / df), int((expected + 20) / df)
        i = lo + int(np.argmax(spec[lo:hi]))
        measured = _refine_peak(spec, i) * df
        assert measured == pytest.approx(expected, rel=3e-3), k
    # the highest partial is audibly sharp of harmonic, by the stiff-string amount
    assert measured / (15 * f0) - 1 > 0.5 * (math.sqrt(1 + 225 * inharmonicity) - 1)


# ---- contact growth -----------------------------------------------------------------------
def _first_slip_mu(run: Run) -> tuple[float, float]:
    """(sticking time before the first slip, s; friction coefficient |f|/F just before it)."""
    s0 = int(slip_starts(run)[0])
    return s0 / run.sample_rate_hz, abs(run.friction_force_n[s0 - 1]) / run.force_n[s0 - 1]


def test_contact_growth_raises_first_slip_friction_with_sticking_time():
    """Constant-acceleration starts: the gentler the acceleration, the longer the string sticks
    before the first slip and the higher the friction coefficient there, as
    mu_s (1 + growth ln(1 + t_stick / tau)); without the effect it is mu_s for every stroke."""
    growth, tau, mu_s = 0.15, 1e-3, 0.8
    times, mus = [], []
    for accel in (8.0, 2.0, 0.5):
        common = ("gesture.force_n=1.0", f"gesture.accel_m_s2={accel}", "gesture.duration_s=0.3")
        t_off, mu_off = _first_slip_mu(simulate(cello_d(*common)))
        assert mu_off == pytest.approx(mu_s, rel=2e-3)
        t_on, mu_on = _first_slip_mu(
            simulate(cello_d(*common, "effects.contact_growth.enabled=true"))
        )
        assert mu_on == pytest.approx(mu_s * (1 + growth * math.log1p(t_on / tau)), rel=2e-3)
        assert t_on > t_off  # the raised limit holds the string longer
        times.append(t_on)
        mus.append(mu_on)
    assert np.all(np.diff(times) > 0)
    assert np.all(np.diff(mus) > 0.05)


# ---- bow-hair compliance ------------------------------------------------------------------
def _sticking_pairs(run: Run) -> np.ndarray:
    """Indices t (after the start-up) where the string sticks at t - 1, t and t + 1."""
    st = run.stuck
    idx = np.flatnonzero(st[1:-1] & st[:-2] & st[2:]) + 1
    return idx[idx > int(5 * PERIOD)]


def test_hair_compliance_contact_moves_at_the_hair_deflection_rate():
    """Massless spring-dashpot hair: while the string sticks, the contact point moves relative
    to the bow exactly at the rate the hair deflection changes (v - v_b = dx/dt at the start
    of each step, the step's mean rate being smaller by (1 - e^-l)/l, l = k dt / r), and the
    hair carries the friction force (k x + r dx/dt = -f)."""
    k, r = 4.83e4, 5.77
    run = simulate(
        cello_d(
            "gesture.force_n=1.0",
            "gesture.duration_s=0.3",
            "effects.bow_hair_compliance.enabled=true",
        )
    )
    assert run.hair_deflection_m is not None
    idx = _sticking_pairs(run)
    dt = 1.0 / run.sample_rate_hz
    rel = run.bow_velocity_m_s[idx] - run.bow_speed_m_s[idx]
    rate = (run.hair_deflection_m[idx] - run.hair_deflection_m[idx - 1]) / dt
    lam = k * dt / r
    assert np.sqrt(np.mean(rel**2)) > 1e-3  # the contact does not follow the bow rigidly
    np.testing.assert_allclose(rate, rel * -math.expm1(-lam) / lam, rtol=1e-6, atol=1e-12)
    assert np.sqrt(np.mean((rel - rate) ** 2)) < 0.06 * np.sqrt(np.mean(rel**2))
    x_prev = run.hair_deflection_m[idx - 1]
    force = -(k * x_prev + r * rel)
    np.testing.assert_allclose(force, run.friction_force_n[idx], rtol=1e-6, atol=1e-9)
    # without the effect the sticking string moves with the bow exactly
    rigid = simulate(cello_d("gesture.force_n=1.0", "gesture.duration_s=0.3"))
    st = rigid.stuck
    np.testing.assert_allclose(rigid.bow_velocity_m_s[st], rigid.bow_speed_m_s[st], atol=1e-12)


def test_hair_compliance_with_mass_contact_moves_at_the_hair_velocity():
    """Hair with a lumped mass: while sticking, the contact velocity relative to the bow is the
    hair's deflection velocity (advanced one step: semi-implicit Euler)."""
    run = simulate(
        cello_d(
            "gesture.force_n=1.0",
            "gesture.duration_s=0.3",
            "effects.bow_hair_compliance.enabled=true",
            "effects.bow_hair_compliance.mass_kg=0.0045",
        )
    )
    idx = _sticking_pairs(run)
    dt = 1.0 / run.sample_rate_hz
    rate = (run.hair_deflection_m[idx] - run.hair_deflection_m[idx - 1]) / dt
    rel_next = run.bow_velocity_m_s[idx + 1] - run.bow_speed_m_s[idx + 1]
    assert np.sqrt(np.mean(rate**2)) > 1e-3
    np.testing.assert_allclose(rel_next, rate, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("damping_kg_s", [0.3, 0.7])
def test_a_hair_mass_at_its_stability_floor_does_not_chatter(damping_kg_s):
    """The explicit hair-velocity update sees the string's impedance as damping while the
    string sticks (``r + 2 Z0``), so the lightest mass allowed is ``(r + 2 Z0) dt``: there the
    run is the massless hair's regime and its bow-point velocity is smooth. A mass that the
    spring-dashpot's own limit (``r dt``) would allow made the velocity flip sign every
    sample (second difference twice the first), and is refused."""
    from playmap.classify.regimes import classify_run
    from playmap.config import lightest_hair_mass_kg
    from playmap.errors import InputError

    hair = "effects.bow_hair_compliance"
    common = (
        "gesture.force_n=1.0",
        "gesture.duration_s=0.3",
        f"{hair}.enabled=true",
        f"{hair}.damping_kg_s={damping_kg_s}",
    )
    floor = lightest_hair_mass_kg(4.83e4, damping_kg_s, 0.55, FS)
    assert floor == pytest.approx((damping_kg_s + 1.1) / FS)
    heavy = simulate(cello_d(*common, f"{hair}.mass_kg={floor}"))
    massless = simulate(cello_d(*common))
    v = heavy.bow_velocity_m_s
    assert np.sqrt(np.mean(np.diff(v, 2) ** 2)) < 1.5 * np.sqrt(np.mean(np.diff(v) ** 2))
    assert classify_run(heavy).regime == classify_run(massless).regime
    with pytest.raises(InputError, match=r"mass_kg=[0-9.e-]+: too light"):
        cello_d(*common, f"{hair}.mass_kg={1.2 * damping_kg_s / FS}")


# ---- thermal effect on a curve law -------------------------------------------------------
@pytest.mark.parametrize("law", ["hyperbolic", "exponential"])
def test_thermal_effect_changes_the_waveform_and_opens_a_friction_loop(law):
    """A curve law follows one friction-velocity curve (no loop); with the thermal effect the
    contact temperature swings every cycle, the friction depends on it (a hysteresis loop)
    and the steady bridge-force waveform changes."""
    common = ("gesture.force_n=0.8", "gesture.duration_s=1.0", f'friction.law="{law}"')
    off = simulate(cello_d(*common))
    on = simulate(cello_d(*common, "effects.thermal.enabled=true"))
    assert off.temperature_c is None and on.temperature_c is not None
    pa = period_average(off.bridge_force_n, off.sample_rate_hz, 1 / off.f0_hz)
    pb = period_average(on.bridge_force_n, on.sample_rate_hz, 1 / on.f0_hz)
    assert normalised_rms_difference(pa, pb) > 0.05
    assert _friction_loop_gap(off) < 0.02
    assert _friction_loop_gap(on) > 0.1
    period = int(round(PERIOD))
    for cycle in np.split(on.temperature_c[-10 * period :], 10):
        assert cycle.max() - cycle.min() > 10.0  # heats while slipping, cools while sticking


def test_a_contact_temperature_gone_non_finite_fails_the_run():
    """A 1 mK softening width overflows the thermal effect's exponent within a few periods;
    the temperature goes NaN while v and f stay finite and every stick test reads NaN as
    "stuck". That is a failed simulation (a failed cell in a sweep), not no_stick_slip."""
    from playmap.simulate import SimulationError

    overrides = [
        "simulation.sample_rate_hz=44100",
        "gesture.duration_s=0.2",
        "gesture.force_n=1.0",
        "effects.thermal.enabled=true",
    ]
    simulate(load_config(overrides=overrides))  # the defaults run
    with pytest.raises(SimulationError, match="non-finite"):
        simulate(load_config(overrides=[*overrides, "effects.thermal.soften_width_k=1e-3"]))
