"""iBUG / 300-W ``.pts`` files: ``version: 1``, ``n_points: N``, ``{``, N lines ``x y``, ``}``, one frame per file;
a folder of them is a sequence numbered by the digits at the end of each name (docs/notes/annotation.md)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ..errors import FaceMapError
from .files import read_text, write_text_atomic
from .landmark_set import LandmarkSet

PTS_NAME = "frame_{:06d}.pts"

_TRAILING_DIGITS = re.compile(r"(\d+)$")


def _number(tok: str, path: Path, line: int, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise FaceMapError(f"malformed .pts file: {what} is not a number ({tok!r})", path, line) from None
    if not math.isfinite(v):
        raise FaceMapError(f"malformed .pts file: {what} is {tok!r}; .pts files cannot hold missing points", path, line)
    return v


def parse_pts(text: str, path: str | Path = "<pts>") -> np.ndarray:
    """Parse the text of an iBUG ``.pts`` file; (n, 2) float64."""
    p = Path(path)
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise FaceMapError("malformed .pts file: it is empty", p, 1)
    head = lines[0].strip().split(":")
    if len(head) != 2 or head[0].strip().lower() != "version":
        raise FaceMapError(f"malformed .pts file: bad header, expected 'version: 1', got {lines[0].strip()!r}", p, 1)
    if len(lines) < 2:
        raise FaceMapError("malformed .pts file: bad header, no 'n_points: N' line", p, 2)
    head = lines[1].strip().split(":")
    if len(head) != 2 or head[0].strip().lower() != "n_points":
        raise FaceMapError(f"malformed .pts file: bad header, expected 'n_points: N', got {lines[1].strip()!r}", p, 2)
    try:
        n = int(head[1].strip())
    except ValueError:
        raise FaceMapError(f"malformed .pts file: bad header, n_points {head[1].strip()!r} is not a whole number",
                           p, 2) from None
    if n <= 0:
        raise FaceMapError(f"malformed .pts file: bad header, n_points is {n}", p, 2)
    if len(lines) < 3 or lines[2].strip() != "{":
        raise FaceMapError("malformed .pts file: bad header, expected '{' on the line after n_points", p, 3)
    pts = np.empty((n, 2))
    k = 0
    ln = 3
    for ln in range(4, len(lines) + 1):
        s = lines[ln - 1].strip()
        if s == "}":
            break
        if k >= n:
            raise FaceMapError(f"malformed .pts file: wrong point count, more than the {n} points its header says "
                               f"(expected '}}')", p, ln)
        toks = s.split()
        if len(toks) != 2:
            raise FaceMapError(f"malformed .pts file: point {k} should be 'x y', got {s!r}", p, ln)
        pts[k] = (_number(toks[0], p, ln, f"x of point {k}"), _number(toks[1], p, ln, f"y of point {k}"))
        k += 1
    else:
        raise FaceMapError(f"malformed .pts file: no closing '}}' (read {k} of {n} points)", p, len(lines))
    if k != n:
        raise FaceMapError(f"malformed .pts file: wrong point count, the header says {n} points but there are {k}",
                           p, ln)
    for extra in range(ln + 1, len(lines) + 1):
        if lines[extra - 1].strip():
            raise FaceMapError("malformed .pts file: text after the closing '}'", p, extra)
    return pts


def read_pts(path: str | Path) -> np.ndarray:
    """One iBUG ``.pts`` file; (n, 2) float64."""
    p = Path(path)
    return parse_pts(read_text(p, ".pts file", allow_empty=True), p)


def format_pts(points: np.ndarray, decimals: int = 3) -> str:
    pts = np.asarray(points, dtype=np.float64)
    if not np.isfinite(pts).all():
        raise ValueError(".pts files cannot hold missing points")
    body = "\n".join(f"{x:.{decimals}f} {y:.{decimals}f}" for x, y in pts)
    return f"version: 1\nn_points: {len(pts)}\n{{\n{body}\n}}\n"


def write_pts(path: str | Path, points: np.ndarray, decimals: int = 3) -> None:
    write_text_atomic(path, format_pts(points, decimals))


def pts_frame_number(path: str | Path, frame_base: int = 0) -> int | None:
    """The frame number in a ``.pts`` file's name (its trailing digits minus ``frame_base``), or None."""
    m = _TRAILING_DIGITS.search(Path(path).stem)
    return None if m is None else int(m.group(1)) - frame_base


def read_pts_files(files: list[Path], frame_base: int = 0, source: str | Path | None = None) -> LandmarkSet:
    """A sequence of ``.pts`` files, numbered by the digits at the end of their names."""
    if not files:
        raise FaceMapError("no .pts files found", source)
    numbered: list[tuple[int, Path]] = []
    for f in files:
        num = pts_frame_number(f, frame_base)
        if num is None:
            if len(files) == 1:
                num = 0
            else:
                raise FaceMapError("cannot tell this .pts file's frame number: its name must end in the frame "
                                   "number (e.g. frame_000123.pts)", f)
        if num < 0:
            raise FaceMapError(f"frame number {num} is negative (frame_base {frame_base})", f)
        numbered.append((num, f))
    numbered.sort()
    for (a, fa), (b, fb) in zip(numbered, numbered[1:]):
        if a == b:
            raise FaceMapError(f"two .pts files for frame {a}: {fa.name} and {fb.name}", fb)
    arrays = [read_pts(f) for _, f in numbered]
    n = len(arrays[0])
    for (_, f), pts in zip(numbered, arrays):
        if len(pts) != n:
            raise FaceMapError(f"wrong point count: this file has {len(pts)} points but {numbered[0][1].name} has {n}",
                               f, 2)
    src = str(source) if source is not None else str(numbered[0][1])
    return LandmarkSet(np.array([k for k, _ in numbered]), np.stack(arrays), src,
                       lines=np.full(len(numbered), 4), files=[str(f) for _, f in numbered])


def write_pts_folder(folder: str | Path, landmarks: LandmarkSet, name: str = PTS_NAME) -> list[Path]:
    """One ``.pts`` file per frame with landmarks (missing frames get no file). Creates the folder."""
    d = Path(folder)
    if d.exists() and not d.is_dir():
        raise FaceMapError("cannot write .pts files here: it is a file, not a folder", d)
    parent = d.parent if str(d.parent) else Path(".")
    if not parent.is_dir():
        raise FaceMapError("cannot write here: the folder does not exist", parent)
    d.mkdir(exist_ok=True)
    out = []
    for f, pts, miss in zip(landmarks.frames, landmarks.points, landmarks.missing):
        if miss:
            continue
        p = d / name.format(int(f))
        write_pts(p, pts)
        out.append(p)
    return out


__all__ = ["format_pts", "parse_pts", "pts_frame_number", "read_pts", "read_pts_files", "write_pts",
           "write_pts_folder", "PTS_NAME"]
