"""Early stopping ends a run once its classification is settled, and changes no settled cell.

A cell is *settled* when its classification is the same whether the gesture is simulated for
the config's duration D or for 1.5 D: bowed strings near a regime boundary can switch after
hundreds of periods, and such a cell's label at D is itself an accident of D. Early stopping
must leave every settled cell's regime and pre-Helmholtz duration exactly as the full run has
them; the unsettled cells are counted, not compared.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from playmap.classify.regimes import classify_run
from playmap.config import load_sweep_config
from playmap.simulate import simulate

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _label_of(run):
    c = classify_run(run)
    pre = c.pre_helmholtz_periods
    return c.regime, (None if math.isnan(pre) else round(pre, 9))


def _label(cfg):
    return _label_of(simulate(cfg))


def _cells(name: str, num: int):
    sweep = load_sweep_config(
        CONFIGS / name,
        [
            f"grid.{a}.num={num}"
            for a in ("force", "beta", "accel")
            if f"[grid.{a}]" in (CONFIGS / name).read_text()
        ],
    )
    for values in itertools.product(*[a.values for a in sweep.axes]):
        cfg = sweep.sim
        for axis, v in zip(sweep.axes, values, strict=True):
            cfg = cfg.replace_path(axis.path, v)
        yield values, cfg


#: ``simulation.early_stop_periods`` checked: the default, and the shortest hold that saves the
#: performance issue's 1.5x (Schelleng) and 2x (Guettler) on the shipped maps in full.
HOLDS = (30, 15)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["schelleng-cello-d.toml", "guettler-cello-d.toml"])
def test_early_stop_changes_no_settled_cell(name):
    settled = 0
    cells = 0
    changed = dict.fromkeys(HOLDS, 0)
    samples_full = 0
    samples_early = dict.fromkeys(HOLDS, 0)
    for values, cfg in _cells(name, 7):
        cells += 1
        full_cfg = cfg.replace_path("simulation.early_stop", False)
        full = _label(full_cfg)
        longer = _label(full_cfg.replace_path("gesture.duration_s", 1.5 * cfg.gesture.duration_s))
        samples_full += round(cfg.gesture.duration_s * cfg.simulation.sample_rate_hz)
        is_settled = full == longer
        settled += is_settled
        early_cfg = cfg.replace_path("simulation.early_stop", True)
        for hold in HOLDS:
            early_run = simulate(early_cfg.replace_path("simulation.early_stop_periods", hold))
            samples_early[hold] += early_run.n_samples
            early = _label_of(early_run)
            if is_settled and early != full:
                changed[hold] += 1
                print("changed", hold, values, full, early)
    saved = {hold: samples_full / samples_early[hold] for hold in HOLDS}
    print(f"{name}: {settled}/{cells} settled, changed {changed}, samples saved {saved}")
    assert settled >= 0.7 * cells
    assert changed == dict.fromkeys(HOLDS, 0)
    assert saved[30] > 1.2
    assert saved[15] > saved[30]  # a shorter hold stops more runs sooner


def test_an_early_stopped_run_does_not_keep_its_full_length_buffers():
    cfg = load_sweep_config(CONFIGS / "schelleng-cello-d.toml").sim.replace_path(
        "gesture.duration_s", 1.0
    )
    run = simulate(cfg)
    full_n = round(cfg.gesture.duration_s * cfg.simulation.sample_rate_hz)
    assert run.n_samples < full_n  # the default gesture holds Helmholtz and stops early
    for name in ("bridge_force_n", "bow_velocity_m_s", "friction_force_n", "force_n"):
        wave = getattr(run, name)
        assert wave.size == run.n_samples and wave.base is None, name  # owns exactly its samples
    kept = simulate(cfg, copy=False)  # what a sweep asks for: views, no copying
    assert kept.bridge_force_n.base is not None
    assert (kept.bridge_force_n == run.bridge_force_n).all()
