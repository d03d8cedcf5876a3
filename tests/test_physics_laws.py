"""Physics acceptance of the engine: known regimes at known points, Schelleng's limits,
passivity, convergence, every friction law (engine issue, acceptance 1-5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from physics_helpers import cello_d, force_limits, is_helmholtz, slip_starts
from playmap.features import normalised_rms_difference, period_average
from playmap.physics.model import prepare
from playmap.simulate import run_kernel, simulate

Z0 = 0.55  # cello D preset, kg/s
VB = 0.1  # m/s
BETA = 0.0899
FORCE_INSIDE = 1.2  # N: between this model's limits at BETA (about 0.4 and 2.5 N)


@pytest.fixture(scope="module")
def helmholtz_run():
    return simulate(
        cello_d(f"gesture.force_n={FORCE_INSIDE}", f"gesture.beta={BETA}", "gesture.duration_s=1.0")
    )


def _tail_slips(run, periods=20):
    period = run.sample_rate_hz / run.f0_hz
    slips = slip_starts(run)
    return slips[slips > run.n_samples - periods * period], period


def test_one_slip_per_period_in_last_20(helmholtz_run):
    slips, period = _tail_slips(helmholtz_run)
    intervals = np.diff(slips)
    assert len(slips) in (20, 21)
    assert np.all(np.abs(intervals - period) < 0.05 * period)


def test_period_is_one_over_f0(helmholtz_run):
    slips, _ = _tail_slips(helmholtz_run)
    measured_s = (slips[-1] - slips[0]) / (len(slips) - 1) / helmholtz_run.sample_rate_hz
    assert abs(measured_s * 146.8 - 1.0) < 0.002


def test_slip_lasts_beta_times_period(helmholtz_run):
    run = helmholtz_run
    period = run.sample_rate_hz / run.f0_hz
    tail = run.stuck[-int(20 * period) :]
    slip_fraction = 1.0 - tail.mean()
    assert abs(slip_fraction / BETA - 1.0) < 0.10


def test_bridge_force_drop_is_2_z0_vb_over_beta(helmholtz_run):
    run = helmholtz_run
    period = int(round(run.sample_rate_hz / run.f0_hz))
    tail = run.bridge_force_n[-20 * period :].reshape(20, period)
    drop = np.median(tail.max(axis=1) - tail.min(axis=1))
    expected = 2 * Z0 * VB / BETA
    assert abs(drop / expected - 1.0) < 0.10
    # once per period: the fall is one event (samples falling faster than a third of the
    # steepest fall cluster into one group per period)
    d = np.diff(run.bridge_force_n[-20 * period :])
    steep = np.flatnonzero(d < d.min() / 3)
    events = 1 + np.count_nonzero(np.diff(steep) > period // 4)
    assert events in (19, 20, 21)


def test_bow_speed_scales_the_sawtooth():
    """Scaling law: the model is linear apart from friction, so doubling bow speed, bow force
    and the friction curve's velocity scale v0 together doubles the bridge force exactly."""
    a = simulate(cello_d("gesture.force_n=1.2", "gesture.duration_s=0.6"))
    b = simulate(
        cello_d(
            "gesture.force_n=2.4",
            "gesture.bow_speed_m_s=0.2",
            "friction.v0_m_s=0.4",
            "gesture.duration_s=0.6",
        )
    )
    pa = period_average(a.bridge_force_n, a.sample_rate_hz, 1 / a.f0_hz)
    pb = period_average(b.bridge_force_n, b.sample_rate_hz, 1 / b.f0_hz)
    assert normalised_rms_difference(2 * pa, pb) < 1e-6


@pytest.mark.slow
def test_schelleng_force_limits_scale_with_beta():
    """F_max ~ beta^p (p = -1 +- 0.15), F_min ~ beta^q (q = -2 +- 0.35), and F_max within a
    factor 1.5 of Schelleng's 2 Z0 v_b / (beta (mu_s - mu_d)).

    A log grid (36 forces x 8 betas, 2 s runs so the step-start transient has died down)
    locates each edge; single non-Helmholtz cells inside the wedge (the "speckle" of
    sensitive dependence) do not end it. Betas avoid the wedge's tip (below about 0.05, where
    the two limits meet) and the low-order rational points 1/5, 1/4.
    """
    betas = np.geomspace(0.05, 0.18, 8)
    forces = np.geomspace(0.01, 10.0, 36)
    limits = [force_limits(forces, b, "gesture.duration_s=2.0") for b in betas]
    assert all(lim is not None for lim in limits)
    f_min = np.array([lim[0] for lim in limits])
    f_max = np.array([lim[1] for lim in limits])
    p, log_c_max = np.polyfit(np.log(betas), np.log(f_max), 1)
    q, _ = np.polyfit(np.log(betas), np.log(f_min), 1)
    print(f"Schelleng fit: p = {p:.3f}, q = {q:.3f}")
    assert abs(p + 1.0) <= 0.15
    assert abs(q + 2.0) <= 0.35
    schelleng = 2 * Z0 * VB / (BETA * (0.8 - 0.3))
    fitted = math.exp(log_c_max + p * math.log(BETA))
    assert 1 / 1.5 < fitted / schelleng < 1.5


@pytest.mark.parametrize("rigid_at_dc", ["false", "true"])
def test_string_is_passive_with_the_bow_lifted(rigid_at_dc):
    """A pluck-like pulse on the string with no bow force: the energy per period never grows
    and decays as the Q of the fundamental says."""
    cfg = cello_d(
        "gesture.force_n=1e-12", "gesture.duration_s=1.0", f"string.rigid_at_dc={rigid_at_dc}"
    )
    inputs = prepare(cfg)
    inputs = inputs._replace(bow_force_n=np.zeros_like(inputs.bow_force_n))
    pulse = np.exp(-0.5 * ((np.arange(60) - 30) / 6.0) ** 2)
    n, out = run_kernel(inputs, initial_nut_wave_m_s=pulse)
    period = inputs.sample_rate_hz / inputs.f0_hz
    k = int(n // period)
    energy = np.array(
        [np.sum(out["v"][int(i * period) : int((i + 1) * period)] ** 2) for i in range(k)]
    )
    assert np.all(np.diff(energy) <= 1e-9 * energy[0])
    assert energy[-1] < 0.5 * energy[0]


def _held_deflection_ratios(q_first: float, q_ref: float, *extra: str) -> list[float]:
    """A bow that never lets go, at constant speed v: the bow point moves v t, and at ends
    rigid at DC the bridge force rises as ``T v t / (beta L) = 2 Z0 f0 v t / beta``. The
    period-averaged bridge force over that, half-way through 0.3 s and at its end."""
    speed = 0.002
    run = simulate(
        cello_d(
            "gesture.force_n=60",
            f"gesture.bow_speed_m_s={speed}",
            "gesture.duration_s=0.3",
            f"gesture.beta={BETA}",
            f"string.q_first={q_first}",
            f"string.q_ref={q_ref}",
            *extra,
        )
    )
    assert run.stuck.all()
    period = int(round(run.sample_rate_hz / run.f0_hz))
    ratios = []
    for end in (run.bridge_force_n.size // 2, run.bridge_force_n.size):
        t_mean = (end - 0.5 * period) / run.sample_rate_hz
        expected = 2.0 * Z0 * run.f0_hz * speed * t_mean / BETA
        ratios.append(float(run.bridge_force_n[end - period : end].mean() / expected))
    return ratios


@pytest.mark.parametrize(("q_first", "q_ref", "tolerance"), [(500, 120, 0.02), (30, 208, 0.2)])
def test_a_static_deflection_held_by_the_bow_does_not_leak_from_rigid_ends(
    q_first, q_ref, tolerance
):
    """``string.rigid_at_dc``: however lossy the string, a static deflection costs no energy
    and stays. The loss at f0 makes the ends yield a little (docs/design/kernel.md, "Losses"),
    so the ratio sits a little under 1, and stays there."""
    half, end = _held_deflection_ratios(q_first, q_ref, "string.rigid_at_dc=true")
    assert end == pytest.approx(1.0, abs=tolerance)
    assert end <= 1.0 + 1e-3  # the ends may yield, never push back
    assert end == pytest.approx(half, abs=0.01)  # no leak over time


def test_rigid_ends_yield_more_the_lower_their_corner():
    """Causality ties the ends' loss at f0 to a yield at DC, about the loss over the corner
    frequency (``string.dc_corner_f0``): the static force falls as the corner falls."""
    ratios = [
        _held_deflection_ratios(30, 208, "string.rigid_at_dc=true", f"string.dc_corner_f0={c}")[1]
        for c in (0.2, 0.5, 2.0)
    ]
    assert ratios[0] < ratios[1] - 0.05 < ratios[2] - 0.1 < 0.99


def test_the_first_slip_comes_later_the_more_of_the_loss_the_bridge_takes():
    """Before the first slip the force at the bridge builds over many bow-bridge round trips
    (the bow is near the bridge), so with ends rigid at DC a bridge that takes more of the
    string's loss lets it build more slowly: the first slip of a bow accelerated from rest
    comes later. Its level (mu_s F) is the same. This is why the diagnosis fits the share."""
    times = []
    for share in (0.2, 0.5, 0.8):
        run = simulate(
            cello_d(
                "gesture.force_n=1.0",
                "gesture.accel_m_s2=1.0",
                "gesture.duration_s=0.12",
                f"gesture.beta={BETA}",
                "string.q_first=30",
                "string.q_ref=208",
                "string.rigid_at_dc=true",
                f"string.bridge_loss_share={share}",
            )
        )
        times.append(slip_starts(run)[0] / run.sample_rate_hz)
    assert times[0] < times[1] < times[2]
    assert times[2] > 1.05 * times[0]


def test_the_default_ends_leak_a_static_deflection_as_documented():
    """Off (the default), each end's loss at f0 also drains a static deflection: the force
    falls behind the rigid string's, further as time goes on, and much further for a lossy
    string (the known limit that ``string.rigid_at_dc`` removes)."""
    half, end = _held_deflection_ratios(500, 120)
    lossy = _held_deflection_ratios(30, 208)[1]
    assert end < half < 0.95
    assert lossy < 0.2 * end


def test_doubling_sample_rate_changes_waveform_less_than_2_percent():
    runs = [
        simulate(
            cello_d(
                f"gesture.force_n={FORCE_INSIDE}",
                "gesture.duration_s=0.8",
                f"simulation.sample_rate_hz={fs}",
            )
        )
        for fs in (88200.0, 176400.0)  # the default, and twice it
    ]
    shapes = [period_average(r.bridge_force_n, r.sample_rate_hz, 1 / r.f0_hz) for r in runs]
    assert all(is_helmholtz(r) for r in runs)
    assert normalised_rms_difference(shapes[1], shapes[0]) < 0.02


@pytest.mark.parametrize("law", ["hyperbolic", "exponential", "tabulated", "thermal"])
def test_every_friction_law_gives_helmholtz_in_the_schelleng_region(law):
    extra = [f'friction.law="{law}"']
    if law == "tabulated":
        extra += [
            "friction.table_dv_m_s=[0.0, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0]",
            "friction.table_mu=[0.8, 0.68, 0.6, 0.5, 0.4, 0.35, 0.32]",
        ]
    found = any(
        is_helmholtz(simulate(cello_d(f"gesture.force_n={f}", "gesture.duration_s=1.0", *extra)))
        for f in (0.5, 0.8, 1.2, 1.8)
    )
    assert found


@pytest.mark.parametrize("heat_model", ["lumped", "diffusion"])
def test_thermal_law_shows_friction_velocity_hysteresis(heat_model):
    """During Helmholtz motion with the thermal law (either heat model, nominal settings),
    friction at the same sliding speed differs between the accelerating and decelerating halves
    of the slip (a loop, not a curve)."""
    run = simulate(
        cello_d(
            'friction.law="thermal"',
            f'friction.thermal.heat_model="{heat_model}"',
            "gesture.force_n=0.8",
            "gesture.duration_s=1.0",
        )
    )
    assert is_helmholtz(run)
    assert run.temperature_c is not None
    period = int(round(run.sample_rate_hz / run.f0_hz))
    sl = slice(-10 * period, None)
    mu = run.friction_force_n[sl] / run.force_n[sl]
    dv = np.abs(run.bow_speed_m_s[sl] - run.bow_velocity_m_s[sl])
    slipping = ~run.stuck[sl]
    accel = np.gradient(dv) > 0
    speeds = np.linspace(0.2, 0.6, 5) * dv[slipping].max()
    gaps = []
    for s in speeds:
        near = slipping & (np.abs(dv - s) < 0.05 * dv[slipping].max())
        up, down = mu[near & accel], mu[near & ~accel]
        if up.size and down.size:
            gaps.append(abs(up.mean() - down.mean()))
    assert gaps and max(gaps) > 0.02
    tail_t = run.temperature_c[-10 * period :]
    assert tail_t.max() - tail_t.min() > 5.0  # the contact heats and cools every cycle
