"""A small progress bar on stderr (quiet when not a terminal unless forced)."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

_ENABLED = {"on": None}  # None: auto (stderr is a tty); True / False: forced


def set_progress(enabled: bool | None) -> None:
    _ENABLED["on"] = enabled


def _enabled() -> bool:
    if os.environ.get("FACEMAP_PROGRESS") == "0":
        return False
    on = _ENABLED["on"]
    return sys.stderr.isatty() if on is None else on


class Progress:
    def __init__(self, total: int | None, label: str, every: float = 0.2):
        self.total, self.label, self.every = total, label, every
        self.n = 0
        self.t0 = time.perf_counter()
        self._last = 0.0
        self.on = _enabled()

    def update(self, k: int = 1) -> None:
        self.n += k
        if not self.on:
            return
        now = time.perf_counter()
        if now - self._last < self.every and (self.total is None or self.n < self.total):
            return
        self._last = now
        rate = self.n / max(now - self.t0, 1e-9)
        if self.total:
            frac = min(self.n / self.total, 1.0)
            bar = "#" * int(frac * 24)
            msg = f"\r{self.label} [{bar:<24}] {self.n}/{self.total} {rate:6.1f}/s"
        else:
            msg = f"\r{self.label} {self.n} {rate:6.1f}/s"
        sys.stderr.write(msg)
        sys.stderr.flush()

    def close(self) -> None:
        if self.on:
            sys.stderr.write(f"\r{self.label}: {self.n} done in {time.perf_counter() - self.t0:.1f} s\033[K\n")
            sys.stderr.flush()


def progress(items: Iterable[T], total: int | None = None, label: str = "") -> Iterator[T]:
    bar = Progress(total if total is not None else (len(items) if hasattr(items, "__len__") else None), label)
    try:
        for it in items:
            yield it
            bar.update()
    finally:
        bar.close()
