"""``playmap diagnose`` on sessions from a different generator: does the verdict carry over?

The issue's acceptance asks that the diagnosis still names the dominant missing effect, and
cuts the combined error by at least half, on recordings made elsewhere. This benchmark is
the nearest stand-in the project can make for itself: sessions written by a generator whose
physics and measurement chain differ from the model's in every way the model does not fit:

- friction: the Smith-Woodhouse *exponential* curve (the model fits a hyperbolic one);
- discretisation: simulated at 176.4 kHz and resampled to 44.1 kHz (the model runs at 88.2);
- losses: Q 350 for the first partial and 90 at 2 kHz (the model assumes 500 and 120);
- sensor: 2nd-order roll-off at 4.5 kHz, 35 dB SNR, a negative DC offset, 2 % hum;
- effect parameters off the model's defaults (torsion: impedance ratio 5, speed ratio 4.5,
  Q 30; hair 2e4 N/m; contact growth 0.4; thermal cooling time 8 ms).

16 runs (4 forces x 4 accelerations, cello D, beta 0.0899, 0.1 m/s, 0.3 s) like the test
sessions; ``--runs 48`` uses the 6 x 8 grid of ``benchmarks/diagnose.py`` (still 0.3 s).
``--string violin_a`` bows a violin A string instead (beta 0.1, 0.2 m/s, smaller forces),
its physics at 264.6 kHz.
``--takes N`` records every gesture N times, each take's actual force 0.5 % (standard
deviation) off the manifest's, as a bowing machine's force control gives.
``--declare-losses`` writes the generator's string Q (``q_first``, ``q_ref``) into each
session's ``instrument.toml``, as a user who has measured them would (the diagnosis does not
fit the losses). ``--declare-sensor`` writes its sensor's roll-off there (``[sensor]``
``cutoff_hz = 4500``, ``order = 2``), as a user who knows the sensor would.
Prints one JSON line per session (verdict, errors before and after, the threshold, every
candidate's held-out error) and a last line with the summary. Slow: about two minutes per
session of 16 runs on 2 cores.

Each line also gives ``truth_error``: the session error of the generator's own model (its
friction curve, losses and hidden effect) simulated at the diagnosis's model rate, scored
by the same metric. Nothing in it is fitted, so it is the floor that the sensor, the noise
and a trajectory other than the generator's (its time step; sensitive dependence) leave, and
``truth_ratio = truth_error / error_before`` is the smallest ``error_ratio`` that any model
could reach on that session.

    .venv/bin/python benchmarks/diagnose_elsewhere.py [--effects none,torsion,...]
        [--seed 1] [--workers 2] [--runs 16|48] [--takes 1] [--model-rate-hz 88200]
        [--declare-losses] [--declare-sensor] [--string cello_d|violin_a] [--keep DIR]
        [--budget 1] [--folds 3]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: The generator's base physics (dotted config paths), unlike the model's.
GENERATOR: dict[str, Any] = {
    "simulation.sample_rate_hz": 176400.0,
    "friction.law": "exponential",
    "string.q_first": 350.0,
    "string.q_ref": 90.0,
}
#: The generator's sensor roll-off: -3 dB frequency, Hz, and Butterworth order.
SENSOR_CUTOFF_HZ = 4500.0
SENSOR_ORDER = 2
#: Each hidden effect, with parameters off the model's defaults.
EFFECTS: dict[str, dict[str, Any]] = {
    "none": {},
    "torsion": {
        "effects.torsion.enabled": True,
        "effects.torsion.impedance_ratio": 5.0,
        "effects.torsion.speed_ratio": 4.5,
        "effects.torsion.q": 30.0,
    },
    "thermal": {"effects.thermal.enabled": True, "effects.thermal.cooling_time_s": 8e-3},
    "contact_growth": {
        "effects.contact_growth.enabled": True,
        "effects.contact_growth.growth": 0.4,
    },
    "bow_hair_compliance": {
        "effects.bow_hair_compliance.enabled": True,
        "effects.bow_hair_compliance.stiffness_n_m": 2e4,
    },
}
FORCES_N = (0.3, 0.45, 0.7, 1.1)
ACCELS_M_S2 = (0.5, 1.0, 2.0, 4.0)
#: ``--runs 48``: the grid of ``benchmarks/diagnose.py`` (6 forces x 8 accelerations).
FORCES_48_N = (0.3, 0.4, 0.55, 0.7, 0.9, 1.1)
ACCELS_48_M_S2 = (0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0, 5.6)
DURATION_S = 0.3


@dataclass(frozen=True, kw_only=True)
class StringSetup:
    """``--string``: the instrument's string and how it is bowed and simulated."""

    overrides: dict[str, Any]  # on top of GENERATOR
    f0_hz: float
    z0_kg_s: float
    forces_n: tuple[float, ...]
    accels_m_s2: tuple[float, ...]
    forces_48_n: tuple[float, ...]
    accels_48_m_s2: tuple[float, ...] = ACCELS_48_M_S2
    beta: float
    bow_speed_m_s: float


STRINGS: dict[str, StringSetup] = {
    "cello_d": StringSetup(
        overrides={},
        f0_hz=146.8,
        z0_kg_s=0.55,
        forces_n=FORCES_N,
        accels_m_s2=ACCELS_M_S2,
        forces_48_n=FORCES_48_N,
        beta=0.0899,
        bow_speed_m_s=0.1,
    ),
    # a higher string, bowed faster with less force; its physics at 264.6 kHz, a rate that
    # no default model rate of 44.1 kHz recordings shares
    "violin_a": StringSetup(
        overrides={"string.preset": "violin_a", "simulation.sample_rate_hz": 264600.0},
        f0_hz=440.0,
        z0_kg_s=0.20,
        forces_n=(0.15, 0.25, 0.4, 0.6),
        accels_m_s2=(1.0, 2.0, 4.0, 8.0),
        forces_48_n=(0.15, 0.2, 0.25, 0.3, 0.4, 0.6),
        beta=0.1,
        bow_speed_m_s=0.2,
    ),
}
#: ``--takes``: relative spread of each take's actual force (a bowing machine's force control).
TAKE_FORCE_JITTER = 0.005


def generator_physics(effect: str, string: str) -> dict[str, Any]:
    """The generator's physics (dotted config paths): its base, the string's and the effect's."""
    return {**GENERATOR, **STRINGS[string].overrides, **EFFECTS[effect]}


def write_session(
    root: Path,
    effect: str,
    seed: int,
    runs: int = 16,
    takes: int = 1,
    declare_losses: bool = False,
    string: str = "cello_d",
    declare_sensor: bool = False,
) -> Path:
    """A session of the other generator with ``effect`` hidden in it: 16 gestures (4 forces x 4
    accelerations) or 48 (6 x 8) on ``string`` (:data:`STRINGS`), each recorded ``takes``
    times (the actual force of each take off the manifest's by :data:`TAKE_FORCE_JITTER`);
    with ``declare_losses`` its ``instrument.toml`` gives the generator's string Q, with
    ``declare_sensor`` its sensor's roll-off."""
    from playmap.sensor import SensorModel
    from playmap.testing import sim_config, write_simulated_session

    setup = STRINGS[string]
    truth = sim_config(generator_physics(effect, string))
    sensor = SensorModel(
        sample_rate_hz=44100.0,
        cutoff_hz=SENSOR_CUTOFF_HZ,
        snr_db=35.0,
        dc_offset=-0.02,
        hum_rms_ratio=0.02,
    )
    if runs == 48:
        forces, accels = setup.forces_48_n, setup.accels_48_m_s2
    else:
        forces, accels = setup.forces_n, setup.accels_m_s2
    gestures = [(f, a) for f in forces for a in accels for _take in range(takes)]
    folder = write_simulated_session(
        root,
        truth,
        gestures,
        sensor,
        seed=seed,
        beta=setup.beta,
        bow_speed_m_s=setup.bow_speed_m_s,
        duration_s=DURATION_S,
        force_jitter=TAKE_FORCE_JITTER if takes > 1 else 0.0,
        instrument={"string": {"f0_hz": setup.f0_hz, "z0_kg_s": setup.z0_kg_s}},
    )
    if declare_losses:
        toml = folder / "instrument.toml"
        q = f"q_first = {GENERATOR['string.q_first']}\nq_ref = {GENERATOR['string.q_ref']}"
        toml.write_text(toml.read_text().replace("[string]", f"[string]\n{q}", 1))
    if declare_sensor:
        toml = folder / "instrument.toml"
        table = f"\n[sensor]\ncutoff_hz = {SENSOR_CUTOFF_HZ}\norder = {SENSOR_ORDER}\n"
        toml.write_text(toml.read_text() + table)
    return folder


def truth_error(
    folder: Path,
    effect: str,
    sample_rate_hz: float,
    string: str = "cello_d",
    declared_sensor: bool = False,
) -> float:
    """The session error of the generator's own model at ``sample_rate_hz`` (no fitting),
    scored as the diagnosis scores (through the sensor where it is declared)."""
    from playmap.diagnose.calibrate import Evaluator, GestureSpec
    from playmap.diagnose.residual import FeatureConfig, ResidualConfig, extract_features
    from playmap.io.session import read_session
    from playmap.testing import sim_config

    session = read_session(folder)
    gestures, measured = [], []
    for r in session.runs:
        x, fs = r.load_signal()
        measured.append(extract_features(x, fs, session.f0_hz, r.beta, r.force_n, FeatureConfig()))
        accel = None if r.step_start else r.accel_m_s2
        gestures.append(GestureSpec(r.force_n, r.beta, r.bow_speed_m_s, accel, x.size / fs))
    truth = sim_config(
        {**generator_physics(effect, string), "simulation.sample_rate_hz": sample_rate_hz}
    )
    residual = (
        ResidualConfig(sensor_cutoff_hz=SENSOR_CUTOFF_HZ, sensor_order=SENSOR_ORDER)
        if declared_sensor
        else ResidualConfig()
    )
    ev = Evaluator(truth, gestures, measured, session.f0_hz, residual=residual)
    return float(ev.losses(("truth",), truth, range(len(gestures))).mean())


def diagnose_one(
    root: Path,
    effect: str,
    seed: int,
    workers: int,
    runs: int = 16,
    model_rate_hz: float | None = None,
    takes: int = 1,
    declare_losses: bool = False,
    string: str = "cello_d",
    declare_sensor: bool = False,
    budget: float = 1.0,
    folds: int = 3,
) -> dict[str, Any]:
    from playmap.diagnose import diagnose

    t0 = time.perf_counter()
    folder = write_session(
        root / effect, effect, seed, runs, takes, declare_losses, string, declare_sensor
    )
    diagnose(
        folder,
        root / effect / "out" / "report.json",
        workers=workers,
        progress=False,
        sample_rate_hz=model_rate_hz,
        budget=budget,
        folds=folds,
    )
    data = json.loads((root / effect / "out" / "report.json").read_text())
    before, after = data["error_before"], data["error_after"]
    rate = data["settings"]["model_sample_rate_hz"]
    floor = truth_error(folder, effect, rate, string, declare_sensor)
    between_takes = data["noise"]["takes_floor"]  # None for one take of each gesture
    takes_floor = excess_ratio = None
    if between_takes is not None:
        takes_floor = round(between_takes["error"], 4)
        if between_takes["excess_ratio"] is not None:
            excess_ratio = round(between_takes["excess_ratio"], 3)
    return {
        "hidden": effect,
        "string": string,
        "declared_sensor": declare_sensor,
        "model_rate_hz": data["settings"]["model_sample_rate_hz"],
        "budget": budget,
        "folds": folds,
        "runs": runs * takes,
        "takes": takes,
        "named": data["best_effect"],
        "indistinguishable": data["settings"]["indistinguishable_from_best"],
        "correct": data["best_effect"] == effect,
        "error_before": round(before, 4),
        "error_after": round(after, 4),
        "error_ratio": round(after / before, 3) if before > 0 else None,
        "threshold": round(data["noise"]["threshold"], 4),
        "runs_to_resolve": data["noise"].get("runs_to_resolve"),
        "truth_error": round(floor, 4),
        "takes_floor": takes_floor,
        "excess_ratio": excess_ratio,
        "truth_ratio": round(floor / before, 3) if before > 0 else None,
        "candidates": {c["effect"]: round(c["error_after"], 4) for c in data["candidates"]},
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--effects", default=",".join(EFFECTS))
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--runs", type=int, choices=(16, 48), default=16)
    parser.add_argument("--takes", type=int, default=1, help="takes of every gesture (>= 1)")
    parser.add_argument(
        "--model-rate-hz",
        type=float,
        default=None,
        help="the model's rate (default: the diagnosis's)",
    )
    parser.add_argument(
        "--declare-losses",
        action="store_true",
        help="give the generator's string Q in instrument.toml",
    )
    parser.add_argument(
        "--declare-sensor",
        action="store_true",
        help="give the generator's sensor roll-off in instrument.toml",
    )
    parser.add_argument(
        "--string",
        choices=tuple(STRINGS),
        default="cello_d",
        help="the instrument's string (violin_a: physics at 264.6 kHz, beta 0.1, 0.2 m/s)",
    )
    parser.add_argument("--keep", type=Path, default=None, help="keep the sessions here")
    parser.add_argument(
        "--budget", type=float, default=1.0, help="the diagnosis's optimiser budget (1 = default)"
    )
    parser.add_argument(
        "--folds", type=int, default=3, help="the diagnosis's cross-validation folds (3)"
    )
    args = parser.parse_args(argv)
    effects = [e for e in args.effects.split(",") if e]
    unknown = sorted(set(effects) - set(EFFECTS))
    if unknown:
        print(f"--effects: unknown {unknown}; choose from {list(EFFECTS)}", file=sys.stderr)
        return 2
    if args.takes < 1:
        print("--takes: must be 1 or more", file=sys.stderr)
        return 2
    root = args.keep or Path(tempfile.mkdtemp(prefix="playmap-elsewhere-"))
    results = []
    try:
        for effect in effects:
            res = diagnose_one(
                root,
                effect,
                args.seed,
                args.workers,
                args.runs,
                args.model_rate_hz,
                args.takes,
                args.declare_losses,
                args.string,
                args.declare_sensor,
                args.budget,
                args.folds,
            )
            results.append(res)
            print(json.dumps(res), flush=True)
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    halved = [r for r in results if r["hidden"] != "none" and r["correct"]]
    summary = {
        "named_correctly": sum(r["correct"] for r in results),
        "sessions": len(results),
        "error_halved": sum(
            1 for r in halved if r["error_ratio"] is not None and r["error_ratio"] <= 0.5
        ),
        "seed": args.seed,
        "runs": args.runs,
        "takes": args.takes,
        "declared_losses": args.declare_losses,
        "declared_sensor": args.declare_sensor,
        "string": args.string,
        "folds": args.folds,
    }
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
