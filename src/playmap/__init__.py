"""playmap: playability maps of bowed strings.

Importing :mod:`playmap` is cheap: the public functions are re-exported lazily (PEP 562), so
numba, dask, zarr and matplotlib load only when first used.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: Public functions that share their name with the submodule defining them. Python binds an
#: imported submodule to the package's attribute of that name, so ``playmap.simulate`` is the
#: module once anything has imported it; these names therefore always give the module, made
#: callable as its function (:mod:`playmap._callable`), whatever was imported first.
_CALLABLE_MODULES = {
    "simulate": "playmap.simulate",
    "classify": "playmap.classify",
    "sweep": "playmap.sweep",
    "diagnose": "playmap.diagnose",
}

_LAZY = {
    "simulate": ("playmap.simulate", "simulate"),
    "Run": ("playmap.simulate", "Run"),
    "classify": ("playmap.classify.regimes", "classify"),
    "classify_stick_slip": ("playmap.classify.regimes", "classify_stick_slip"),
    "classify_run": ("playmap.classify.regimes", "classify_run"),
    "ClassifierConfig": ("playmap.classify.regimes", "ClassifierConfig"),
    "Classification": ("playmap.classify.regimes", "Classification"),
    "load_config": ("playmap.config", "load_config"),
    "load_sweep_config": ("playmap.config", "load_sweep_config"),
    "SimConfig": ("playmap.config", "SimConfig"),
    "sweep": ("playmap.sweep", "sweep"),
    "read_session": ("playmap.io.session", "read_session"),
    "diagnose": ("playmap.diagnose", "diagnose"),
    "plot_store": ("playmap.plot", "plot_store"),
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _CALLABLE_MODULES:
        return importlib.import_module(_CALLABLE_MODULES[name])
    try:
        module_name, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'playmap' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module_name), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
