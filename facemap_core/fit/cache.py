"""Objects derived from a model once and kept while it lives: its fitters (§3.2) and its refiner.

Keyed by the model object (an ``AppearanceModel`` compares by value, so it is unhashable); a
model's entries go when it is freed. A cached object must not refer to its model, or the model
would never be freed. Design notes: docs/notes/fitting.md ("Per-model cache").
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Hashable
from typing import Any, Generic, TypeVar

T = TypeVar("T")


class ModelCache(Generic[T]):
    """``build(model, **options)``, built once per model object and option set."""

    def __init__(self, build: Callable[..., T]):
        self._build = build
        self._entries: dict[int, tuple[weakref.ref, dict[Hashable, T]]] = {}

    def get(self, model: Any, **options: Hashable) -> T:
        """The object for ``model`` and ``options`` (hashable values), built on first use."""
        ident = id(model)
        entry = self._entries.get(ident)
        if entry is None or entry[0]() is not model:
            entry = (weakref.ref(model, lambda ref: self._forget(ident, ref)), {})
            self._entries[ident] = entry
        key = tuple(sorted(options.items()))
        built = entry[1].get(key)
        if built is None:
            built = entry[1][key] = self._build(model, **options)
        return built

    def _forget(self, ident: int, ref: weakref.ref) -> None:
        """Weak-reference callback: the model is being freed, drop its entries (if no newer model took its id)."""
        entry = self._entries.get(ident)
        if entry is not None and entry[0] is ref:
            del self._entries[ident]

    def __len__(self) -> int:
        """The number of models with entries."""
        return len(self._entries)


__all__ = ["ModelCache"]
