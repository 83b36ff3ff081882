"""Names of a package loaded on first use (PEP 562 module ``__getattr__``), for the package
``__init__`` files of qm_pin and ocp: ``import qm_pin`` then loads neither CasADi nor
Pinocchio until a name that needs them is read."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Iterable


def lazy_exports(package: str, homes: dict[str, str], modules: Iterable[str],
                 names: Iterable[str]) -> tuple[Callable[[str], object], Callable[[], list]]:
    """``(__getattr__, __dir__)`` for ``package``: a name of ``homes`` is read from its
    (relative) module, a name of ``modules`` is that submodule; each is imported once and then
    kept in the package's namespace.  ``names``: the package's ``__all__``."""
    modules, names = tuple(modules), tuple(names)

    def __getattr__(name: str):
        if name in modules:
            value = importlib.import_module(f".{name}", package)
        elif name in homes:
            value = getattr(importlib.import_module(homes[name], package), name)
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(names))

    return __getattr__, __dir__
