"""Kernel unit tests: determinism, passivity with the effects' filters, the thermal law's
steady sliding."""

from __future__ import annotations

import numpy as np
import pytest

from physics_helpers import cello_d
from playmap.physics.friction import steady_thermal_mu
from playmap.physics.model import prepare
from playmap.simulate import kernel_arguments, run_kernel, simulate

ALL_EFFECTS = (
    "effects.torsion.enabled=true",
    "effects.thermal.enabled=true",
    "effects.contact_growth.enabled=true",
    "effects.bow_hair_compliance.enabled=true",
    "effects.bending_stiffness.enabled=true",
)


def test_kernel_is_deterministic_with_every_effect():
    cfg = cello_d("gesture.force_n=1.0", "gesture.duration_s=0.2", *ALL_EFFECTS)
    a, b = simulate(cfg), simulate(cfg)
    for name in (
        "bridge_force_n",
        "bow_velocity_m_s",
        "friction_force_n",
        "temperature_c",
        "hair_deflection_m",
    ):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_string_with_torsion_and_dispersion_is_passive_with_the_bow_lifted():
    """Transverse and torsional pulses on the free string, stiffness on: the energy per
    period never grows."""
    cfg = cello_d(
        "gesture.force_n=1e-12",
        "gesture.duration_s=0.5",
        "effects.torsion.enabled=true",
        "effects.bending_stiffness.enabled=true",
        "effects.bending_stiffness.inharmonicity=3e-4",
    )
    inputs = prepare(cfg)
    inputs = inputs._replace(bow_force_n=np.zeros_like(inputs.bow_force_n))
    pulse = np.exp(-0.5 * ((np.arange(60) - 30) / 4.0) ** 2)
    n, out = run_kernel(inputs, initial_nut_wave_m_s=pulse, initial_torsional_nut_wave_m_s=pulse)
    period = inputs.sample_rate_hz / inputs.f0_hz
    energy = np.array(
        [
            np.sum(out["bridge"][int(i * period) : int((i + 1) * period)] ** 2)
            for i in range(1, int(n // period))
        ]
    )
    assert np.all(np.diff(energy) <= 1e-9 * energy[0])


@pytest.mark.parametrize("heat_model", ["lumped", "diffusion"])
@pytest.mark.parametrize(("bow_speed", "force"), [(1.0, 0.02), (0.2, 0.005)])
def test_thermal_law_steady_sliding_follows_its_steady_curve(heat_model, bow_speed, force):
    """A light, fast bow slides continuously; the kernel's friction coefficient settles on the
    fixed point of the heat balance (physics.friction.steady_thermal_mu)."""
    run = simulate(
        cello_d(
            'friction.law="thermal"',
            f'friction.thermal.heat_model="{heat_model}"',
            f"gesture.force_n={force}",
            f"gesture.bow_speed_m_s={bow_speed}",
            "gesture.duration_s=0.5",
        )
    )
    tail = slice(-4000, None)
    assert not run.stuck[tail].any()
    mu = run.friction_force_n[tail] / force
    dv = run.bow_speed_m_s[tail] - run.bow_velocity_m_s[tail]
    expected = steady_thermal_mu(run.config.friction.thermal, float(dv.mean()))
    assert mu.mean() == pytest.approx(expected, rel=1e-4)


def _call(fn, inputs):
    """Run a kernel loop ``fn`` on freshly allocated arguments (those ``simulate`` passes)."""
    args, out = kernel_arguments(inputs)
    return fn(*args), list(out.values())


@pytest.mark.parametrize("law", ["hyperbolic", "exponential"])
@pytest.mark.parametrize("early_stop", ["true", "false"])
def test_base_loop_is_the_full_loop_without_effects(law, early_stop):
    """The base model runs a loop with the effect branches removed; it must give exactly what
    the general loop gives."""
    from playmap.kernels import msw

    cfg = cello_d(
        "gesture.force_n=1.0",
        "gesture.duration_s=1.0",
        f'friction.law="{law}"',
        f"simulation.early_stop={early_stop}",
    )
    inputs = prepare(cfg)
    n_full, full = _call(msw._run_full, inputs)
    n_base, base = _call(msw.run_msw, inputs)
    assert n_full == n_base > 0
    for a, b in zip(full, base, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize(
    "extra",
    [
        ("effects.torsion.enabled=true",),
        ("effects.thermal.enabled=true",),
        ('friction.law="thermal"', 'friction.thermal.heat_model="diffusion"'),
        ("effects.torsion.enabled=true", 'friction.law="thermal"'),
    ],
)
def test_torsion_thermal_loop_is_the_full_loop(extra):
    """Torsion and thermal friction run a loop without the hair/growth/dispersion branches;
    it must give exactly what the general loop gives."""
    from playmap.kernels import msw

    inputs = prepare(cello_d("gesture.force_n=1.0", "gesture.duration_s=0.5", *extra))
    results = [_call(fn, inputs) for fn in (msw._run_full, msw.run_msw)]
    (n_full, full), (n_tt, tt) = results
    assert n_full == n_tt > 0
    for a, b in zip(full, tt, strict=True):
        assert np.array_equal(a, b)
