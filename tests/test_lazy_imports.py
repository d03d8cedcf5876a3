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


def test_the_public_functions_stay_callable_whatever_was_imported_first():
    """``simulate``, ``sweep``, ``classify`` and ``diagnose`` share their names with playmap's
    submodules; once a submodule is imported, ``playmap.<name>`` is that module, and it must
    still call as the function (README: ``from playmap import simulate, ... classify_run``)."""
    code = (
        "import inspect, playmap\n"
        "from playmap import classify_run, load_config\n"  # imports playmap.classify
        "import playmap.simulate, playmap.sweep, playmap.diagnose.calibrate\n"
        "from playmap import classify, simulate, sweep, diagnose\n"
        "run = simulate(load_config(overrides=['gesture.duration_s=0.2', 'gesture.force_n=1.2']))\n"
        "c = classify(run.bridge_force_n, run.sample_rate_hz, run.f0_hz, beta=0.0899)\n"
        "print(c.regime.name, classify_run(run).regime.name)\n"
        "print(list(inspect.signature(playmap.classify).parameters)[:3])\n"
        "print(callable(sweep), callable(diagnose), 'diagnose' in dir(playmap))\n"
        # the module's own names stay reachable through the package attribute
        "print(playmap.simulate.RECORD_MODES['bridge'], playmap.sweep.evaluate_cell.__name__)\n"
        # a notebook's `playmap.sweep?` shows the module's docstring: it leads with the call's
        "print(all(m.__doc__.startswith(f'Calling this module calls ``{n}(')\n"
        "          and inspect.getdoc(getattr(m, n)) in m.__doc__ for m, n in (\n"
        "          (playmap.simulate, 'simulate'), (playmap.sweep, 'sweep'),\n"
        "          (playmap.classify, 'classify'), (playmap.diagnose, 'diagnose'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    lines = out.stdout.splitlines()
    assert lines[0] == "helmholtz helmholtz"
    assert lines[1] == "['bridge_force', 'sample_rate_hz', 'f0_hz']"
    assert lines[2] == "True True True"
    assert lines[3] == "2 evaluate_cell"
    assert lines[4] == "True"
