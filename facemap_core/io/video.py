"""Reading and writing video with OpenCV, streaming frame by frame.

``VideoReader`` never holds more than one frame; a read failure part-way
through is reported with the number of frames read so far (``truncated``).
Timestamps come from the container (``CAP_PROP_POS_MSEC``), so variable frame
rate video keeps its real timing. ``VideoWriter`` picks the codec by suffix:
``.webm`` is VP8 (browsers play it), anything else MPEG-4 Part 2 (mp4v).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from .files import check_writable

# FFmpeg's own log lines (e.g. "moov atom not found") would break the one-line error
# contract; FaceMap reports decoding problems itself.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

# fourcc by output suffix; mp4v for every other suffix. See docs/development.md (the browser check).
CODECS = {".webm": "VP80"}
DEFAULT_CODEC = "mp4v"


def codec_for(path: str | Path) -> str:
    """The fourcc ``VideoWriter`` uses for a file name (by its suffix)."""
    return CODECS.get(Path(path).suffix.lower(), DEFAULT_CODEC)


def video_fourcc(path: str | Path) -> str:
    """The container's four-character codec code (e.g. ``"mp4v"``, ``"VP80"``), or ``""`` if unknown."""
    cap = cv2.VideoCapture(str(path))
    code = int(cap.get(cv2.CAP_PROP_FOURCC) or 0) if cap.isOpened() else 0
    cap.release()
    text = "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4))
    return text if code and text.isprintable() else ""


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Hide what C code prints on file descriptor 2 (OpenCV's "tag ... is not supported" for WebM)."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no file descriptor 2
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def check_video_file(path: str | Path) -> Path:
    """``path`` as a Path; a FaceMapError naming it if it is missing or a folder."""
    p = Path(path)
    if not p.exists():
        raise FaceMapError("no such video file", p)
    if p.is_dir():
        raise FaceMapError("is a folder, not a video file", p)
    return p


def open_capture(path: Path) -> tuple[cv2.VideoCapture, np.ndarray]:
    """The file opened by OpenCV, with its first frame decoded; a FaceMapError naming it if no frame decodes."""
    cap = cv2.VideoCapture(str(path))
    ok, frame = cap.read() if cap.isOpened() else (False, None)
    if not ok or frame is None:
        cap.release()
        raise FaceMapError("unreadable video: OpenCV cannot decode any frame from it", path)
    return cap, frame


class VideoReader:
    def __init__(self, path: str | Path):
        self.path = check_video_file(path)
        self._cap, frame = open_capture(self.path)
        self._first: np.ndarray | None = frame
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
    """Video writer (codec by suffix, ``codec_for``) that writes to a temporary file, renamed on ``close``."""

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int]):
        self.path = check_writable(path)
        self._tmp = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix or '.mp4'}")
        self.codec = codec_for(self._tmp)
        fourcc = cv2.VideoWriter_fourcc(*self.codec)
        # WebM has no fourcc table: OpenCV prints a harmless "tag not supported" line as it falls back
        quiet = _quiet_stderr() if self.codec != DEFAULT_CODEC else contextlib.nullcontext()
        with quiet:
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

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def copy_video(src: str | Path, dst: str | Path) -> Path:
    """Re-encode ``src`` into ``dst`` (codec by ``dst``'s suffix), same frames, size and fps."""
    reader = VideoReader(src)
    with VideoWriter(dst, reader.fps, reader.size) as writer:
        for frame in reader:
            writer.write(frame)
    return writer.path
