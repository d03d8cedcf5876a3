"""Recordings from a simulator that is not playmap's (``tests/data/elsewhere/README.md``)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from playmap.classify import classify
from playmap.io.session import read_session

SESSION = Path(__file__).resolve().parent / "data" / "elsewhere"


def _rows() -> dict[str, dict[str, str]]:
    with open(SESSION / "runs.csv", newline="", encoding="utf-8") as f:
        return {row["run_id"]: row for row in csv.DictReader(f)}


def _truth() -> dict[str, str]:
    return {run_id: row["truth"] for run_id, row in _rows().items()}


def _accepted(run_id: str) -> set[str]:
    """The generator's label, and where the README says the motion reads either way, the other
    reading (``truth_also``)."""
    row = _rows()[run_id]
    return {row["truth"], *filter(None, [row["truth_also"]])}


@pytest.mark.parametrize("run_id", sorted(_truth()))
def test_recordings_made_elsewhere_get_their_generators_label(run_id: str) -> None:
    session = read_session(SESSION)  # the unknown `truth` column is kept as metadata
    run = session.run(run_id)
    x, fs = run.load_signal()
    c = classify(
        x,
        fs,
        session.f0_hz,
        beta=run.beta,
        bow_speed_m_s=run.bow_speed_m_s,
        z0_kg_s=session.z0_kg_s,
    )
    assert c.regime.name in _accepted(run_id)
    assert abs(c.f0_estimated_hz / session.f0_hz - 1.0) < 0.01  # periodic at f0, not below
    periods = _rows()[run_id]["truth_pre_helmholtz_periods"]
    if periods:  # Guettler's measure, within a period of the generator's own count
        assert abs(c.pre_helmholtz_periods - float(periods)) < 1.0
