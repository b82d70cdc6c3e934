"""Landmarks CSV: ``frame,x_0..x_{n-1},y_0..y_{n-1}`` (OpenFace's column layout).

One row per frame, pixel coordinates, origin top-left. A frame whose face was
not found is a row of empty (or NaN) coordinates; readers return NaN there and
callers decide what to do with it.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..errors import FaceMapError
from .files import read_text, write_text_atomic


def landmarks_header(n_points: int) -> list[str]:
    return ["frame"] + [f"x_{i}" for i in range(n_points)] + [f"y_{i}" for i in range(n_points)]


def read_landmarks_csv(path: str | Path, allow_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Read a landmarks CSV. Returns (frames (F,) int, points (F, n, 2) float64).

    Raises FaceMapError naming the file (and line) for a malformed file, and for
    NaN/empty coordinates unless ``allow_missing``.
    """
    p = Path(path)
    lines = [ln for ln in read_text(p, "landmarks file").splitlines() if ln.strip()]
    header = [h.strip() for h in lines[0].split(",")]
    xs = [h for h in header if h.startswith("x_")]
    n = len(xs)
    if n == 0 or "frame" not in header:
        raise FaceMapError("not a landmarks CSV: the header needs 'frame', 'x_0'.. and 'y_0'.. columns", p, 1)
    try:
        x_cols = [header.index(f"x_{i}") for i in range(n)]
        y_cols = [header.index(f"y_{i}") for i in range(n)]
    except ValueError as e:
        raise FaceMapError(f"landmarks CSV header is missing a column ({e})", p, 1) from None
    f_col = header.index("frame")
    if len(lines) < 2:
        raise FaceMapError("landmarks file has a header but no frames", p)
    try:
        arr = np.genfromtxt(io.StringIO("\n".join(lines[1:])), delimiter=",", dtype=np.float64,
                            invalid_raise=True, filling_values=np.nan)
    except ValueError as e:
        raise FaceMapError(f"malformed landmarks row ({e})", p) from None
    arr = np.atleast_2d(arr)
    if arr.shape[1] != len(header):
        raise FaceMapError(f"rows have {arr.shape[1]} fields but the header has {len(header)}", p, 2)
    frames_f = arr[:, f_col]
    if np.isnan(frames_f).any():
        bad = int(np.nonzero(np.isnan(frames_f))[0][0])
        raise FaceMapError("missing frame number", p, bad + 2)
    frames = frames_f.astype(np.int64)
    if np.any(np.diff(frames) <= 0):
        bad = int(np.nonzero(np.diff(frames) <= 0)[0][0]) + 1
        raise FaceMapError(f"frame numbers must increase (frame {frames[bad]} after {frames[bad - 1]})", p, bad + 2)
    pts = np.stack([arr[:, x_cols], arr[:, y_cols]], axis=-1)
    if not allow_missing:
        bad_rows = np.nonzero(~np.isfinite(pts).all(axis=(1, 2)))[0]
        if len(bad_rows):
            r = int(bad_rows[0])
            raise FaceMapError(f"NaN or empty landmark coordinates in frame {frames[r]} "
                               f"({len(bad_rows)} frame(s) affected)", p, r + 2)
    return frames, pts


def format_landmarks_csv(frames: np.ndarray, points: np.ndarray, decimals: int = 2) -> str:
    frames = np.asarray(frames)
    pts = np.asarray(points, dtype=np.float64)
    n = pts.shape[1]
    out = io.StringIO()
    out.write(",".join(landmarks_header(n)) + "\n")
    fmt = f"{{:.{decimals}f}}"
    for f, p in zip(frames, pts):
        vals = np.concatenate([p[:, 0], p[:, 1]])
        out.write(str(int(f)) + "," + ",".join("" if not np.isfinite(v) else fmt.format(v) for v in vals) + "\n")
    return out.getvalue()


def write_landmarks_csv(path: str | Path, frames: np.ndarray, points: np.ndarray, decimals: int = 2) -> None:
    write_text_atomic(path, format_landmarks_csv(frames, points, decimals))
