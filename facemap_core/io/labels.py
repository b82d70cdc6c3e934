"""Action labels: which frames of a training take show which action (§2).

JSON, ``{"format": "facemap-labels", "version": 1, "actions": {"smile": [[120, 160], ...], ...}}``.
Ranges are inclusive frame numbers. ``"neutral"`` may list neutral ranges too.
An action may be absent or have no ranges (partial labels); the builder reports it.
Known actions: the built-in ones (``actions.DEFAULT_ACTIONS``) and any a user's actions file
or a model defines (``known=``).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from ..actions import known_actions
from ..errors import FaceMapError
from .files import read_text, write_text_atomic

FORMAT = "facemap-labels"
VERSION = 1


def _line_at(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def _key_span(text: str | None, key: str, start: int = 0) -> tuple[int, int] | None:
    """(start, end) offsets of the JSON key ``"key":`` in ``text`` (searching from ``start``), or None."""
    if text is None:
        return None
    m = re.compile(r'"' + re.escape(key) + r'"\s*:').search(text, start)
    return (m.start(), m.end()) if m else None


def _key_line(text: str | None, key: str) -> int | None:
    span = _key_span(text, key)
    return None if span is None or text is None else _line_at(text, span[0])


def _range_line(text: str | None, name: str, r: object) -> int | None:
    """Line of range ``r`` (e.g. ``[10, 20]``) within action ``name``'s list, else of the action's key."""
    if text is None:
        return None
    acts = _key_span(text, "actions")
    span = _key_span(text, name, acts[1] if acts else 0)
    if span is None:
        return None
    if isinstance(r, list) and r and all(isinstance(v, int | float | str) for v in r):
        inner = r"\s*,\s*".join(re.escape(json.dumps(v)) for v in r)
        m = re.compile(r"\[\s*" + inner + r"\s*\]").search(text, span[1])
        nxt = re.compile(r'"[^"]*"\s*:').search(text, span[1])
        if m and (nxt is None or m.start() < nxt.start()):
            return _line_at(text, m.start())
    return _line_at(text, span[0])


def validate_labels(d: object, source: str | Path = "<labels>", text: str | None = None,
                    known: tuple[str, ...] | list[str] = (), require_action: bool = True
                    ) -> dict[str, list[tuple[int, int]]]:
    """Check a parsed labels document; return ``{name: [(start, end), ...]}`` (neutral included).

    ``text``: the JSON text ``d`` was parsed from; when given, errors name the line
    (of the unknown action's key, or of the offending range). ``known``: actions beyond the
    built-in ones that are accepted (a user's actions file, a model's actions). ``require_action``:
    labels with neutral frames alone are an error (a build accepts them: a neutral clip).
    """
    names = known_actions(tuple(known))
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise FaceMapError(f"not a labels file (needs \"format\": \"{FORMAT}\")", source, _key_line(text, "format"))
    if d.get("version") != VERSION:
        raise FaceMapError(f"unsupported labels version {d.get('version')!r}", source, _key_line(text, "version"))
    acts = d.get("actions")
    if not isinstance(acts, dict) or not acts:
        raise FaceMapError("labels are empty: no actions are labelled", source, _key_line(text, "actions"))
    out: dict[str, list[tuple[int, int]]] = {}
    unknown = [a for a in acts if a not in names and a != "neutral"]
    if unknown:
        hint = " (define other actions in an actions file: facemap build --actions FILE)"
        raise FaceMapError(f"unknown action(s) {unknown}; known actions are {list(names)} and 'neutral'{hint}", source,
                           _range_line(text, unknown[0], None))
    for name, ranges in acts.items():
        if not isinstance(ranges, list):
            raise FaceMapError(f"{name}: ranges must be a list of [start, end] pairs", source,
                               _range_line(text, name, None))
        clean = []
        for r in ranges:
            if not (isinstance(r, list) and len(r) == 2 and all(isinstance(v, int) for v in r)):
                raise FaceMapError(f"{name}: range {r!r} is not a [start, end] pair of frame numbers", source,
                                   _range_line(text, name, r))
            if r[1] < r[0] or r[0] < 0:
                raise FaceMapError(f"{name}: range {r} runs backwards or is negative", source,
                                   _range_line(text, name, r))
            clean.append((r[0], r[1]))
        clean.sort()
        for a, b in zip(clean, clean[1:]):
            if b[0] <= a[1]:
                raise FaceMapError(f"{name}: ranges {list(a)} and {list(b)} overlap", source,
                                   _range_line(text, name, list(b)))
        out[name] = clean
    if require_action and not any(v for a, v in out.items() if a != "neutral"):
        raise FaceMapError("labels are empty: no action has any frames", source, _key_line(text, "actions"))
    if not any(out.values()):
        raise FaceMapError("labels are empty: no frame is labelled", source, _key_line(text, "actions"))
    return out


def read_labels(path: str | Path, known: tuple[str, ...] | list[str] = (), require_action: bool = True
                ) -> dict[str, list[tuple[int, int]]]:
    """A labels JSON file, validated (``known``: actions beyond the built-in ones to accept; ``require_action``:
    as ``validate_labels``)."""
    return read_labels_document(path, known, require_action)[0]


def read_labels_document(path: str | Path, known: tuple[str, ...] | list[str] = (), require_action: bool = True
                         ) -> tuple[dict[str, list[tuple[int, int]]], list[dict] | None]:
    """A labels JSON file, validated, and its ``clips`` block (None if it has none): for labels of several clips
    numbered one after another, each clip's ``first_frame`` and ``frames`` (``facemap label`` writes it)."""
    p = Path(path)
    text = read_text(p, "labels", allow_empty=True)
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise FaceMapError(f"invalid JSON: {e.msg}", p, e.lineno) from None
    labels = validate_labels(d, p, text, known, require_action)
    clips = d.get("clips")
    if clips is None:
        return labels, None
    line = _key_line(text, "clips")
    if not isinstance(clips, list) or not clips:
        raise FaceMapError('"clips" must be a list of {"first_frame", "frames"} objects, one per clip', p, line)
    start = 0
    for k, c in enumerate(clips, start=1):
        ok = isinstance(c, dict) and all(isinstance(c.get(key), int) and not isinstance(c.get(key), bool)
                                         for key in ("first_frame", "frames"))
        if not ok or c["frames"] < 1:
            raise FaceMapError(f'clip {k} of "clips" needs whole numbers "first_frame" and "frames" (at least 1)',
                               p, line)
        if c["first_frame"] != start:
            raise FaceMapError(f'clip {k} of "clips" starts at frame {c["first_frame"]}, not {start} (the clips are '
                               "numbered one after another)", p, line)
        start += c["frames"]
    return labels, clips


def split_labels(labels: dict[str, list[tuple[int, int]]], clips: list[dict]
                 ) -> list[dict[str, list[tuple[int, int]]]]:
    """Labels of several clips numbered one after another (``clips``: each one's ``first_frame`` and ``frames``)
    as each clip's labels in its own frame numbers; a clip with no labelled frame gets ``{}``."""
    out = []
    for c in clips:
        a0, n = int(c["first_frame"]), int(c["frames"])
        part: dict[str, list[tuple[int, int]]] = {}
        for name, rs in labels.items():
            kept = [(max(s, a0) - a0, min(e, a0 + n - 1) - a0) for s, e in rs if s < a0 + n and e >= a0]
            if kept:
                part[name] = kept
        out.append(part)
    return out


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


def mask_ranges(mask: np.ndarray, frames: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive frame ranges of the runs of ``mask`` over ``frames`` (sorted frame numbers; a run spans only
    consecutive entries, so frames left out of ``frames`` between two of its entries do not break it)."""
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return []
    edges = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(int(frames[a]), int(frames[b])) for a, b in zip(starts, ends, strict=True)]


def shift_labels(labels: dict[str, list[tuple[int, int]]], offset: int) -> dict[str, list[tuple[int, int]]]:
    """The same labels with every frame range moved by ``offset`` (a clip placed after others)."""
    return {a: [(int(s) + offset, int(e) + offset) for s, e in rs] for a, rs in labels.items()}


def merge_labels(parts: list[dict[str, list[tuple[int, int]]]]) -> dict[str, list[tuple[int, int]]]:
    """Several clips' labels (already shifted to their frame offsets) as one labels dict."""
    out: dict[str, list[tuple[int, int]]] = {}
    for lab in parts:
        for a, rs in lab.items():
            out.setdefault(a, []).extend(rs)
    return {a: sorted(rs) for a, rs in out.items()}

