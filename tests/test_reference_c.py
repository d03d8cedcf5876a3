"""The C reference loop (benchmarks/reference_c) computes what playmap's base kernel computes.

``benchmarks/kernel.py`` times the numba kernel against ``msw_ref.c``; the comparison means
something only while both run the same model on the same prepared inputs. Skipped where there
is no C compiler.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from playmap.config import load_config
from playmap.physics.model import prepare
from playmap.simulate import run_kernel

REFERENCE = Path(__file__).resolve().parents[1] / "benchmarks" / "reference_c" / "msw_ref.py"

BASE = [
    "simulation.sample_rate_hz=44100",
    "gesture.duration_s=0.2",
    "gesture.bow_speed_m_s=0.1",
]
#: (force N, beta, early stop): corners and middle of the benchmark's workload.
CELLS = [
    (0.02, 0.03, False),
    (0.3, 0.08, False),
    (1.0, 0.12, True),
    (5.0, 0.25, False),
    (2.0, 0.05, True),
]


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("msw_ref", REFERENCE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("msw_ref", module)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def ref(tmp_path_factory: pytest.TempPathFactory) -> tuple[ModuleType, object]:
    module = _load()
    if module.compiler() is None:
        pytest.skip("no C compiler (gcc/cc) on this machine")
    library = module.build(tmp_path_factory.mktemp("msw_ref"))
    return module, module.RefKernel(library)


def _inputs(force: float, beta: float, early_stop: bool, extra: tuple[str, ...] = ()) -> object:
    return prepare(
        load_config(
            overrides=[
                *BASE,
                f"simulation.early_stop={'true' if early_stop else 'false'}",
                f"gesture.force_n={force}",
                f"gesture.beta={beta}",
                *extra,
            ]
        )
    )


@pytest.mark.parametrize("rigid_at_dc", [False, True])
@pytest.mark.parametrize(("force", "beta", "early_stop"), CELLS)
def test_c_bridge_force_equals_numba(
    ref: tuple[ModuleType, object], force: float, beta: float, early_stop: bool, rigid_at_dc: bool
) -> None:
    _, kernel = ref
    inputs = _inputs(
        force, beta, early_stop, (f"string.rigid_at_dc={'true' if rigid_at_dc else 'false'}",)
    )
    n_numba, expected = run_kernel(inputs)
    n_c, got = kernel.run(inputs)
    assert n_numba > 0
    assert n_c == n_numba
    scale = np.max(np.abs(expected["bridge"][:n_numba]))
    assert scale > 0
    err = np.max(np.abs(got["bridge"][:n_c] - expected["bridge"][:n_numba])) / scale
    assert err <= 1e-9
    np.testing.assert_array_equal(got["stuck"][:n_c], expected["stuck"][:n_numba])
    np.testing.assert_allclose(got["v"][:n_c], expected["v"][:n_numba], rtol=0, atol=1e-12)


def test_c_refuses_effects(ref: tuple[ModuleType, object]) -> None:
    module, kernel = ref
    inputs = _inputs(0.5, 0.1, False, ("effects.torsion.enabled=true",))
    status, _ = kernel.run(inputs)
    assert status == module.STATUS_UNSUPPORTED
