"""The bridge-force classifier on physics it was not tuned on: does its label carry over?

The classifier's thresholds were set on the project's default string (hyperbolic friction,
no extra effect; ``tests/test_classify_labelled.py``). Recordings made elsewhere come from
other physics. For each variation below, a seeded set of runs spread over the Schelleng and
Guettler planes (as in that test) is simulated with the variation, passed through a random
sensor chain (noise, roll-off, hum, gain, polarity, DC, pre-roll, resampling) and classified
from the bridge force alone. The truth is the stick/slip state of the same simulation, which
does not depend on how the bridge force looks. Printed, one JSON line per variation:

- ``agreement``: the share of runs whose bridge-force regime equals the truth's;
- ``pre_helmholtz_within_1``: where both say Helmholtz, the share whose pre-Helmholtz
  durations agree within one period;
- ``confusion``: ``"truth->bridge": count`` for the disagreements.

Variations: ``default``; the ``exponential`` friction curve; the ``thermal`` friction law;
``torsion``; ``bow_hair_compliance``; ``contact_growth``; ``thermal_scaling`` (thermal
softening of the hyperbolic curve); ``lossy`` (Q 250 / 60 at 2 kHz); ``violin_e`` (another
string: f0 659 Hz, its own impedance); ``all_effects`` (torsion, hair, thermal scaling,
contact growth, bending stiffness together).

    .venv/bin/python benchmarks/classify_elsewhere.py [--runs 120] [--only torsion,...]
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from typing import Any

import numpy as np

#: name -> ``--set`` overrides of the variation.
VARIATIONS: dict[str, list[str]] = {
    "default": [],
    "exponential": ["friction.law=exponential"],
    "thermal": ["friction.law=thermal"],
    "torsion": ["effects.torsion.enabled=true"],
    "bow_hair_compliance": ["effects.bow_hair_compliance.enabled=true"],
    "contact_growth": ["effects.contact_growth.enabled=true"],
    "thermal_scaling": ["effects.thermal.enabled=true"],
    "lossy": ["string.q_first=250", "string.q_ref=60"],
    "violin_e": ["string.preset=violin_e"],
    "all_effects": [
        "effects.torsion.enabled=true",
        "effects.bow_hair_compliance.enabled=true",
        "effects.thermal.enabled=true",
        "effects.contact_growth.enabled=true",
        "effects.bending_stiffness.enabled=true",
    ],
}
SEED = 2027


def gestures(rng: np.random.Generator, n: int) -> list[dict[str, float]]:
    """Half on the Schelleng plane (bow accelerating at 1 m/s^2), half on the Guettler plane."""
    out = []
    for k in range(n):
        if k % 2 == 0:
            force = 10 ** rng.uniform(np.log10(0.02), 1.0)
            beta = 10 ** rng.uniform(np.log10(0.03), np.log10(0.2))
            accel = 1.0
        else:
            force = 10 ** rng.uniform(np.log10(0.05), np.log10(4.0))
            beta = 0.0899
            accel = 10 ** rng.uniform(np.log10(0.3), 1.0)
        out.append({"force_n": float(force), "beta": float(beta), "accel_m_s2": float(accel)})
    return out


def evaluate(name: str, overrides: list[str], n_runs: int) -> dict[str, Any]:
    """Agreement of the bridge-force label with the stick/slip truth for one variation."""
    from playmap.classify import classify, classify_run
    from playmap.config import load_config
    from playmap.schema import Regime
    from playmap.sensor import apply_sensor
    from playmap.simulate import simulate
    from playmap.testing import random_sensor_chain

    rng = np.random.default_rng(SEED)
    conf: collections.Counter[str] = collections.Counter()
    agree = 0
    pre_both = pre_ok = 0
    for params in gestures(rng, n_runs):
        sets = [f"gesture.{k}={v}" for k, v in params.items()]
        sets += ["gesture.duration_s=0.5", "simulation.early_stop=false", *overrides]
        run = simulate(load_config(overrides=sets))
        x, fs = apply_sensor(run.bridge_force_n, run.sample_rate_hz, random_sensor_chain(rng), rng)
        g = run.config.gesture
        bridge = classify(
            x, fs, run.f0_hz, bow_speed_m_s=g.bow_speed_m_s, beta=g.beta, z0_kg_s=run.z0_kg_s
        )
        truth = classify_run(run, from_bridge_force=False)
        if bridge.regime is truth.regime:
            agree += 1
        else:
            conf[f"{truth.regime.name}->{bridge.regime.name}"] += 1
        if bridge.regime is truth.regime is Regime.helmholtz:
            pre_both += 1
            b, t = bridge.pre_helmholtz_periods, truth.pre_helmholtz_periods
            both_nan = np.isnan(b) and np.isnan(t)
            pre_ok += bool(both_nan or abs(b - t) <= 1.0)
    return {
        "variation": name,
        "runs": n_runs,
        "agreement": round(agree / n_runs, 3),
        "pre_helmholtz_within_1": round(pre_ok / pre_both, 3) if pre_both else None,
        "helmholtz_runs": pre_both,
        "confusion": dict(conf.most_common()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=120)
    parser.add_argument("--only", default=",".join(VARIATIONS))
    args = parser.parse_args(argv)
    names = [v for v in args.only.split(",") if v]
    unknown = sorted(set(names) - set(VARIATIONS))
    if unknown:
        print(f"--only: unknown {unknown}; choose from {list(VARIATIONS)}", file=sys.stderr)
        return 2
    for name in names:
        print(json.dumps(evaluate(name, VARIATIONS[name], args.runs)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
