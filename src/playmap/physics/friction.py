"""Friction laws at the bow: integer codes and parameter vectors for the kernel, plus numpy
evaluations of the same curves (for tests, plots and reports).

Curve laws give the friction coefficient as a function of the sliding speed ``|dv|`` (m/s);
the thermal law gives it as a function of the contact temperature (C). See
:class:`playmap.config.FrictionConfig` and :class:`playmap.config.ThermalParams`.
"""

from __future__ import annotations

import numpy as np

from playmap.config import FrictionConfig, ThermalParams

HYPERBOLIC, EXPONENTIAL, TABULATED, THERMAL = 0, 1, 2, 3
CODES = {
    "hyperbolic": HYPERBOLIC,
    "exponential": EXPONENTIAL,
    "tabulated": TABULATED,
    "thermal": THERMAL,
}

#: Points of the uniform table that a tabulated curve is resampled onto for the kernel.
TABLE_POINTS = 2048


def curve_params(friction: FrictionConfig) -> np.ndarray:
    """Parameter vector of a curve law for the kernel (float64).

    - hyperbolic: ``[mu_s, mu_d, v0]``
    - exponential: ``[a1, v1, a2, v2, c]``
    - tabulated: ``[dv_max, n, mu_0 .. mu_{n-1}]`` on a uniform grid over ``[0, dv_max]``
      (PCHIP keeps the user's curve monotone where the table is)
    - thermal: ``[]`` (see :func:`thermal_params`)
    """
    law = friction.law
    if law == "hyperbolic":
        return np.array([friction.mu_s, friction.mu_d, friction.v0_m_s])
    if law == "exponential":
        return np.array(
            [
                friction.exp_a1,
                friction.exp_v1_m_s,
                friction.exp_a2,
                friction.exp_v2_m_s,
                friction.exp_c,
            ]
        )
    if law == "tabulated":
        from scipy.interpolate import PchipInterpolator  # only tables need it (and it is slow)

        dv, mu = friction.table()
        grid = np.linspace(0.0, dv[-1], TABLE_POINTS)
        values = PchipInterpolator(np.asarray(dv), np.asarray(mu))(grid)
        return np.concatenate([[dv[-1], float(TABLE_POINTS)], values])
    return np.zeros(0)


def curve_mu(friction: FrictionConfig, dv_m_s: np.ndarray) -> np.ndarray:
    """Friction coefficient of a curve law at sliding speeds ``|dv|`` (numpy reference)."""
    s = np.abs(np.asarray(dv_m_s, dtype=float))
    if friction.law == "hyperbolic":
        return friction.mu_d + (friction.mu_s - friction.mu_d) * friction.v0_m_s / (
            friction.v0_m_s + s
        )
    if friction.law == "exponential":
        return (
            friction.exp_a1 * np.exp(-s / friction.exp_v1_m_s)
            + friction.exp_a2 * np.exp(-s / friction.exp_v2_m_s)
            + friction.exp_c
        )
    if friction.law == "tabulated":
        from scipy.interpolate import PchipInterpolator

        dv, mu = friction.table()
        return np.asarray(PchipInterpolator(np.asarray(dv), np.asarray(mu))(np.minimum(s, dv[-1])))
    raise ValueError("the thermal law has no steady curve; use thermal_mu")


def thermal_mu(params: ThermalParams, temperature_c: np.ndarray | float) -> np.ndarray:
    """Effective friction coefficient of the plastic thermal law at contact temperature (C)."""
    x = (np.asarray(temperature_c, dtype=float) - params.t_soften_c) / params.soften_width_k
    return np.asarray(params.mu_hot + (params.mu_cold - params.mu_hot) / (1.0 + np.exp(x)))


def thermal_params(params: ThermalParams) -> np.ndarray:
    """Kernel vector ``[mu_cold, mu_hot, t_soften_c, width_k, ambient_c]``."""
    return np.array(
        [params.mu_cold, params.mu_hot, params.t_soften_c, params.soften_width_k, params.ambient_c]
    )


def heat_modes(params: ThermalParams, sample_rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Exponential heat modes ``(decay per sample, gain per sample)`` of the contact temperature.

    Each mode obeys ``dtheta/dt = w q - theta / tau`` with the heating drive
    ``q = |f dv| / (heat_capacity_j_k_per_n F) = mu |dv| / heat_capacity_j_k_per_n`` (K/s per
    unit ``w``), discretised exactly for ``q`` constant over a sample. ``lumped`` is one mode
    with ``tau = cooling_time_s`` and ``w = 1``. ``diffusion`` approximates the half-space
    surface kernel ``~ t^-1/2`` by modes log-spaced in ``tau`` with ``w ~ tau^-1/2``, scaled to
    the lumped model's steady gain ``sum w tau = cooling_time_s``.
    """
    dt = 1.0 / sample_rate_hz
    if params.heat_model == "lumped":
        taus = np.array([params.cooling_time_s])
        weights = np.array([1.0])
    else:
        taus = np.geomspace(
            params.diffusion_min_time_s, params.cooling_time_s, params.diffusion_modes
        )
        weights = taus**-0.5
        weights *= params.cooling_time_s / np.sum(weights * taus)
    decay = np.exp(-dt / taus)
    gain = weights * taus * -np.expm1(-dt / taus) / params.heat_capacity_j_k_per_n
    return decay, gain


def steady_thermal_mu(params: ThermalParams, dv_m_s: float) -> float:
    """Steady-sliding coefficient of the thermal law at speed ``dv`` (fixed point of the heat
    balance ``T = T_amb + mu(T) |dv| cooling_time_s / heat_capacity``), for reports/tests."""
    gain = abs(dv_m_s) * params.cooling_time_s / params.heat_capacity_j_k_per_n
    lo, hi = params.ambient_c, params.ambient_c + gain * params.mu_cold
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid - params.ambient_c - gain * float(thermal_mu(params, mid)) > 0:
            hi = mid
        else:
            lo = mid
    return float(thermal_mu(params, 0.5 * (lo + hi)))


def static_mu(friction: FrictionConfig) -> float:
    """Sticking limit of the law at ambient conditions."""
    if friction.law == "thermal":
        return float(thermal_mu(friction.thermal, friction.thermal.ambient_c))
    return float(curve_mu(friction, np.array([0.0]))[0])
