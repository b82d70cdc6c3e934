"""``LandmarkSet``, the landmarks of a sequence of video frames, and ``check_in_image``.

Frame numbers are 0-based video frame indices, strictly increasing; a frame's points are all present or all missing
(NaN). Every error is a ``FaceMapError`` naming the file and line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import FaceMapError


@dataclass
class LandmarkSet:
    """Landmarks of a sequence of frames.

    ``frames``: (F,) int64, 0-based video frame numbers, strictly increasing.
    ``points``: (F, n, 2) float64 pixel coordinates (origin top-left); a missing
    frame is all NaN. ``source``: the file read (or None). ``lines``: for each
    frame, the 1-based line of ``source`` holding it (or None); ``files``: for
    each frame, the file holding it when that differs by frame (``.pts`` folders).
    A line of 0 means "not in the file" (a gap that ``reindex`` filled).
    """

    frames: np.ndarray
    points: np.ndarray
    source: str | None = None
    lines: np.ndarray | None = None
    files: list[str] | None = None

    def __post_init__(self) -> None:
        self.frames = np.asarray(self.frames, dtype=np.int64).reshape(-1)
        self.points = np.asarray(self.points, dtype=np.float64)
        if self.points.ndim != 3 or self.points.shape[2] != 2 or self.points.shape[0] != len(self.frames):
            raise ValueError(f"points must be (F, n, 2) with F = {len(self.frames)} frames, got {self.points.shape}")
        if len(self.frames) and (self.frames[0] < 0 or np.any(np.diff(self.frames) <= 0)):
            raise ValueError("frame numbers must be non-negative and strictly increasing")
        finite = np.isfinite(self.points).all(axis=2)
        partial = finite.any(axis=1) & ~finite.all(axis=1)
        if partial.any():
            raise ValueError(f"frame {self.frames[np.argmax(partial)]} has NaN for some points only")
        if self.lines is not None:
            self.lines = np.asarray(self.lines, dtype=np.int64).reshape(-1)
            if len(self.lines) != len(self.frames):
                raise ValueError("lines must give one line per frame")
        if self.files is not None and len(self.files) != len(self.frames):
            raise ValueError("files must give one file per frame")
        if self.source is not None:
            self.source = str(self.source)

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    @property
    def n_points(self) -> int:
        return int(self.points.shape[1])

    @property
    def missing(self) -> np.ndarray:
        """(F,) bool: frames with no landmarks."""
        return ~np.isfinite(self.points).all(axis=(1, 2))

    @property
    def present(self) -> np.ndarray:
        return ~self.missing

    def __len__(self) -> int:
        return self.n_frames

    def index_of(self, frame: int) -> int | None:
        """Row of ``frame`` in ``frames``, or None."""
        i = int(np.searchsorted(self.frames, frame))
        return i if i < len(self.frames) and self.frames[i] == frame else None

    def location(self, i: int) -> tuple[str | None, int | None]:
        """(file, line) where row ``i`` came from, for error messages."""
        path = self.files[i] if self.files is not None else self.source
        line = int(self.lines[i]) if self.lines is not None and self.lines[i] > 0 else None
        return path, line

    def reindex(self, n_frames: int | None = None) -> LandmarkSet:
        """The same landmarks on frames ``0..n_frames-1`` (default: up to the last frame),
        with every frame not in the file an explicit missing (all-NaN) frame.

        A frame at or beyond ``n_frames`` is a FaceMapError naming the file and line.
        """
        last = int(self.frames[-1]) if len(self.frames) else -1
        n = last + 1 if n_frames is None else int(n_frames)
        if last >= n:
            i = int(np.argmax(self.frames >= n))
            path, line = self.location(i)
            raise FaceMapError(f"landmarks given for frame {self.frames[i]}, but the video has only {n} frames "
                               f"(0..{n - 1})", path, line)
        pts = np.full((n, self.n_points, 2), np.nan)
        pts[self.frames] = self.points
        lines = None
        if self.lines is not None:
            lines = np.zeros(n, dtype=np.int64)
            lines[self.frames] = self.lines
        files = None
        if self.files is not None:
            files = [self.source or ""] * n
            for f, name in zip(self.frames, self.files):
                files[f] = name
        return LandmarkSet(np.arange(n), pts, self.source, lines, files)

    def present_only(self) -> LandmarkSet:
        """Only the frames that have landmarks."""
        keep = self.present
        return LandmarkSet(self.frames[keep], self.points[keep], self.source,
                           None if self.lines is None else self.lines[keep],
                           None if self.files is None else [f for f, k in zip(self.files, keep) if k])


def check_in_image(landmarks: LandmarkSet | np.ndarray, width: int, height: int, margin: float = 0.25,
                   source: str | None = None) -> None:
    """Raise a FaceMapError naming the frame (and file and line) whose landmarks are not in the image.

    The rule, per frame with landmarks (missing frames are skipped):

    * every point lies within the image grown by ``margin`` times its size on each
      side (``-margin*W <= x <= (1+margin)*W``, the same for y), since a face may
      be partly out of frame and a detector then puts its hidden points outside;
    * at least half of the points lie inside the image itself.

    ``landmarks`` is a LandmarkSet or an array (F, n, 2) or (n, 2) of frames 0..F-1.
    """
    if isinstance(landmarks, LandmarkSet):
        ls = landmarks
    else:
        pts = np.asarray(landmarks, dtype=np.float64)
        if pts.ndim == 2:
            pts = pts[None]
        ls = LandmarkSet(np.arange(len(pts)), pts, source)
    w, h = float(width), float(height)
    x, y = ls.points[..., 0], ls.points[..., 1]
    present = ls.present
    with np.errstate(invalid="ignore"):
        outside_margin = (x < -margin * w) | (x > (1 + margin) * w) | (y < -margin * h) | (y > (1 + margin) * h)
        inside = (x >= 0) & (x <= w) & (y >= 0) & (y <= h)
    bad_far = present & outside_margin.any(axis=1)
    bad_few = present & (inside.sum(axis=1) < 0.5 * ls.n_points)
    bad = bad_far | bad_few
    if not bad.any():
        return
    i = int(np.argmax(bad))
    path, line = ls.location(i)
    if source is not None and path is None:
        path = source
    n_bad = int(bad.sum())
    allowed = (f"allowed: x in [{-margin * w:.0f}, {(1 + margin) * w:.0f}], y in [{-margin * h:.0f}, "
               f"{(1 + margin) * h:.0f}], with at least half the points inside")
    if bad_far[i]:
        k = int(np.argmax(outside_margin[i]))
        what = f"point {k} at ({x[i, k]:.1f}, {y[i, k]:.1f}) is outside the {width}x{height} image"
    else:
        what = f"only {int(inside[i].sum())} of {ls.n_points} points are inside the {width}x{height} image"
    raise FaceMapError(f"landmarks outside the image in frame {ls.frames[i]}: {what} ({allowed}; "
                       f"{n_bad} frame(s) affected)", path, line)


__all__ = ["LandmarkSet", "check_in_image"]
