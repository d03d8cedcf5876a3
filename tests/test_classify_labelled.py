"""Two paths, one answer: bridge force (through a sensor) vs the stick/slip truth.

A seeded labelled set of simulated runs spread over the Schelleng plane (force x beta, bow
accelerating at 1 m/s^2) and the Guettler plane (force x acceleration at beta = 0.0899), cello D,
0.5 s at 44.1 kHz. Each run's bridge force goes through a random sensor chain (noise 30-60 dB,
roll-off 5-20 kHz, hum, gain x0.1-x10, random polarity, DC, pre-roll, resampling to 22.05-96
kHz) and is classified from that alone; the truth is the stick/slip state. The test prints the
confusion matrix (copy it to docs/design/classifier.md when it changes).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np
import pytest

from playmap.classify import Classification, classify, classify_run
from playmap.config import load_config
from playmap.schema import Regime
from playmap.sensor import apply_sensor
from playmap.simulate import simulate
from playmap.testing import random_sensor_chain

SEED = 2026
N_SCHELLENG = 300
N_GUETTLER = 300
REGIMES = [r for r in Regime if r is not Regime.failed]


@dataclass(frozen=True)
class Labelled:
    params: dict[str, float]
    truth: Classification
    bridge: Classification


def _gestures(rng: np.random.Generator) -> list[dict[str, float]]:
    out = []
    for _ in range(N_SCHELLENG):
        out.append(
            {
                "force_n": float(10 ** rng.uniform(np.log10(0.02), 1.0)),
                "beta": float(10 ** rng.uniform(np.log10(0.03), np.log10(0.2))),
                "accel_m_s2": 1.0,
            }
        )
    for _ in range(N_GUETTLER):
        out.append(
            {
                "force_n": float(10 ** rng.uniform(np.log10(0.05), np.log10(4.0))),
                "beta": 0.0899,
                "accel_m_s2": float(10 ** rng.uniform(np.log10(0.3), 1.0)),
            }
        )
    return out


@pytest.fixture(scope="session")
def labelled_set() -> list[Labelled]:
    rng = np.random.default_rng(SEED)
    out = []
    for params in _gestures(rng):
        overrides = [f"gesture.{k}={v}" for k, v in params.items()]
        overrides += ["gesture.duration_s=0.5", "simulation.early_stop=false"]
        run = simulate(load_config(overrides=overrides))
        x, fs = apply_sensor(run.bridge_force_n, run.sample_rate_hz, random_sensor_chain(rng), rng)
        g = run.config.gesture
        bridge = classify(
            x, fs, run.f0_hz, bow_speed_m_s=g.bow_speed_m_s, beta=g.beta, z0_kg_s=run.z0_kg_s
        )
        out.append(Labelled(params, classify_run(run, from_bridge_force=False), bridge))
    return out


def confusion(items: list[Labelled]) -> collections.Counter[tuple[Regime, Regime]]:
    return collections.Counter((i.truth.regime, i.bridge.regime) for i in items)


def format_confusion(conf: collections.Counter[tuple[Regime, Regime]]) -> str:
    head = "| truth \\ bridge | " + " | ".join(r.name for r in REGIMES) + " |"
    rule = "|---" * (len(REGIMES) + 1) + "|"
    rows = [
        f"| {a.name} | " + " | ".join(str(conf[(a, b)]) for b in REGIMES) + " |" for a in REGIMES
    ]
    return "\n".join([head, rule, *rows])


@pytest.mark.slow
def test_set_covers_every_regime(labelled_set: list[Labelled]) -> None:
    assert len(labelled_set) >= 300
    present = {i.truth.regime for i in labelled_set}
    assert present == set(REGIMES)


@pytest.mark.slow
def test_bridge_force_regime_agrees_with_stick_slip_truth(labelled_set: list[Labelled]) -> None:
    conf = confusion(labelled_set)
    agree = sum(v for (a, b), v in conf.items() if a is b) / len(labelled_set)
    print(f"\nconfusion matrix ({len(labelled_set)} runs), agreement {agree:.3f}")
    print(format_confusion(conf))
    assert agree >= 0.95


def _pre_helmholtz_agreement(items: list[Labelled]) -> tuple[float, int]:
    both = [i for i in items if i.truth.regime is i.bridge.regime is Regime.helmholtz]
    b = np.array([i.bridge.pre_helmholtz_periods for i in both])
    t = np.array([i.truth.pre_helmholtz_periods for i in both])
    diff = np.where(np.isnan(b) & np.isnan(t), 0.0, b - t)  # both "never established": agree
    within = np.abs(diff) <= 1.0  # NaN on one side only counts as a miss
    print(
        f"\npre-Helmholtz within 1 period: {int(within.sum())}/{len(both)} = "
        f"{within.mean():.3f}; within 2: {(np.abs(diff) <= 2).mean():.3f}; "
        f"within 3: {(np.abs(diff) <= 3).mean():.3f}"
    )
    return float(within.mean()), len(both)


@pytest.mark.slow
def test_pre_helmholtz_duration_mostly_within_a_few_periods(labelled_set: list[Labelled]) -> None:
    both = [i for i in labelled_set if i.truth.regime is i.bridge.regime is Regime.helmholtz]
    b = np.array([i.bridge.pre_helmholtz_periods for i in both])
    t = np.array([i.truth.pre_helmholtz_periods for i in both])
    diff = np.where(np.isnan(b) & np.isnan(t), 0.0, b - t)
    # both paths date the establishment of Helmholtz motion to within three periods on 90%
    assert len(both) >= 50
    assert (np.abs(diff) <= 3.0).mean() >= 0.9


@pytest.mark.slow
def test_pre_helmholtz_duration_within_one_period(labelled_set: list[Labelled]) -> None:
    fraction, n = _pre_helmholtz_agreement(labelled_set)
    assert n >= 50
    assert fraction >= 0.9
