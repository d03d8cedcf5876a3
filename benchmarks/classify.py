"""Cost of classifying one 0.5 s run at 44.1 kHz, on one core.

Prints one JSON line: median and best wall time per call, in ms, of the bridge-force path
(``classify``) and of the stick/slip path (``classify_stick_slip``), on a simulated cello D run
(Helmholtz, 0.8 N, beta 0.0899, step start). Budget (issue): 1 ms for the bridge-force path.

That run classified over and over flatters the code: the branch predictor learns the one
input (a selection on a fresh record mispredicts about every other comparison, on a repeated
one hardly ever). ``sweep_cells_ms_mean`` is therefore also given: ``--cells`` different runs
of the 200 x 200 Schelleng map of ``benchmarks/sweep.py`` (0.5 s, 44.1 kHz, bridge force
only, as a sweep simulates them), each classified once, mean per run: what a sweep pays.

    .venv/bin/python benchmarks/classify.py [--repeats N] [--cells N]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from playmap.classify import classify, classify_stick_slip  # noqa: E402
from playmap.config import load_config  # noqa: E402
from playmap.simulate import simulate  # noqa: E402


def _time_ms(fn: object, repeats: int) -> tuple[float, float]:
    for _ in range(5):
        fn()  # type: ignore[operator]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), 1e3 * float(np.min(times))


def _sweep_cells_ms(n_cells: int) -> float:
    """Mean ms to classify each of ``n_cells`` distinct cells of the 200 x 200 map once."""
    from sweep import CONFIG, grid_overrides  # benchmarks/sweep.py: the map it times

    from playmap.classify import classify_run
    from playmap.config import load_sweep_config
    from playmap.grid import SweepGrid

    grid = SweepGrid.from_sweep_config(load_sweep_config(CONFIG, grid_overrides(200, 200)))
    flats = np.random.default_rng(0).choice(grid.size, n_cells, replace=False)
    runs = [simulate(grid.cell(int(f)).config, record="bridge") for f in np.sort(flats)]
    classify_run(runs[0])  # compiled before timing
    t0 = time.perf_counter()
    for run in runs:
        classify_run(run)
    return 1e3 * (time.perf_counter() - t0) / len(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument("--cells", type=int, default=400)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    cfg = load_config(
        overrides=[
            "gesture.force_n=0.8",
            "gesture.beta=0.0899",
            "gesture.duration_s=0.5",
            "simulation.sample_rate_hz=44100",
            "simulation.early_stop=false",
        ]
    )
    run = simulate(cfg)
    g = run.config.gesture
    slip_speed = run.bow_speed_m_s - run.bow_velocity_m_s

    def bridge() -> object:
        return classify(
            run.bridge_force_n,
            run.sample_rate_hz,
            run.f0_hz,
            bow_speed_m_s=g.bow_speed_m_s,
            beta=g.beta,
            z0_kg_s=run.z0_kg_s,
        )

    def stuck() -> object:
        return classify_stick_slip(
            run.stuck, run.sample_rate_hz, run.f0_hz, slip_speed_m_s=slip_speed
        )

    bridge_med, bridge_min = _time_ms(bridge, args.repeats)
    stuck_med, stuck_min = _time_ms(stuck, args.repeats)
    sweep_ms = _sweep_cells_ms(args.cells)
    print(
        json.dumps(
            {
                "benchmark": "classify",
                "samples": int(run.n_samples),
                "sample_rate_hz": run.sample_rate_hz,
                "regime": bridge().regime.name,  # type: ignore[attr-defined]
                "bridge_force_ms_median": round(bridge_med, 4),
                "bridge_force_ms_min": round(bridge_min, 4),
                "stick_slip_ms_median": round(stuck_med, 4),
                "stick_slip_ms_min": round(stuck_min, 4),
                "sweep_cells_ms_mean": round(sweep_ms, 4),
                "sweep_cells": args.cells,
                "budget_ms": 1.0,
                "within_budget": bridge_med <= 1.0,
                "repeats": args.repeats,
                "python": platform.python_version(),
                "numpy": np.__version__,
            }
        )
    )


if __name__ == "__main__":
    main()
