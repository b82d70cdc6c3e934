"""Thread control for tracking (§3.2): numpy's BLAS and OpenCV thread counts, and background frame decoding."""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
import queue
import threading
from collections.abc import Callable, Iterable, Iterator

import cv2
import numpy as np


def _openblas_setters() -> tuple[Callable[[], int], Callable[[int], None]] | None:
    """numpy's bundled OpenBLAS thread getter and setter, if there is one."""
    libs = glob.glob(os.path.join(os.path.dirname(np.__file__), "..", "numpy.libs", "*openblas*"))
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("64_", ""):
            get, put = f"openblas_get_num_threads{suffix}", f"openblas_set_num_threads{suffix}"
            if hasattr(lib, get) and hasattr(lib, put):
                return getattr(lib, get), getattr(lib, put)
    return None


_BLAS = _openblas_setters()


@contextlib.contextmanager
def blas_threads(n: int) -> Iterator[None]:
    """Run a block with numpy's BLAS limited to ``n`` threads (no-op when it cannot be controlled).

    The search's matrix products are small (a few thousand by a few dozen): BLAS threads only add
    synchronisation, and on a busy machine spinning threads cost several times the work itself.
    """
    if _BLAS is None:
        yield
        return
    get, put = _BLAS
    before = int(get())
    put(int(n))
    try:
        yield
    finally:
        put(before)


def set_threads(n: int) -> None:
    """OpenCV's thread count and numpy's BLAS thread count (as far as they can be set at run time)."""
    cv2.setNumThreads(int(n))
    if _BLAS is not None:
        _BLAS[1](int(n))


@contextlib.contextmanager
def limited_threads(n: int | None) -> Iterator[None]:
    """``set_threads(n)`` for a block, the counts restored after it (None: unchanged), so that a job run in the
    caller's own process (a batch take run serially) leaves the process as it found it."""
    if n is None:
        yield
        return
    before = (cv2.getNumThreads(), int(_BLAS[0]()) if _BLAS is not None else None)
    set_threads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before[0])
        if _BLAS is not None and before[1] is not None:
            _BLAS[1](before[1])


_END = object()


def prefetch(frames: Iterable[np.ndarray], depth: int = 4) -> Iterator[np.ndarray]:
    """Decode ``frames`` in a background thread, at most ``depth`` frames ahead (constant memory)."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def work() -> None:
        try:
            for f in frames:
                while not stop.is_set():
                    try:
                        q.put(f, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(_END)
        except BaseException as e:  # handed to the consumer
            q.put(e)

    t = threading.Thread(target=work, name="facemap-decode", daemon=True)
    t.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                break
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        t.join(timeout=5)


__all__ = ["blas_threads", "limited_threads", "prefetch", "set_threads"]
