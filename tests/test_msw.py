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


@pytest.mark.parametrize("rigid_at_dc", ["false", "true"])
def test_string_with_torsion_and_dispersion_is_passive_with_the_bow_lifted(rigid_at_dc):
    """Transverse and torsional pulses on the free string, stiffness on: the energy per
    period never grows (with the torsional lines' ends rigid at DC too)."""
    cfg = cello_d(
        "gesture.force_n=1e-12",
        "gesture.duration_s=0.5",
        "effects.torsion.enabled=true",
        f"effects.torsion.rigid_at_dc={rigid_at_dc}",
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


@pytest.mark.parametrize("rigid_at_dc", ["false", "true"])
@pytest.mark.parametrize("law", ["hyperbolic", "exponential"])
@pytest.mark.parametrize("early_stop", ["true", "false"])
def test_base_loop_is_the_full_loop_without_effects(law, early_stop, rigid_at_dc):
    """The base model runs a loop with the effect branches removed; it must give exactly what
    the general loop gives."""
    from playmap.kernels import msw

    cfg = cello_d(
        "gesture.force_n=1.0",
        "gesture.duration_s=1.0",
        f'friction.law="{law}"',
        f"simulation.early_stop={early_stop}",
        f"string.rigid_at_dc={rigid_at_dc}",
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
        ("effects.torsion.enabled=true", "string.rigid_at_dc=true"),
        ("effects.torsion.enabled=true", "effects.torsion.rigid_at_dc=true"),
        (
            "effects.torsion.enabled=true",
            "effects.torsion.rigid_at_dc=true",
            "effects.thermal.enabled=true",
        ),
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


def _exp_values(fn_name, xs):
    """``msw.<fn_name>`` (inline-only helpers) evaluated on ``xs`` inside a jitted loop."""
    from numba import njit

    from playmap.kernels import msw

    fn = getattr(msw, fn_name)

    @njit
    def evaluate(values):
        out = np.empty_like(values)
        for i in range(values.size):
            out[i] = fn(values[i])
        return out

    return evaluate(xs)


def test_exp_is_within_one_ulp_of_math_exp():
    """The loops' inline exp (the general loop's diffusion path) stays within 1 ulp of libm."""
    import math

    rng = np.random.default_rng(7)
    xs = np.concatenate(
        [rng.uniform(-700.0, 709.0, 200_000), rng.uniform(-40.0, 40.0, 200_000), [0.0, 1.0]]
    )
    got = _exp_values("_exp", xs)
    want = np.array([math.exp(x) for x in xs])
    assert np.all(np.abs(got - want) <= np.spacing(want))
    edges = _exp_values("_exp", np.array([-800.0, 709.77, 800.0]))
    assert edges[0] == math.exp(-700.0) and np.isinf(edges[1:]).all()


def test_scaled_exp_is_within_one_ulp():
    """``_exp2n(w) = 2^(w / 4096)``, the lumped thermal state's exp (the state is carried in
    units of ln 2 / 4096): within 1 ulp of the exact value (80-bit reference), plus the
    reference's own error; the table is correctly rounded."""
    from decimal import Decimal, localcontext

    from playmap.kernels import msw

    rng = np.random.default_rng(8)
    ws = np.concatenate(
        [
            rng.uniform(msw.EXPN_LOW, msw.EXPN_HIGH, 200_000),
            rng.uniform(-3e5, 3e5, 200_000),
            np.arange(-5000.0, 5000.0, 0.37),
        ]
    )
    got = _exp_values("_exp2n", ws).astype(np.longdouble)
    want = np.exp2(ws.astype(np.longdouble) / msw._EXP_N)
    ulps = np.abs(got - want) / np.spacing(want.astype(np.float64)).astype(np.longdouble)
    assert float(ulps.max()) <= 1.02
    edges = _exp_values("_exp2n", np.array([msw.EXPN_LOW - 1.0, msw.EXPN_HIGH, 0.0, 4096.0]))
    assert edges[0] == 2.0**-1009 and np.isinf(edges[1]) and edges[2] == 1.0 and edges[3] == 2.0
    table = msw._EXP_TABLE_BITS.view(np.float64)
    with localcontext() as ctx:
        ctx.prec = 40
        step = Decimal(2).ln() / msw._EXP_N
        for j in range(0, msw._EXP_N, 37):
            assert table[j] == float((step * j).exp())


@pytest.mark.parametrize(
    "extra",
    [
        ("simulation.early_stop=true",),
        ("simulation.early_stop=false",),
        ("effects.torsion.enabled=true",),
        ('friction.law="exponential"',),
    ],
)
def test_bridge_only_recording_changes_nothing_it_records(extra):
    """``record="bridge"`` (sweeps, diagnosis) skips the v, f and stick/slip stores of the
    base loop; the bridge force and samples simulated are exactly those of a full run."""
    cfg = cello_d("gesture.force_n=1.0", "gesture.duration_s=0.6", *extra)
    full, lean = simulate(cfg), simulate(cfg, record="bridge")
    assert lean.n_samples == full.n_samples > 0
    assert np.array_equal(lean.bridge_force_n, full.bridge_force_n)
    assert lean.bow_velocity_m_s.size == lean.friction_force_n.size == lean.stuck.size == 0
    with pytest.raises(ValueError, match="record must be one of"):
        simulate(cfg, record="everything")


@pytest.mark.parametrize("record", ["all", "bridge"])
@pytest.mark.parametrize("early_stop", ["true", "false"])
def test_a_non_finite_state_is_reported_whatever_is_recorded(record, early_stop):
    """A NaN in a travelling wave must come back as STATUS_NONFINITE, also when v and f
    (where the specialised loops look for it) are not stored."""
    from playmap.kernels import msw
    from playmap.simulate import with_record

    cfg = cello_d("gesture.force_n=1.0", "gesture.duration_s=0.3")
    inputs = prepare(cfg.replace_path("simulation.early_stop", early_stop == "true"))
    inputs = with_record(inputs, record)
    clean_args, _ = kernel_arguments(inputs)
    assert msw.run_msw(*clean_args) > 0
    wave = np.zeros(64)
    wave[-5] = np.nan  # reaches the bow a few samples in
    args, _ = kernel_arguments(inputs, initial_nut_wave_m_s=wave)
    assert msw.run_msw(*args) == msw.STATUS_NONFINITE
