"""Reading and writing video with OpenCV, streaming frame by frame.

``VideoReader`` never holds more than one frame; a read failure part-way
through is reported with the number of frames read so far (``truncated``).
Timestamps come from the container (``CAP_PROP_POS_MSEC``), so variable frame
rate video keeps its real timing.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from .files import check_writable

# FFmpeg's own log lines (e.g. "moov atom not found") would break the one-line error
# contract; FaceMap reports decoding problems itself.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")


class VideoReader:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise FaceMapError("no such video file", self.path)
        if self.path.is_dir():
            raise FaceMapError("is a folder, not a video file", self.path)
        self._cap = cv2.VideoCapture(str(self.path))
        ok = self._cap.isOpened()
        frame = None
        if ok:
            ok, frame = self._cap.read()
        if not ok or frame is None:
            self._cap.release()
            raise FaceMapError("unreadable video: OpenCV cannot decode any frame from it", self.path)
        self._first = frame
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and np.isfinite(fps) and fps > 0 else 25.0
        self.frame_count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.height, self.width = frame.shape[:2]
        self.frames_read = 0
        self.truncated = False
        self.timestamps: list[float] = []

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height

    def __iter__(self) -> Iterator[np.ndarray]:
        """Yield BGR uint8 frames. Stops at the end or at the first undecodable frame."""
        if self._first is None:
            raise RuntimeError("a VideoReader can be iterated once")
        frame = self._first
        self._first = None
        self.timestamps.append(0.0)
        while True:
            self.frames_read += 1
            yield frame
            ok, frame = self._cap.read()
            if not ok or frame is None:
                if self.frame_count and self.frames_read < self.frame_count - 1:
                    self.truncated = True
                break
            t = self._cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            self.timestamps.append(t if t > 0 else self.frames_read / self.fps)
        self._cap.release()

    def close(self) -> None:
        self._cap.release()


def iter_selected(reader: VideoReader, frames: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
    """(position in ``frames``, image) for each listed frame number, decoding the video once, in order."""
    wanted = {int(f): i for i, f in enumerate(frames)}
    last = int(np.max(frames))
    for f, image in enumerate(reader):
        if f > last:
            break
        i = wanted.get(f)
        if i is not None:
            yield i, image
    reader.close()


def read_gray_frames(path: str | Path) -> Iterator[np.ndarray]:
    for frame in VideoReader(path):
        yield cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)


def count_frames(path: str | Path) -> int:
    """Count decodable frames (decodes the whole file)."""
    r = VideoReader(path)
    n = sum(1 for _ in r)
    return n


class VideoWriter:
    """mp4 writer that writes to a temporary file and renames it into place on ``close``."""

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int]):
        self.path = check_writable(path)
        self._tmp = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix or '.mp4'}")
        fourcc = cv2.VideoWriter_fourcc(*"mp4v")
        self._w = cv2.VideoWriter(str(self._tmp), fourcc, float(fps), (int(size[0]), int(size[1])))
        if not self._w.isOpened():
            raise FaceMapError("cannot open a video for writing", self.path)
        self.size = (int(size[0]), int(size[1]))
        self.n = 0

    def write(self, frame: np.ndarray) -> None:
        if frame.ndim == 2:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        if frame.dtype != np.uint8:
            frame = np.clip(frame, 0, 255).astype(np.uint8)
        self._w.write(frame)
        self.n += 1

    def close(self) -> None:
        self._w.release()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        self._w.release()
        if self._tmp.exists():
            self._tmp.unlink()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
