"""Importing playmap and its CLI must stay cheap: no numba, dask, zarr or matplotlib."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("numba", "dask", "distributed", "zarr", "matplotlib")


@pytest.mark.parametrize("module", ["playmap", "playmap.cli"])
def test_import_loads_nothing_heavy(module):
    code = f"import sys, {module}; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_a_worker_cell_needs_no_scipy_optimize():
    """A sweep cell (simulate and classify the base model) leaves ``scipy.optimize`` and
    ``scipy.interpolate`` unimported: each costs a local worker about a quarter of a second of
    its start, and the loss filters have a closed form."""
    code = (
        "import sys\n"
        "from playmap.warmup import warm\n"
        "warm()\n"
        "print(','.join(m for m in ('scipy.optimize', 'scipy.interpolate') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
