"""Landmark files in every format FaceMap reads and writes, as one ``LandmarkSet``: FaceMap and OpenFace 2 CSV
(``landmark_csv``), iBUG ``.pts`` files and folders (``landmark_pts``) and FaceMap JSON (``landmark_json``), chosen by
the extension, then by the content (docs/notes/annotation.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FaceMapError
from .landmark_csv import read_csv_landmarks
from .landmark_json import read_landmarks_json, write_landmarks_json
from .landmark_pts import read_pts_files, write_pts, write_pts_folder
from .landmark_set import LandmarkSet
from .landmarks import write_landmarks_csv


def _check_missing(ls: LandmarkSet, allow_missing: bool) -> None:
    if allow_missing or not ls.missing.any():
        return
    i = int(np.argmax(ls.missing))
    path, line = ls.location(i)
    raise FaceMapError(f"frame {ls.frames[i]} has no landmarks (NaN or empty), and missing frames are not "
                       f"allowed here ({int(ls.missing.sum())} frame(s) affected)", path, line)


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
    """Read landmarks in any supported format (docs/notes/annotation.md).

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
            ls = read_csv_landmarks(p, frame_base, min_confidence)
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


__all__ = ["read_landmarks", "write_landmarks"]
