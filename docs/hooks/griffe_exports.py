"""A Griffe extension for the API reference: every name of a package's ``__all__`` is shown as
the object Python gives for it.

Griffe reads the source without running it, and misses two kinds of exported names:

* a name that shadows a submodule: ``ocp/__init__.py`` does ``from .canonical import
  canonical``, so in Python ``ocp.canonical`` is the function, but Griffe keeps the submodule
  under that name (it cannot hold both);
* a name the package provides lazily (a module ``__getattr__``), which has no statement
  Griffe could read.

After a package is loaded, this extension gives each such name the object Python has: the
import's target for the first kind, the object's ``__module__``.``__qualname__`` (found by
importing the package) for the second.  Every alias of the package is resolved first, so
paths through a shadowed submodule keep working.  A name that still cannot be found is left
out; tests/test_docs.py then reports the gap.
"""

from __future__ import annotations

import importlib
from contextlib import suppress

import griffe


def _walk(obj):
    for member in list(obj.members.values()):
        yield member
        if not member.is_alias and member.is_module:
            yield from _walk(member)


def _find(pkg: griffe.Module, dotted: str):
    """The Griffe object at ``dotted`` (a path inside ``pkg``), or None."""
    parts = dotted.split(".")
    if parts[0] != pkg.name:
        return None
    obj = pkg
    try:
        for part in parts[1:]:
            obj = obj.members[part]
    except (KeyError, griffe.AliasResolutionError, griffe.CyclicAliasError):
        return None
    return obj


def _runtime_path(module_path: str, name: str) -> str:
    """``module.qualname`` of ``module_path.name`` as Python gives it ("" if it has none)."""
    try:
        obj = getattr(importlib.import_module(module_path), name)
    except Exception:  # noqa: BLE001 - a package that does not import is reported elsewhere
        return ""
    module, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    return f"{module}.{qualname}" if isinstance(module, str) and isinstance(qualname, str) else ""


class ExportsOverSubmodules(griffe.Extension):
    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        for member in _walk(pkg):  # resolve while the submodules are still reachable
            if member.is_alias:
                with suppress(griffe.AliasResolutionError, griffe.CyclicAliasError):
                    _ = member.final_target  # cached on the alias
        modules = [pkg] + [m for m in _walk(pkg) if not m.is_alias and m.is_module]
        replacements = []
        for mod in modules:
            for name in mod.exports or ():
                if not isinstance(name, str):  # a computed __all__ entry: left to Griffe
                    continue
                member = mod.members.get(name)
                if member is None:  # provided lazily
                    target = _find(pkg, _runtime_path(mod.path, name))
                elif not member.is_alias and member.is_module and \
                        mod.imports.get(name, "").startswith(member.path + "."):
                    target = _find(pkg, mod.imports[name])  # shadowed by its submodule
                else:
                    continue
                if target is not None:
                    replacements.append((mod, name, target))
        for mod, name, target in replacements:
            mod.set_member(name, griffe.Alias(name, target=target, parent=mod))
