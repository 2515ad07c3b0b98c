"""Names a package hands on from its modules, imported on first use (PEP 562).

A package's ``__init__`` then imports nothing itself, so ``import capsule_fem.cli`` does not
pull in the compiled kernels or matplotlib.
"""
from __future__ import annotations

import importlib
import importlib.util


def exports(package: str, table: dict[str, list[str]], fallback=None):
    """(``__getattr__``, ``__dir__``, ``__all__``) for ``package`` from {module: [names]}.

    ``fallback(name)`` is asked for a name the table lacks (the 0.1 paths, see _legacy).
    """
    where = {name: module for module, names in table.items() for name in names}

    def __getattr__(name: str):
        if name in where:
            return getattr(importlib.import_module(f"{package}.{where[name]}"), name)
        if not name.startswith("__") and importlib.util.find_spec(f"{package}.{name}") is not None:
            return importlib.import_module(f"{package}.{name}")     # a submodule
        if fallback is not None and not name.startswith("__"):
            return fallback(name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    names = sorted(where)
    return __getattr__, (lambda: names), names
