"""Waveform classification: regime, pre-Helmholtz duration and scores of one run.

Two paths, one answer: :func:`classify` judges the bridge force alone (as for a measured
run); :func:`classify_stick_slip` judges a simulation's stick/slip state (ground truth).
Both reduce the run to slip times and judge those by the same rules (:mod:`.regimes`).
"""

from __future__ import annotations

from playmap.classify.regimes import (
    Classification,
    ClassifierConfig,
    classify,
    classify_run,
    classify_slip_times,
    classify_stick_slip,
)
from playmap.classify.slips import detect_drops, slips_from_stuck

__all__ = [
    "Classification",
    "ClassifierConfig",
    "classify",
    "classify_run",
    "classify_slip_times",
    "classify_stick_slip",
    "detect_drops",
    "slips_from_stuck",
]


# ``playmap.classify`` may be this module or the function (see :mod:`playmap._callable`)
from playmap._callable import make_callable

make_callable(__name__, "classify")
