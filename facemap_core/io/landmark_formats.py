"""Landmark files in every format FaceMap reads and writes, as one ``LandmarkSet``.

Formats (chosen by ``read_landmarks`` from the extension, then from the content):

``.csv``, FaceMap layout
    ``frame,x_0..x_{n-1},y_0..y_{n-1}`` (see ``landmarks_io``; the layout of
    ``shared/data/README.md``). ``frame`` is the 0-based video frame. A frame
    without a face is a row whose coordinates are all empty (or ``nan``).
``.csv``, OpenFace 2 (``FeatureExtraction`` / ``FaceLandmarkVidMulti`` output)
    Recognised by any of the columns ``face_id``, ``timestamp``, ``confidence``,
    ``success``. The ``x_i`` / ``y_i`` columns are picked from among the others
    (``eye_lmk_x_*`` and the 3D ``X_i`` columns are ignored); spaces after the
    commas are allowed. OpenFace's ``frame`` is 1-based, so frame ``k`` becomes
    FaceMap frame ``k - 1``. Rows with ``success`` 0 (or ``confidence`` below
    ``min_confidence``, if given) become missing frames. Where several faces
    were tracked, the lowest ``face_id`` is kept.
``.pts``, iBUG / 300-W
    One file per frame: ``version: 1``, ``n_points: N``, ``{``, N lines ``x y``,
    ``}``. A folder of ``.pts`` files is a sequence: a file's frame number is
    the run of digits at the end of its name (``frame_000123.pts`` is frame
    123, ``img7.pts`` frame 7), minus ``frame_base`` (default 0: the number is
    the 0-based video frame). A single ``.pts`` file whose name has no digits is
    frame 0. Frames with no file are missing. Coordinates are read as they
    stand (no 1-based pixel shift).
``.json``, FaceMap landmarks JSON
    ``{"format": "facemap-landmarks", "version": 1, "n_points": N,
    "frames": [{"frame": 0, "points": [[x, y], ...]}, {"frame": 1, "points": null}, ...]}``
    with frames in increasing order; ``"points": null`` marks a missing frame.
    Optional extra keys (``"source"``, ``"scheme"``, ...) are kept out of the way.

Frame numbers are always 0-based video frame indices, strictly increasing.
A ``LandmarkSet`` holds only the frames its file mentions; ``reindex`` puts it
on the full range ``0..F-1`` with the gaps as explicit missing frames (NaN).
Within a frame the points are all present or all missing: a frame with NaN for
some points only is an error, and ``allow_missing=False`` makes any missing
frame an error. Every error is a ``FaceMapError`` naming the file and line.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FaceMapError
from .files import read_text, write_text_atomic
from .landmarks import read_landmarks_csv, write_landmarks_csv

JSON_FORMAT = "facemap-landmarks"
JSON_VERSION = 1
OPENFACE_MARKERS = ("face_id", "timestamp", "confidence", "success")
PTS_NAME = "frame_{:06d}.pts"

_TRAILING_DIGITS = re.compile(r"(\d+)$")
_XY_COL = re.compile(r"^([xy])_(\d+)$")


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


# ----------------------------------------------------------------------------------------------- checks


def _check_nan(frames: np.ndarray, points: np.ndarray, allow_missing: bool, path: str | None,
               lines: np.ndarray | None) -> None:
    """NaN is allowed only as a whole missing frame, and only if ``allow_missing``."""
    finite = np.isfinite(points).all(axis=2)
    partial = finite.any(axis=1) & ~finite.all(axis=1)
    if partial.any():
        i = int(np.argmax(partial))
        bad = np.nonzero(~finite[i])[0]
        raise FaceMapError(f"frame {frames[i]} has NaN or empty coordinates for point(s) {bad[:8].tolist()} "
                           f"but not for the others: a frame's points must be all present or all missing",
                           path, None if lines is None else int(lines[i]))
    if not allow_missing and not finite.all():
        i = int(np.argmax(~finite.all(axis=1)))
        raise FaceMapError(f"frame {frames[i]} has no landmarks (NaN or empty), and missing frames are not "
                           f"allowed here ({int((~finite.all(axis=1)).sum())} frame(s) affected)",
                           path, None if lines is None else int(lines[i]))


def _check_missing(ls: LandmarkSet, allow_missing: bool) -> None:
    if allow_missing or not ls.missing.any():
        return
    i = int(np.argmax(ls.missing))
    path, line = ls.location(i)
    raise FaceMapError(f"frame {ls.frames[i]} has no landmarks (NaN or empty), and missing frames are not "
                       f"allowed here ({int(ls.missing.sum())} frame(s) affected)", path, line)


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


# ----------------------------------------------------------------------------------------------- .pts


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
    for (_, f), a in zip(numbered, arrays):
        if len(a) != n:
            raise FaceMapError(f"wrong point count: this file has {len(a)} points but {numbered[0][1].name} has {n}",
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


# ----------------------------------------------------------------------------------------------- CSV


def _csv_lines(path: Path) -> tuple[str, list[tuple[int, str]]]:
    """(text, [(1-based line number, line)] of the non-blank lines)."""
    text = read_text(path, "landmarks file")
    return text, [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip()]


def _xy_columns(header: list[str], path: Path, line: int) -> tuple[list[int], list[int]]:
    xs: dict[int, int] = {}
    ys: dict[int, int] = {}
    for c, h in enumerate(header):
        m = _XY_COL.match(h)
        if m:
            (xs if m.group(1) == "x" else ys)[int(m.group(2))] = c
    if "frame" not in header or not xs:
        raise FaceMapError("not a landmarks CSV: the header needs 'frame', 'x_0'.. and 'y_0'.. columns", path, line)
    n = max(max(xs), max(ys, default=-1)) + 1
    missing = [f"x_{i}" for i in range(n) if i not in xs] + [f"y_{i}" for i in range(n) if i not in ys]
    if missing:
        raise FaceMapError(f"landmarks CSV header is missing column(s) {', '.join(missing[:6])}"
                           f"{' ...' if len(missing) > 6 else ''} (it has x_/y_ columns up to {n - 1})", path, line)
    return [xs[i] for i in range(n)], [ys[i] for i in range(n)]


def _is_empty_value(tok: str) -> bool:
    return tok.strip().lower() in ("", "nan")


def read_facemap_csv(path: str | Path, allow_missing: bool = True) -> LandmarkSet:
    """The FaceMap CSV layout (``landmarks_io``), with errors naming the line of each bad row."""
    p = Path(path)
    _, rows = _csv_lines(p)
    header_line, header_text = rows[0]
    header = [h.strip() for h in header_text.split(",")]
    x_cols, y_cols = _xy_columns(header, p, header_line)
    for ln, text in rows[1:]:
        n_fields = text.count(",") + 1
        if n_fields != len(header):
            raise FaceMapError(f"row has {n_fields} fields but the header has {len(header)} columns", p, ln)
    frames, pts = read_landmarks_csv(p, allow_missing=True)
    lines = np.array([ln for ln, _ in rows[1:]], dtype=np.int64)
    # NaN coordinates come from empty fields, 'nan', or text that is not a number: find the last kind.
    bad_rows = np.nonzero(~np.isfinite(pts).all(axis=(1, 2)))[0]
    for r in bad_rows:
        toks = rows[1 + r][1].split(",")
        for c in x_cols + y_cols:
            if not _is_empty_value(toks[c]):
                try:
                    float(toks[c])
                except ValueError:
                    raise FaceMapError(f"column {header[c]} is not a number ({toks[c].strip()!r})", p,
                                       int(lines[r])) from None
    _check_nan(frames, pts, allow_missing, str(p), lines)
    return LandmarkSet(frames, pts, str(p), lines)


def read_openface_csv(path: str | Path, min_confidence: float | None = None, face_id: int | None = None,
                      frame_base: int = 1) -> LandmarkSet:
    """An OpenFace 2 CSV (see the module docstring). ``frame_base``: the file's number for video frame 0."""
    p = Path(path)
    _, rows = _csv_lines(p)
    header_line, header_text = rows[0]
    header = [h.strip() for h in header_text.split(",")]
    x_cols, y_cols = _xy_columns(header, p, header_line)
    col = {h: i for i, h in enumerate(header)}
    f_col = col["frame"]
    s_col = col.get("success")
    c_col = col.get("confidence")
    id_col = col.get("face_id")
    parsed: list[tuple[int, int, int, np.ndarray | None]] = []  # (face_id, frame, line, points)
    for ln, text in rows[1:]:
        toks = text.split(",")
        if len(toks) != len(header):
            raise FaceMapError(f"row has {len(toks)} fields but the header has {len(header)} columns", p, ln)

        def num(c: int, ln: int = ln, toks: list[str] = toks) -> float:
            try:
                return float(toks[c])
            except ValueError:
                raise FaceMapError(f"column {header[c]} is not a number ({toks[c].strip()!r})", p, ln) from None

        fr = num(f_col)
        if not math.isfinite(fr) or fr != int(fr):
            raise FaceMapError(f"frame number {toks[f_col].strip()!r} is not a whole number", p, ln)
        frame = int(fr) - frame_base
        if frame < 0:
            raise FaceMapError(f"frame number {int(fr)} is below the first frame ({frame_base}: OpenFace counts "
                               f"frames from 1)", p, ln)
        fid = int(num(id_col)) if id_col is not None else 0
        ok = True
        if s_col is not None and num(s_col) == 0:
            ok = False
        if min_confidence is not None and c_col is not None and num(c_col) < min_confidence:
            ok = False
        pts = None
        if ok:
            vals = [toks[c] for c in x_cols + y_cols]
            if all(_is_empty_value(v) for v in vals):
                pts = None
            else:
                arr = np.array([num(c) for c in x_cols + y_cols])
                if not np.isfinite(arr).all():
                    raise FaceMapError("NaN landmark coordinates in a frame that OpenFace marked as a success",
                                       p, ln)
                n = len(x_cols)
                pts = np.stack([arr[:n], arr[n:]], axis=1)
        parsed.append((fid, frame, ln, pts))
    if not parsed:
        raise FaceMapError("landmarks file has a header but no frames", p)
    keep_id = min(r[0] for r in parsed) if face_id is None else face_id
    sel = [r for r in parsed if r[0] == keep_id]
    if not sel:
        raise FaceMapError(f"no rows for face_id {face_id}", p)
    sel.sort(key=lambda r: (r[1], r[2]))
    for a, b in zip(sel, sel[1:]):
        if a[1] == b[1]:
            raise FaceMapError(f"frame {b[1] + frame_base} appears twice for face {keep_id}", p, b[2])
    n = len(x_cols)
    pts = np.full((len(sel), n, 2), np.nan)
    for i, r in enumerate(sel):
        if r[3] is not None:
            pts[i] = r[3]
    return LandmarkSet(np.array([r[1] for r in sel]), pts, str(p), np.array([r[2] for r in sel]))


def _is_openface_header(header: list[str]) -> bool:
    return any(m in header for m in OPENFACE_MARKERS)


def format_openface_csv(landmarks: LandmarkSet, fps: float = 25.0) -> str:
    """An OpenFace-2-style CSV (1-based frames, success/confidence columns) — mainly for tests and interchange."""
    n = landmarks.n_points
    cols = ["frame", "face_id", "timestamp", "confidence", "success"]
    cols += [f"x_{i}" for i in range(n)] + [f"y_{i}" for i in range(n)]
    out = [", ".join(cols)]
    for f, pts, miss in zip(landmarks.frames, landmarks.points, landmarks.missing):
        xy = np.zeros((n, 2)) if miss else pts
        vals = [str(int(f) + 1), "0", f"{f / fps:.3f}", "0.0" if miss else "0.98", "0" if miss else "1"]
        vals += [f"{v:.3f}" for v in xy[:, 0]] + [f"{v:.3f}" for v in xy[:, 1]]
        out.append(", ".join(vals))
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------------------------- JSON


def _json_frame_lines(text: str) -> list[int]:
    """1-based line of each ``"frame":`` key, in order."""
    starts = [m.start() for m in re.finditer(r'"frame"\s*:', text)]
    line_starts = np.cumsum([0] + [len(s) + 1 for s in text.split("\n")])
    return [int(np.searchsorted(line_starts, s, side="right")) for s in starts]


def parse_landmarks_json(text: str, path: str | Path = "<json>") -> LandmarkSet:
    p = Path(path)
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise FaceMapError(f"invalid JSON: {e.msg}", p, e.lineno) from None
    if not isinstance(d, dict) or d.get("format") != JSON_FORMAT:
        raise FaceMapError(f"not a landmarks JSON file (needs \"format\": \"{JSON_FORMAT}\")", p, 1)
    if d.get("version") != JSON_VERSION:
        raise FaceMapError(f"unsupported landmarks JSON version {d.get('version')!r} (this FaceMap reads "
                           f"version {JSON_VERSION})", p, 1)
    n = d.get("n_points")
    if not isinstance(n, int) or n <= 0:
        raise FaceMapError(f"\"n_points\" must be a positive whole number, got {n!r}", p, 1)
    frames = d.get("frames")
    if not isinstance(frames, list):
        raise FaceMapError("\"frames\" must be a list of {\"frame\": k, \"points\": [[x, y], ...]}", p, 1)
    flines = _json_frame_lines(text)
    nums = np.zeros(len(frames), dtype=np.int64)
    pts = np.full((len(frames), n, 2), np.nan)
    lines = np.zeros(len(frames), dtype=np.int64)
    for i, fr in enumerate(frames):
        ln = flines[i] if i < len(flines) else None
        lines[i] = ln or 0
        if not isinstance(fr, dict) or not isinstance(fr.get("frame"), int) or isinstance(fr.get("frame"), bool):
            raise FaceMapError(f"frames[{i}] needs a whole-number \"frame\"", p, ln)
        nums[i] = fr["frame"]
        if nums[i] < 0:
            raise FaceMapError(f"frame number {nums[i]} is negative", p, ln)
        if i and nums[i] <= nums[i - 1]:
            raise FaceMapError(f"frame numbers must increase (frame {nums[i]} after {nums[i - 1]})", p, ln)
        q = fr.get("points")
        if q is None:
            continue
        try:
            a = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError):
            raise FaceMapError(f"frame {nums[i]}: \"points\" must be a list of [x, y] numbers or null", p, ln) from None
        if a.shape != (n, 2):
            raise FaceMapError(f"frame {nums[i]}: wrong point count, expected {n} [x, y] pairs, got shape "
                               f"{list(a.shape)}", p, ln)
        if not np.isfinite(a).all():
            raise FaceMapError(f"frame {nums[i]}: NaN in points (use \"points\": null for a missing frame)", p, ln)
        pts[i] = a
    return LandmarkSet(nums, pts, str(p), lines)


def read_landmarks_json(path: str | Path) -> LandmarkSet:
    p = Path(path)
    return parse_landmarks_json(read_text(p, "landmarks file", allow_empty=True), p)


def format_landmarks_json(landmarks: LandmarkSet, decimals: int = 3, **meta: object) -> str:
    """One frame per line, so that error messages' line numbers are easy to follow."""
    head = {"format": JSON_FORMAT, "version": JSON_VERSION, "n_points": landmarks.n_points, **meta}
    parts = ["{"] + [f" {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()] + [' "frames": [']
    rows = []
    for f, pts, miss in zip(landmarks.frames, landmarks.points, landmarks.missing):
        if miss:
            q = "null"
        else:
            q = "[" + ",".join(f"[{round(float(x), decimals)},{round(float(y), decimals)}]" for x, y in pts) + "]"
        rows.append(f'  {{"frame": {int(f)}, "points": {q}}}')
    parts.append(",\n".join(rows))
    parts += [" ]", "}"]
    return "\n".join(parts) + "\n"


def write_landmarks_json(path: str | Path, landmarks: LandmarkSet, **meta: object) -> None:
    write_text_atomic(path, format_landmarks_json(landmarks, **meta))


# ----------------------------------------------------------------------------------------------- dispatch


def _sniff(path: Path) -> str:
    try:
        with path.open("r", errors="replace") as fh:
            head = fh.read(256).lstrip()
    except OSError as e:
        raise FaceMapError(f"cannot read landmarks file: {e}", path) from None
    if head.startswith("{"):
        return "json"
    if head.lower().startswith("version"):
        return "pts"
    return "csv"


def read_landmarks(path: str | Path, n_points: int | None = None, allow_missing: bool = True,
                   frame_base: int | None = None, min_confidence: float | None = None) -> LandmarkSet:
    """Read landmarks in any supported format (see the module docstring).

    A folder is read as a sequence of ``.pts`` files; otherwise the extension
    (``.csv``, ``.pts``, ``.json``) decides, or for other extensions the content.
    ``n_points``: the number of points expected (a FaceMapError otherwise).
    ``frame_base``: the file's number for video frame 0 (default 1 for OpenFace
    CSVs, 0 for everything else). Returns the frames the file has; call
    ``.reindex(n_frames)`` to cover a whole video.
    """
    p = Path(path)
    if not p.exists():
        raise FaceMapError("no such landmarks file or folder", p)
    if p.is_dir():
        files = sorted(q for q in p.iterdir() if q.suffix.lower() == ".pts" and q.is_file())
        if not files:
            raise FaceMapError("this folder has no .pts files", p)
        ls = read_pts_files(files, frame_base or 0, p)
    else:
        ext = p.suffix.lower()
        kind = {".csv": "csv", ".pts": "pts", ".json": "json"}.get(ext) or _sniff(p)
        if kind == "pts":
            ls = read_pts_files([p], frame_base or 0)
        elif kind == "json":
            ls = read_landmarks_json(p)
        else:
            _, rows = _csv_lines(p)
            header = [h.strip() for h in rows[0][1].split(",")]
            if _is_openface_header(header):
                ls = read_openface_csv(p, min_confidence, frame_base=1 if frame_base is None else frame_base)
            else:
                ls = read_facemap_csv(p, allow_missing=True)
                if frame_base:
                    ls = LandmarkSet(ls.frames - frame_base, ls.points, ls.source, ls.lines)
    _check_missing(ls, allow_missing)
    if n_points is not None and ls.n_points != n_points:
        path0, _ = ls.location(0) if len(ls) else (str(p), None)
        raise FaceMapError(f"wrong point count: expected {n_points} landmarks per frame, the file has {ls.n_points}",
                           path0)
    if not ls.present.any():
        raise FaceMapError("no frame has landmarks", p)
    return ls


def write_landmarks(path: str | Path, landmarks: LandmarkSet) -> None:
    """Write by extension: ``.csv`` (FaceMap layout), ``.json``, ``.pts`` (a single frame), or a
    folder (a path with no extension, or an existing folder) of ``frame_NNNNNN.pts`` files."""
    p = Path(path)
    ext = p.suffix.lower()
    if p.is_dir() or ext == "":
        write_pts_folder(p, landmarks)
    elif ext == ".csv":
        write_landmarks_csv(p, landmarks.frames, landmarks.points)
    elif ext == ".json":
        write_landmarks_json(p, landmarks)
    elif ext == ".pts":
        present = landmarks.present_only()
        if present.n_frames != 1:
            raise FaceMapError(f"a .pts file holds one frame but there are {present.n_frames}: give a folder "
                               f"instead", p)
        write_pts(p, present.points[0])
    else:
        raise FaceMapError("unknown landmarks format: use .csv, .json, .pts or a folder for .pts files", p)
