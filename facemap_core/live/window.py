"""The live preview window, with tkinter (the OpenCV FaceMap installs is headless: it has no ``imshow``).

The image itself is drawn by ``live.preview``; this module only shows it. Escape, ``q`` or closing the
window ends the session.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from types import TracebackType

import numpy as np

from ..errors import FaceMapError


def display_available() -> bool:
    """True if tkinter imports and (on Linux and other X11 systems) a display is set."""
    if sys.platform not in ("win32", "darwin") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    try:
        import tkinter  # noqa: F401
    except ImportError:
        return False
    return True


def ppm_bytes(image: np.ndarray) -> bytes:
    """A BGR (or grey) uint8 image as binary PPM (P6), the format Tk's ``PhotoImage`` reads without Pillow."""
    img = np.asarray(image)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    rgb = np.ascontiguousarray(img[..., 2::-1], dtype=np.uint8)
    h, w = rgb.shape[:2]
    return b"P6 %d %d 255\n" % (w, h) + rgb.tobytes()


class PreviewWindow:
    """A window showing one image at a time; ``loop(poll)`` runs it until closed."""

    def __init__(self, title: str = "FaceMap live"):
        import tkinter as tk

        self._tk = tk
        try:
            self.root = tk.Tk()
        except tk.TclError as e:
            raise FaceMapError(f"cannot open a preview window ({e}); pass --no-preview") from None
        self.root.title(title)
        self.label = tk.Label(self.root, borderwidth=0)
        self.label.pack()
        self.closed = False
        self.interrupted = False
        self.error: BaseException | None = None
        self._photo: object = None  # the image shown: Tk draws it only while a reference to it is kept
        self.root.protocol("WM_DELETE_WINDOW", self.close)
        for key in ("<Escape>", "q"):
            self.root.bind(key, lambda _e: self.close())
        self.root.report_callback_exception = self._report

    def _report(self, exc_type: type[BaseException], exc: BaseException, tb: TracebackType | None) -> None:
        if issubclass(exc_type, KeyboardInterrupt):
            self.interrupted = True
            self.close()
            return
        self.error = exc
        self.close()

    def show(self, image: np.ndarray) -> None:
        self._photo = self._tk.PhotoImage(data=ppm_bytes(image), format="PPM")
        self.label.configure(image=self._photo)

    def loop(self, poll: Callable[[], np.ndarray | None | bool], interval_ms: int = 15) -> None:
        """Every ``interval_ms``, ``poll()`` gives an image to show, None (nothing new) or False (stop).

        Returns when the window is closed or ``poll`` says stop; raises KeyboardInterrupt after a Ctrl-C,
        and re-raises what ``poll`` raised.
        """
        self.error = None

        def tick() -> None:
            if self.closed:
                return
            got = poll()
            if got is False:
                self.close()
                return
            if isinstance(got, np.ndarray):
                self.show(got)
            self.root.after(interval_ms, tick)

        self.root.after(0, tick)
        try:
            self.root.mainloop()
        except KeyboardInterrupt:
            self.interrupted = True
        self.close()
        if self.error is not None:
            raise self.error
        if self.interrupted:
            raise KeyboardInterrupt

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.root.quit()
                self.root.destroy()
            except self._tk.TclError:
                pass


__all__ = ["PreviewWindow", "display_available", "ppm_bytes"]
