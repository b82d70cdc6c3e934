"""Landmark CSVs in the FaceMap layout (``frame,x_0..x_{n-1},y_0..y_{n-1}``; a row with every coordinate empty
is a frame without a face) and OpenFace 2 output (1-based frames; docs/notes/annotation.md)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ..errors import FaceMapError
from .files import read_text
from .landmark_set import LandmarkSet
from .landmarks import read_landmarks_csv

OPENFACE_MARKERS = ("face_id", "timestamp", "confidence", "success")

_XY_COL = re.compile(r"^([xy])_(\d+)$")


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
    """The FaceMap CSV layout (``landmarks.read_landmarks_csv``), with errors naming the line of each bad row."""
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
    """An OpenFace 2 CSV (docs/notes/annotation.md). ``frame_base``: the file's number for video frame 0."""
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


def read_csv_landmarks(path: str | Path, frame_base: int | None = None,
                       min_confidence: float | None = None) -> LandmarkSet:
    """A landmarks CSV in either layout: OpenFace 2 when the header has any of ``OPENFACE_MARKERS``, else FaceMap.
    ``frame_base``: the file's number for video frame 0 (default 1 for OpenFace, 0 for FaceMap)."""
    p = Path(path)
    _, rows = _csv_lines(p)
    header = [h.strip() for h in rows[0][1].split(",")]
    if _is_openface_header(header):
        return read_openface_csv(p, min_confidence, frame_base=1 if frame_base is None else frame_base)
    ls = read_facemap_csv(p, allow_missing=True)
    if frame_base:
        ls = LandmarkSet(ls.frames - frame_base, ls.points, ls.source, ls.lines)
    return ls


__all__ = ["format_openface_csv", "read_csv_landmarks", "read_facemap_csv", "read_openface_csv", "OPENFACE_MARKERS"]
