"""FaceMap landmarks JSON: ``{"format": "facemap-landmarks", "version": 1, "n_points": N, "frames": [{"frame": 0,
"points": [[x, y], ...]}, {"frame": 1, "points": null}, ...]}``, frames increasing, one per line when written."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FaceMapError
from .files import read_text, write_text_atomic
from .landmark_set import LandmarkSet

JSON_FORMAT = "facemap-landmarks"
JSON_VERSION = 1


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


def write_landmarks_json(path: str | Path, landmarks: LandmarkSet, **meta: Any) -> None:
    write_text_atomic(path, format_landmarks_json(landmarks, **meta))


__all__ = ["format_landmarks_json", "parse_landmarks_json", "read_landmarks_json", "write_landmarks_json",
           "JSON_FORMAT", "JSON_VERSION"]
