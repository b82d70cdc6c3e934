"""Action labels: which frames of a training take show which action (§2).

JSON, ``{"format": "facemap-labels", "version": 1, "actions": {"smile": [[120, 160], ...], ...}}``.
Ranges are inclusive frame numbers. ``"neutral"`` may list neutral ranges too.
An action may be absent or have no ranges (partial labels); the builder reports it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .actions import ACTIONS
from .errors import FaceMapError
from .fileio import write_text_atomic

FORMAT = "facemap-labels"
VERSION = 1


def validate_labels(d: object, source: str | Path = "<labels>") -> dict[str, list[tuple[int, int]]]:
    """Check a parsed labels document; return ``{name: [(start, end), ...]}`` (neutral included)."""
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise FaceMapError(f"not a labels file (needs \"format\": \"{FORMAT}\")", source)
    if d.get("version") != VERSION:
        raise FaceMapError(f"unsupported labels version {d.get('version')!r}", source)
    acts = d.get("actions")
    if not isinstance(acts, dict) or not acts:
        raise FaceMapError("labels are empty: no actions are labelled", source)
    out: dict[str, list[tuple[int, int]]] = {}
    unknown = [a for a in acts if a not in ACTIONS and a != "neutral"]
    if unknown:
        raise FaceMapError(f"unknown action(s) {unknown}; known actions are {list(ACTIONS)} and 'neutral'", source)
    for name, ranges in acts.items():
        if not isinstance(ranges, list):
            raise FaceMapError(f"{name}: ranges must be a list of [start, end] pairs", source)
        clean = []
        for r in ranges:
            if not (isinstance(r, list) and len(r) == 2 and all(isinstance(v, int) for v in r)):
                raise FaceMapError(f"{name}: range {r!r} is not a [start, end] pair of frame numbers", source)
            if r[1] < r[0] or r[0] < 0:
                raise FaceMapError(f"{name}: range {r} runs backwards or is negative", source)
            clean.append((r[0], r[1]))
        clean.sort()
        for a, b in zip(clean, clean[1:]):
            if b[0] <= a[1]:
                raise FaceMapError(f"{name}: ranges {list(a)} and {list(b)} overlap", source)
        out[name] = clean
    if not any(out.get(a) for a in ACTIONS):
        raise FaceMapError("labels are empty: no action has any frames", source)
    return out


def read_labels(path: str | Path) -> dict[str, list[tuple[int, int]]]:
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except OSError as e:
        raise FaceMapError(f"cannot read labels: {e}", p) from None
    except json.JSONDecodeError as e:
        raise FaceMapError(f"invalid JSON: {e.msg}", p, e.lineno) from None
    return validate_labels(d, p)


def write_labels(path: str | Path, labels: dict[str, list[tuple[int, int]]], **meta: object) -> None:
    d = {"format": FORMAT, "version": VERSION, **meta,
         "actions": {k: [[int(a), int(b)] for a, b in v] for k, v in labels.items()}}
    write_text_atomic(path, json.dumps(d, indent=1))


def frames_mask(labels: dict[str, list[tuple[int, int]]], name: str, frames: np.ndarray) -> np.ndarray:
    """Boolean mask over ``frames`` of those inside ``name``'s ranges."""
    m = np.zeros(len(frames), dtype=bool)
    for a, b in labels.get(name, []):
        m |= (frames >= a) & (frames <= b)
    return m
