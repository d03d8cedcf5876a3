"""Bow gestures as per-sample arrays of bow speed (m/s) and normal force (N).

The string starts at rest and the bow starts moving at t = 0 (physics.md §5).
"""

from __future__ import annotations

import numpy as np

from playmap.config import GestureConfig


def bow_speed_m_s(gesture: GestureConfig, sample_rate_hz: float, n_samples: int) -> np.ndarray:
    """Bow speed per sample, m/s: step, constant acceleration from rest, or exponential approach.

    - ``step``: ``v_b`` from the first sample;
    - ``constant_accel``: ``min(a t, v_b)``;
    - ``exponential``: ``v_b (1 - exp(-t / t_v))``, with ``t_v`` given or ``v_b / a`` (so the
      initial acceleration is ``a``).
    """
    vb = gesture.bow_speed_m_s
    profile = gesture.resolved_speed_profile
    if profile == "step":
        return np.full(n_samples, vb)
    t = np.arange(n_samples) / sample_rate_hz
    if profile == "constant_accel":
        assert gesture.accel_m_s2 is not None
        return np.minimum(gesture.accel_m_s2 * t, vb)
    tv = gesture.speed_time_constant_s
    if tv is None:
        assert gesture.accel_m_s2 is not None
        tv = vb / gesture.accel_m_s2
    return vb * -np.expm1(-t / tv)


def bow_force_n(gesture: GestureConfig, sample_rate_hz: float, n_samples: int) -> np.ndarray:
    """Bow normal force per sample, N: constant, or ``F0 (1 - exp(-t / t_f))``."""
    if gesture.force_profile == "constant":
        return np.full(n_samples, gesture.force_n)
    t = np.arange(n_samples) / sample_rate_hz
    return gesture.force_n * -np.expm1(-t / gesture.force_time_constant_s)


def settle_time_s(gesture: GestureConfig) -> float:
    """Time after which the gesture is (practically) steady: ramps done, s."""
    t = 0.0
    profile = gesture.resolved_speed_profile
    if profile == "constant_accel":
        assert gesture.accel_m_s2 is not None
        t = gesture.bow_speed_m_s / gesture.accel_m_s2
    elif profile == "exponential":
        tv = gesture.speed_time_constant_s
        if tv is None:
            assert gesture.accel_m_s2 is not None
            tv = gesture.bow_speed_m_s / gesture.accel_m_s2
        t = 5.0 * tv
    if gesture.force_profile == "exponential":
        t = max(t, 5.0 * gesture.force_time_constant_s)
    return t
