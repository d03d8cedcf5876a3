"""Early stopping on a shipped config: samples saved, and settled cells it changes.

Performance issue, target 2: early stopping must simulate >= 2x fewer samples than the fixed
duration on the shipped Guettler config and >= 1.5x fewer on the Schelleng config, changing no
cell's ``regime`` or ``pre_helmholtz_periods``. Every cell of the config's grid (``--num``
points per axis, default the config's own) is simulated for the full duration with early stop
off, for 1.5 times that (a cell is *settled* when both give the same label) and with early
stop on (the kernel's rule). Printed, one JSON line per rule:

- ``saving``: samples of the fixed duration over samples simulated;
- ``changed``: settled cells whose regime or pre-Helmholtz duration differs from the full
  run's (with the cell, the full label and the early one);
- ``samples_by_regime``: the share of all simulated samples each full-run regime takes.

``--explore`` also tries alternative stop rules offline, on the full runs' stick/slip state:
the kernel's online slip tracker (``kernels.msw._es_slip``) is replayed in Python, each
rule gives a stop sample, and the full run's bridge force cut there is classified, which is
what the kernel would have produced (a simulation is deterministic). The first line of the
exploration is the kernel's own rule replayed, a check of the replay against the kernel.
Rules: ``hold=N`` Helmholtz held for N periods (kernel: ``simulation.early_stop_periods``, 30);
``silence=N`` no slip for N periods after the gesture settled (kernel: 150); ``pattern=N``
any periodic pattern of m >= 2 slips per period held for N periods after the gesture settled
(the kernel has none);
``aperiodic=N`` slips in the last N periods after the gesture settled, at least one per two
periods, with no pattern run longer than 8 slips (the kernel has none); ``after=N`` with
``hold``: and not before N periods after the gesture settled (the kernel has none).

``--rules "hold=45,silence=250;hold=60"`` replays those rules (``;`` between rules, ``,``
between the settings of one) instead of the built-in list.

    python benchmarks/early_stop.py [schelleng|guettler] [--num 20] [--periods 30] [--explore]
        [--rules ...]
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {
    "schelleng": ROOT / "configs" / "schelleng-cello-d.toml",
    "guettler": ROOT / "configs" / "guettler-cello-d.toml",
}
#: Alternative rules tried by ``--explore`` (name: keyword arguments of :func:`stop_sample`).
RULES: dict[str, dict[str, Any]] = {
    "kernel (replayed)": {},
    "hold=20": {"hold": 20},
    "silence=100": {"silence": 100},
    "pattern=60": {"pattern": 60},
    "aperiodic=50": {"aperiodic": 50},
    "aperiodic=100": {"aperiodic": 100},
}


def label(run: Any, n: int | None = None) -> tuple[str, float | None]:
    """(regime, pre-Helmholtz periods) of ``run``, cut to its first ``n`` samples."""
    from playmap.classify.regimes import classify_run

    if n is not None:
        run = dataclasses.replace(run, n_samples=n)
    c = classify_run(run)
    pre = c.pre_helmholtz_periods
    return c.regime.name, None if math.isnan(pre) else round(pre, 9)


def replay_tracker(onsets: np.ndarray, period: float, tol: float) -> list[tuple[int, int, int]]:
    """The kernel's slip tracker per slip: ``(t, m, run)``. ``m``: the smallest m in 1..4 for
    which the slip m back was one period earlier (within ``tol``), else 0; ``run``: how many
    consecutive slips have fitted that same m."""
    out: list[tuple[int, int, int]] = []
    m_prev = run = 0
    for k, t in enumerate(onsets.tolist()):
        m_found = next(
            (m for m in range(1, 5) if k >= m and abs(t - onsets[k - m] - period) < tol * period),
            0,
        )
        run = run + 1 if m_found > 0 and m_found == m_prev else (1 if m_found > 0 else 0)
        m_prev = m_found
        out.append((t, m_found, run))
    return out


def stop_sample(
    slips: list[tuple[int, int, int]],
    n_total: int,
    period: float,
    settle: float,
    *,
    hold: int = 30,
    silence: int = 150,
    pattern: int | None = None,
    aperiodic: int | None = None,
    after: int | None = None,
) -> int:
    """Where a rule would stop a run (``n_total``: it runs to the end); see the module doc."""
    min_silence = settle + silence * period
    min_helmholtz = hold * period
    if after is not None:
        min_helmholtz = max(min_helmholtz, settle + after * period)
    last = 0.0
    for j, (t, m, run) in enumerate(slips):
        quiet_from = max(min_silence, last + silence * period)
        if quiet_from < t:
            return int(math.ceil(quiet_from))
        if m == 1 and run >= hold:
            # the kernel keeps the slip state between slips and stops at the first sample
            # past both the hold and its earliest time
            stop = max(t, math.ceil(min_helmholtz)) + 1
            if stop <= (slips[j + 1][0] if j + 1 < len(slips) else n_total):
                return stop
        if pattern is not None and m >= 2 and run >= pattern * m and t >= settle:
            return t + 1
        if aperiodic is not None and t >= settle + aperiodic * period:
            window = [s for s in slips[: j + 1] if s[0] > t - aperiodic * period]
            if len(window) >= aperiodic / 2 and max(s[2] for s in window) < 8:
                return t + 1
        last = t
    quiet_from = max(min_silence, last + silence * period)
    return min(n_total, int(math.ceil(quiet_from)))


def main(argv: list[str] | None = None) -> int:
    from playmap.config import load_sweep_config
    from playmap.grid import SweepGrid
    from playmap.physics.gesture import settle_time_s
    from playmap.physics.model import STOP_TOLERANCE
    from playmap.simulate import simulate

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", choices=sorted(CONFIGS), default="guettler")
    parser.add_argument("--num", type=int, default=None, help="points per axis")
    parser.add_argument("--explore", action="store_true", help="also replay other rules")
    parser.add_argument("--rules", default=None, help='e.g. "hold=45,silence=250;hold=60"')
    parser.add_argument(
        "--periods", type=int, default=None, help="the kernel's simulation.early_stop_periods"
    )
    args = parser.parse_args(argv)
    path = CONFIGS[args.config]
    text = path.read_text()
    sets = [
        f"grid.{a}.num={args.num}"
        for a in ("force", "beta", "accel")
        if args.num and f"[grid.{a}]" in text
    ]
    if args.periods is not None:
        sets.append(f"simulation.early_stop_periods={args.periods}")
    grid = SweepGrid.from_sweep_config(load_sweep_config(path, sets))
    rules: dict[str, dict[str, Any] | None] = {"kernel": None}
    if args.explore:
        rules.update(RULES)
        if args.periods is not None:
            rules["kernel (replayed)"] = {"hold": args.periods}
    for text_rule in filter(None, (args.rules or "").split(";")):
        settings = dict(item.split("=") for item in text_rule.split(","))
        rules[text_rule] = {k.strip(): int(v) for k, v in settings.items()}
    used: collections.Counter[str] = collections.Counter()
    changed: dict[str, list[Any]] = {name: [] for name in rules}
    by_regime: collections.Counter[str] = collections.Counter()
    total = settled = 0
    for cell in grid:
        cfg = cell.config
        full_cfg = cfg.replace_path("simulation.early_stop", False)
        full_run = simulate(full_cfg)
        n_total = full_run.n_samples
        total += n_total
        full = label(full_run)
        longer_cfg = full_cfg.replace_path("gesture.duration_s", 1.5 * cfg.gesture.duration_s)
        is_settled = label(simulate(longer_cfg)) == full
        settled += is_settled
        early_run = simulate(cfg.replace_path("simulation.early_stop", True))
        by_regime[full[0]] += early_run.n_samples
        values = [float(a.values[i]) for a, i in zip(grid.axes, cell.index, strict=True)]
        for name, rule in rules.items():
            if rule is None:
                n, early = early_run.n_samples, label(early_run)
            else:
                fs = full_run.sample_rate_hz
                period = fs / full_run.f0_hz
                stuck = np.asarray(full_run.stuck[:n_total], dtype=bool)
                onsets = np.flatnonzero(np.diff(stuck.view(np.int8)) == -1) + 1
                slips = replay_tracker(onsets, period, STOP_TOLERANCE)
                settle = settle_time_s(cfg.gesture) * fs
                n = stop_sample(slips, n_total, period, settle, **rule)
                early = full if n >= n_total else label(full_run, n)
            used[name] += n
            if is_settled and early != full:
                changed[name].append([values, full, early])
    for name in rules:
        print(
            json.dumps(
                {
                    "config": args.config,
                    "rule": name,
                    "cells": grid.size,
                    "settled": settled,
                    "saving": round(total / used[name], 3),
                    "changed": len(changed[name]),
                    "changed_cells": changed[name],
                    "samples_by_regime": {
                        k: round(v / sum(by_regime.values()), 3) for k, v in by_regime.items()
                    },
                }
            ),
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
