"""Live frame sources: a camera, or a video file played at its own rate as a stand-in camera (§3.2, live).

A capture thread reads frames as the source delivers them and keeps only the newest one, with its
capture time. The consumer (the live pipeline's tracker) takes the newest frame when it is ready for
one, so it never falls behind the camera: a frame that is replaced before it is taken is dropped,
and counted. Design and latency notes: docs/live.md.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from ..io.video import check_video_file, open_capture

#: Frame rate assumed for a camera that does not report one.
DEFAULT_CAMERA_FPS = 30.0
#: Consecutive failed reads after which a camera counts as gone.
CAMERA_READ_RETRIES = 20


@dataclass(frozen=True)
class Frame:
    """One captured frame: the source's frame number, its time in the take, and when it was grabbed."""

    index: int  # frame number in the source (0, 1, 2, ...; a saved video's frame number)
    time_s: float  # time in the take: a video's own timestamp; for a camera, seconds since its first frame
    grabbed: float  # time.perf_counter() when the frame was delivered (latency is measured from here)
    image: np.ndarray  # BGR uint8


class FrameSource:
    """Base of the live sources: the capture thread and the newest-frame slot.

    Subclasses implement ``_open`` (returns ``(width, height, fps)``) and ``_read`` (returns the next
    ``(image, time_s)`` or None at the end, after waiting for the frame's due time if the source paces
    itself). ``start`` launches the thread; ``get`` returns the newest frame not yet taken.
    """

    name = "source"

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._pending: Frame | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._finished = False
        self._error: BaseException | None = None
        self.grabbed = 0  # frames delivered by the source
        self.taken = 0  # frames handed to the consumer
        self.size: tuple[int, int] = (0, 0)
        self.fps = 0.0
        self._on_grab: list[Callable[[Frame], None]] = []
        self._opened = False
        self._lockstep = False  # deliver the next frame only once this one is taken (nothing dropped)

    # -- what subclasses provide ------------------------------------------------------------
    def _open(self) -> tuple[int, int, float]:
        raise NotImplementedError

    def _read(self) -> tuple[np.ndarray, float] | None:
        raise NotImplementedError

    def _close(self) -> None:
        """Release the device or file (called from the capture thread when it ends)."""

    # -- the public side ---------------------------------------------------------------------
    def open(self) -> FrameSource:
        """Open the device or file (``size`` and ``fps`` are known after this); ``start`` calls it if needed."""
        if not self._opened:
            w, h, fps = self._open()
            self.size, self.fps, self._opened = (int(w), int(h)), float(fps), True
        return self

    def on_grab(self, callback: Callable[[Frame], None]) -> None:
        """Call ``callback(frame)`` in the capture thread for every frame delivered, dropped or not
        (``--save-video`` keeps the camera's frames this way); it must be quick."""
        self._on_grab.append(callback)

    def start(self) -> FrameSource:
        self.open()
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"facemap-{self.name}", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop capturing and wait for the capture thread (frames not yet taken stay counted as dropped)."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10)

    @property
    def ended(self) -> bool:
        """True once the source delivers no more frames (its last one may still wait to be taken)."""
        with self._cond:
            return self._finished

    @property
    def finished(self) -> bool:
        """True once the source has ended (end of file, camera gone, or ``stop``) and its last frame was taken."""
        with self._cond:
            return self._finished and self._pending is None

    @property
    def dropped(self) -> int:
        """Frames delivered that the consumer never took (replaced by a newer frame, or left at the end)."""
        with self._cond:
            return self.grabbed - self.taken - (1 if self._pending is not None else 0)

    def get(self, timeout: float | None = None) -> Frame | None:
        """The newest frame not yet taken, waiting for one; None at the end (or after ``timeout`` seconds).

        Raises the capture thread's error (e.g. a camera that stopped delivering frames), if any.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while self._pending is None:
                if self._error is not None:
                    raise self._error
                if self._finished:
                    return None
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                self._cond.wait(timeout=0.1 if left is None else min(left, 0.1))
            frame, self._pending = self._pending, None
            self.taken += 1
            self._cond.notify_all()
            return frame

    def frames(self) -> Iterator[Frame]:
        """The frames the consumer takes (each the newest at the time), until the source ends."""
        while True:
            frame = self.get()
            if frame is None:
                return
            yield frame

    def _run(self) -> None:
        try:
            index = 0
            while not self._stop.is_set():
                got = self._read()
                if got is None:
                    break
                image, t = got
                frame = Frame(index, float(t), time.perf_counter(), image)
                index += 1
                with self._cond:
                    self._pending = frame  # a frame still pending is replaced: dropped
                    self.grabbed += 1
                    self._cond.notify_all()
                for callback in self._on_grab:  # after the hand-over: the tracker need not wait for them
                    callback(frame)
                with self._cond:
                    while self._lockstep and self._pending is not None and not self._stop.is_set():
                        self._cond.wait(timeout=0.1)
        except BaseException as e:  # handed to the consumer by get()
            with self._cond:
                self._error = e
        finally:
            try:
                self._close()
            finally:
                with self._cond:
                    self._finished = True
                    self._cond.notify_all()

    def __enter__(self) -> FrameSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class VideoSource(FrameSource):
    """A video file played in real time at its own frame rate (or ``fps``), as a camera would deliver it.

    Each frame is decoded ahead of its due time and delivered at it (``start + time / speed``);
    ``time_s`` is the video's own timestamp (``index / fps`` when ``fps`` overrides the file's rate).
    ``realtime=False`` delivers each frame as soon as the consumer has taken the one before: every frame,
    at the tracker's pace, none dropped (a lossless replay, for tests and comparisons with ``facemap fit``).
    ``loop`` plays the file again at its end.
    """

    name = "video"

    def __init__(self, path: str | Path, fps: float | None = None, realtime: bool = True, loop: bool = False):
        super().__init__()
        self.path = check_video_file(path)
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise FaceMapError(f"the playback frame rate must be positive, not {fps}", self.path)
        self._fps_override = fps
        self.realtime, self.loop = realtime, loop
        self._lockstep = not realtime
        self._cap: cv2.VideoCapture | None = None
        self._first: np.ndarray | None = None
        self._file_index = 0
        self._t0: float | None = None
        self._offset = 0.0  # time of the current pass's first frame (looping)
        self._last_t = 0.0
        self.file_fps = 0.0

    def _open(self) -> tuple[int, int, float]:
        cap, first = self._capture()
        rate = cap.get(cv2.CAP_PROP_FPS)
        self.file_fps = float(rate) if rate and math.isfinite(rate) and rate > 0 else 25.0
        self._cap, self._first = cap, first
        h, w = first.shape[:2]
        return w, h, self._fps_override or self.file_fps

    def _capture(self) -> tuple[cv2.VideoCapture, np.ndarray]:
        """The file opened, with its first frame decoded (never a seek: frames decode as VideoReader's do)."""
        cap, first = open_capture(self.path)
        self._file_index = 0
        return cap, first

    def _decode(self) -> tuple[np.ndarray, float] | None:
        assert self._cap is not None
        image, self._first = self._first, None
        if image is None:
            ok, image = self._cap.read()
            if not ok or image is None:
                if not self.loop:
                    return None
                self._cap.release()
                self._cap, image = self._capture()
                self._offset = self._last_t + 1.0 / self.fps
        if self._fps_override:
            t = self._file_index / self._fps_override
        else:  # the container's timestamps, as VideoReader gives them
            pos = self._cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            t = 0.0 if self._file_index == 0 else (pos if pos > 0 else self._file_index / self.file_fps)
        self._file_index += 1
        self._last_t = self._offset + t
        return image, self._last_t

    def _read(self) -> tuple[np.ndarray, float] | None:
        got = self._decode()
        if got is None:
            return None
        if self.realtime:
            now = time.perf_counter()
            if self._t0 is None:
                self._t0 = now - got[1]
            due = self._t0 + got[1]
            while not self._stop.is_set() and due - time.perf_counter() > 0:
                self._stop.wait(min(due - time.perf_counter(), 0.05))
        return got

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()


class CameraSource(FrameSource):
    """A camera by OpenCV index (0, 1, ...) or a stream URL, read as fast as it delivers frames.

    ``time_s`` is the time since the first frame was grabbed. OpenCV is asked to keep at most one frame
    in its own buffer, so the newest frame is also a fresh one.
    """

    name = "camera"

    def __init__(self, device: int | str, width: int | None = None, height: int | None = None,
                 fps: float | None = None):
        super().__init__()
        self.device = device
        self._want = (width, height, fps)
        self._cap: cv2.VideoCapture | None = None
        self._t0: float | None = None
        self._first: np.ndarray | None = None

    @property
    def label(self) -> str:
        return f"camera {self.device}" if isinstance(self.device, int) else str(self.device)

    def _open(self) -> tuple[int, int, float]:
        cap = cv2.VideoCapture(self.device)
        if not cap.isOpened():
            raise FaceMapError("cannot open the camera (is it connected, and not in use by another program?)",
                               self.label)
        w, h, fps = self._want
        if w:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(w))
        if h:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(h))
        if fps:
            cap.set(cv2.CAP_PROP_FPS, float(fps))
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        ok, first = cap.read()
        if not ok or first is None:
            cap.release()
            raise FaceMapError("the camera opened but delivered no frame", self.label)
        self._cap, self._first = cap, first
        rate = cap.get(cv2.CAP_PROP_FPS)
        rate = float(rate) if rate and math.isfinite(rate) and 0 < rate <= 240 else DEFAULT_CAMERA_FPS
        return first.shape[1], first.shape[0], rate

    def _read(self) -> tuple[np.ndarray, float] | None:
        assert self._cap is not None
        image, self._first = self._first, None
        failures = 0
        while image is None:
            if self._stop.is_set():
                return None
            ok, got = self._cap.read()
            if ok and got is not None:
                image = got
                break
            failures += 1
            if failures >= CAMERA_READ_RETRIES:
                if isinstance(self.device, str):
                    return None  # a stream (or a file given as a URL) that ended
                raise FaceMapError(f"the camera stopped delivering frames ({failures} failed reads)", self.label)
            time.sleep(0.01)
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        return image, now - self._t0

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()


def parse_camera(text: str) -> int | str:
    """A ``--camera`` value: an OpenCV index (``0``) or a URL / device path, as given."""
    text = text.strip()
    return int(text) if text.isdigit() else text


__all__ = ["Frame", "FrameSource", "VideoSource", "CameraSource", "parse_camera", "DEFAULT_CAMERA_FPS"]
