"""Progress and notes from library code, shown only by a front end that installs a display.

Library code calls ``Progress(total, label)`` (``.update()``, ``.close()``), ``progress(items)`` and
``note(msg)``; with nothing installed they print nothing. The CLI installs a tqdm bar and a stderr note
(``set_bar_factory``, ``set_note_handler``). Standard library only: vendored into the Blender add-on.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Sized
from typing import Protocol, TypedDict, TypeVar

T = TypeVar("T")


class Bar(Protocol):
    def update(self, n: int = 1) -> object: ...

    def close(self) -> object: ...


BarFactory = Callable[[int | None, str], Bar]
NoteHandler = Callable[[str], None]


class _Hooks(TypedDict):
    bar: BarFactory | None
    note: NoteHandler | None


_HOOKS: _Hooks = {"bar": None, "note": None}


def set_bar_factory(factory: BarFactory | None) -> BarFactory | None:
    """Install ``factory(total, label) -> bar`` for every later ``Progress``; returns the previous one."""
    previous = _HOOKS["bar"]
    _HOOKS["bar"] = factory
    return previous


def set_note_handler(handler: NoteHandler | None) -> NoteHandler | None:
    """Install ``handler(msg)`` for ``note``; returns the previous one."""
    previous = _HOOKS["note"]
    _HOOKS["note"] = handler
    return previous


def note(msg: str) -> None:
    """A message for the user from library code (e.g. frames left out); dropped unless a handler is installed."""
    handler = _HOOKS["note"]
    if handler is not None:
        handler(msg)


class Progress:
    """Counts work done; shows it through the installed bar factory (none: silent; FACEMAP_PROGRESS=0: off)."""

    def __init__(self, total: int | None, label: str, every: float = 0.2):
        self.total, self.label = total, label
        self.n = 0
        factory = _HOOKS["bar"]
        on = factory is not None and os.environ.get("FACEMAP_PROGRESS") != "0"
        self._bar: Bar | None = factory(total, label) if factory is not None and on else None

    def update(self, k: int = 1) -> None:
        self.n += k
        if self._bar is not None:
            self._bar.update(k)

    def close(self) -> None:
        if self._bar is not None:
            bar, self._bar = self._bar, None
            bar.close()


def progress(items: Iterable[T], total: int | None = None, label: str = "") -> Iterator[T]:
    bar = Progress(total if total is not None else (len(items) if isinstance(items, Sized) else None), label)
    try:
        for it in items:
            yield it
            bar.update()
    finally:
        bar.close()
