"""Modules that can be called as the function they are named after.

:mod:`playmap` re-exports ``simulate``, ``sweep``, ``classify`` and ``diagnose``, and each
shares its name with the submodule that defines it. Python binds an imported submodule to its
parent package's attribute, so once ``playmap.simulate`` (the module) has been imported by
anything, ``playmap.simulate`` and ``from playmap import simulate`` give the module, not the
function. Those four modules are therefore made callable: calling one calls its function,
``inspect.signature`` gives the function's signature and the module's docstring starts with
the function's, so either object works where a user expects the function.
"""

from __future__ import annotations

import inspect
import sys
import types
from typing import Any


class CallableModule(types.ModuleType):
    """A module whose call is its ``__call_function__``'s."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return getattr(self, self.__call_function__)(*args, **kwargs)


def make_callable(module_name: str, function_name: str) -> None:
    """Let the module ``module_name`` be called as its function ``function_name`` (call at the
    end of the module, once the function exists)."""
    module = sys.modules[module_name]
    function = getattr(module, function_name)
    module.__call_function__ = function_name  # type: ignore[attr-defined]
    module.__signature__ = inspect.signature(function)  # type: ignore[attr-defined]
    # ``playmap.sweep?`` in a notebook shows the module's docstring: lead it with the call's
    module.__doc__ = (
        f"Calling this module calls ``{function_name}{module.__signature__}``:\n\n"
        f"{inspect.getdoc(function) or ''}\n\n---\n\n{module.__doc__ or ''}"
    )
    module.__class__ = CallableModule
