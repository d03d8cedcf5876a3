"""The loop's reflection filters realise the losses they were designed for."""

from __future__ import annotations

import math

import numpy as np
import pytest

from playmap.errors import InputError
from playmap.physics.string import design_loss_filter, reflection_response

CASES = [
    (0.0063, 0.026, 146.8, 2000.0, 44100.0),  # cello D: Q 500 at f0, 120 at 2 kHz
    (0.0063, 0.026, 146.8, 2000.0, 88200.0),
    (0.02, 0.05, 440.0, 4000.0, 48000.0),
    (1.0, 1.3, 40.0, 60.0, 192000.0),  # a pole within 0.1 % of 1: ill-conditioned
    (0.05, 0.5, 1000.0, 9000.0, 22050.0),
    (0.048, 0.15, 146.8, 2000.0, 88200.0),  # a lossy string: Q 33 at f0, 208 at 2 kHz
]


def _loss_np(filt, f_hz: float, fs_hz: float) -> float:
    """-ln|H| of the reflection filter at ``f_hz``."""
    return -math.log(abs(complex(reflection_response(filt, 2.0 * math.pi * f_hz / fs_hz))))


@pytest.mark.parametrize("rigid_at_dc", [False, True])
@pytest.mark.parametrize(("loss_f0", "loss_ref", "f0_hz", "f_ref_hz", "fs_hz"), CASES)
def test_loss_is_exact_at_f0_and_reference(loss_f0, loss_ref, f0_hz, f_ref_hz, fs_hz, rigid_at_dc):
    f = design_loss_filter(loss_f0, loss_ref, f0_hz, f_ref_hz, fs_hz, "string.q_ref", rigid_at_dc)
    assert 0.0 < f.a1 < 1.0
    assert _loss_np(f, f0_hz, fs_hz) == pytest.approx(loss_f0, rel=1e-9, abs=1e-13)
    assert _loss_np(f, f_ref_hz, fs_hz) == pytest.approx(loss_ref, rel=1e-9, abs=1e-13)
    # passive at every frequency, and a low-pass: |H| is largest at DC and never rises
    freqs = np.linspace(0.0, 0.5 * fs_hz, 4097)
    gain = np.abs(reflection_response(f, 2.0 * np.pi * freqs / fs_hz))
    assert gain.max() <= 1.0 + 1e-12
    assert np.all(np.diff(gain) <= 1e-15)
    if rigid_at_dc and loss_f0 < 0.5:  # a static deflection is reflected whole
        assert f.restore_pole > 0.0
        assert gain[0] == pytest.approx(1.0, abs=1e-9)
    else:  # the plain one-pole leaks at DC (the torsional lines, and ends of a Q of a few)
        assert f.restore_pole == 0.0 and f.gain == 1.0
        assert gain[0] == pytest.approx(f.b0 / (1.0 - f.a1)) and gain[0] < 1.0 - 1e-3


def test_equal_losses_need_no_pole():
    f = design_loss_filter(0.01, 0.01, 146.8, 2000.0, 44100.0, "string.q_ref")
    assert f.a1 == 0.0
    assert f.b0 == pytest.approx(math.exp(-0.01))
    rigid = design_loss_filter(0.01, 0.01, 146.8, 2000.0, 44100.0, "string.q_ref", True)
    assert rigid.a1 == 0.0 and _loss_np(rigid, 146.8, 44100.0) == pytest.approx(0.01, rel=1e-9)


def test_unrealisable_loss_names_the_key():
    # a one-pole low-pass cannot lose 3 nepers more at 20 kHz than at 19 kHz
    for rigid_at_dc in (False, True):
        with pytest.raises(InputError, match=r"string\.q_ref"):
            design_loss_filter(0.01, 3.0, 19000.0, 20000.0, 44100.0, "string.q_ref", rigid_at_dc)


def _partials(inharmonicity: float, period: float, f0_hz: float, fs_hz: float):
    """Angular frequencies (rad/sample) of a stiff string's partials below 0.4 fs (up to 20)
    and the loop delays (samples) they need."""
    n = np.arange(1, 21, dtype=float)
    fn = n * f0_hz * np.sqrt(1.0 + inharmonicity * n**2)
    n, fn = n[fn < 0.4 * fs_hz], fn[fn < 0.4 * fs_hz]
    return 2.0 * math.pi * fn / fs_hz, period / np.sqrt(1.0 + inharmonicity * n**2)


def _brute_force_fit(omega: np.ndarray, target: np.ndarray, period: float, sections: int):
    """Least squares over a fine grid of the coefficient (the delay constant at its best for
    each): the smallest sum of squares, its worst relative delay error and its coefficient."""
    from playmap.physics.string import allpass_phase_delays

    a = np.linspace(-0.95, 0.0, 40001)
    e = period - target + sections * allpass_phase_delays(a, omega)
    e = e - e.mean(axis=1, keepdims=True)
    ss = np.sum(e**2, axis=1)
    i = int(np.argmin(ss))
    return float(ss[i]), float(np.max(np.abs(e[i]) / target)), float(a[i])


@pytest.mark.parametrize(
    ("inharmonicity", "f0_hz", "fs_hz"),
    [(6e-5, 146.8, 44100.0), (1e-5, 440.0, 88200.0), (3e-4, 146.8, 88200.0)],
)
def test_dispersion_design_is_the_least_squares_fit_with_fewest_sections(
    inharmonicity, f0_hz, fs_hz
):
    from playmap.physics.string import DISPERSION_TOLERANCE, allpass_phase_delay, design_dispersion

    period = fs_hz / f0_hz
    omega, target = _partials(inharmonicity, period, f0_hz, fs_hz)
    d = design_dispersion(inharmonicity, period, f0_hz, fs_hz)
    ss, _, a = _brute_force_fit(omega, target, period, d.sections)
    e = period - d.delay_correction + d.sections * allpass_phase_delay(d.a, omega) - target
    assert np.sum(e**2) <= ss * (1 + 1e-6)  # no worse than the brute-force optimum
    assert d.a == pytest.approx(a, abs=1e-4)
    if d.sections < 32:
        assert np.max(np.abs(e) / target) < DISPERSION_TOLERANCE
    if d.sections > 1:  # one section fewer cannot reach the tolerance
        fewer = _brute_force_fit(omega, target, period, d.sections - 1)[1]
        assert fewer > DISPERSION_TOLERANCE
    assert design_dispersion(0.0, period, f0_hz, fs_hz).sections == 0
