"""One bounded in-memory cache for the optimisers' built and compiled CasADi Functions.

Building a Function graph (and loading its compiled library) is done once per structure key;
each cache keeps its newest ``size`` entries (oldest out first).  :func:`forget_all` empties
every cache of the process (a test that switches the on-disk cache folder, a benchmark that
compares compiler flags).
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Generic, TypeVar

from qm_pin.infra.compile import PACKAGE_DIR

V = TypeVar("V")

#: The packages whose code builds the optimisers' graphs (their source is part of the index
#: keys of :func:`qm_pin.infra.compile.indexed`: a change of the code is a new key).
CODE_DIRS = (str(Path(__file__).resolve().parent), PACKAGE_DIR)

_ALL: "weakref.WeakSet[BoundedCache]" = weakref.WeakSet()


class BoundedCache(Generic[V]):
    """At most ``size`` values by key; a value put last (or found) is dropped last."""

    def __init__(self, size: int = 16) -> None:
        if size < 1:
            raise ValueError(f"a cache holds at least one entry, not {size}")
        self.size = size
        self._data: OrderedDict[Hashable, V] = OrderedDict()
        _ALL.add(self)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._data

    def __len__(self) -> int:
        return len(self._data)

    def get(self, key: Hashable, default: V | None = None) -> V | None:
        if key in self._data:
            self._data.move_to_end(key)
            return self._data[key]
        return default

    def put(self, key: Hashable, value: V) -> V:
        self._data[key] = value
        self._data.move_to_end(key)
        while len(self._data) > self.size:
            self._data.popitem(last=False)
        return value

    def pop(self, key: Hashable, default: V | None = None) -> V | None:
        return self._data.pop(key, default)

    def get_or_build(self, key: Hashable, build: Callable[[], V]) -> V:
        """The value of ``key``, built by ``build()`` (and kept) the first time."""
        if key in self._data:
            return self.get(key)
        return self.put(key, build())

    def clear(self) -> None:
        self._data.clear()

    def items(self) -> list[tuple[Hashable, V]]:
        return list(self._data.items())

    def update(self, items) -> None:
        for k, v in items:
            self.put(k, v)


def forget_all() -> None:
    """Empty every :class:`BoundedCache` of the process."""
    for cache in list(_ALL):
        cache.clear()
