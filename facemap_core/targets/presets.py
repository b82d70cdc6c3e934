"""Mapping presets: the mapping table, sign mode and timing as JSON (``facemap-mapping`` version 1).

stdlib only (vendored into the Blender add-on).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

from ..errors import FaceMapError
from .table import FORMAT, SIGN_MODES, VERSION, Mapping, MappingEntry, Timing

_ENTRY_FIELDS = ("action", "shape_key", "gain", "offset", "clamp_min", "clamp_max", "side")
_TIMING_FIELDS = ("neutral", "neutral_frame", "neutral_range", "start_frame", "retime", "lost")


def mapping_to_json(mapping: Mapping) -> dict:
    """The preset document for ``mapping``."""
    t = asdict(mapping.timing)
    t["neutral_range"] = list(mapping.timing.neutral_range)
    return {"format": FORMAT, "version": VERSION, "sign_mode": mapping.sign_mode,
            "entries": [asdict(e) for e in mapping.entries], "timing": t}


def _num(d: dict, key: str, default: float, where: str, source: str | Path | None) -> float:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise FaceMapError(f"{where}: {key!r} must be a finite number, not {v!r}", source)
    return float(v)


def _int(d: dict, key: str, default: int, where: str, source: str | Path | None) -> int:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise FaceMapError(f"{where}: {key!r} must be an integer, not {v!r}", source)
    return v


def mapping_from_json(doc: object, source: str | Path | None = None) -> Mapping:
    """Parse and validate a preset document; errors name ``source``."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise FaceMapError(f"not a FaceMap mapping preset (needs \"format\": \"{FORMAT}\")", source)
    if doc.get("version") != VERSION:
        raise FaceMapError(f"unsupported mapping preset version {doc.get('version')!r} (this FaceMap reads {VERSION})",
                           source)
    unknown = sorted(set(doc) - {"format", "version", "sign_mode", "entries", "timing"})
    if unknown:
        raise FaceMapError(f"unknown preset field(s) {unknown}", source)
    sign_mode = doc.get("sign_mode", "signed")
    if sign_mode not in SIGN_MODES:
        raise FaceMapError(f"sign_mode must be one of {list(SIGN_MODES)}, not {sign_mode!r}", source)
    raw = doc.get("entries")
    if not isinstance(raw, list):
        raise FaceMapError("'entries' must be a list of mapping entries", source)
    entries = []
    for i, d in enumerate(raw):
        where = f"entry {i + 1}"
        if not isinstance(d, dict):
            raise FaceMapError(f"{where} must be an object", source)
        bad = sorted(set(d) - set(_ENTRY_FIELDS))
        if bad:
            raise FaceMapError(f"{where}: unknown field(s) {bad}; fields are {list(_ENTRY_FIELDS)}", source)
        for req in ("action", "shape_key"):
            if not isinstance(d.get(req), str) or not d.get(req):
                raise FaceMapError(f"{where}: {req!r} must be a non-empty string", source)
        entries.append(MappingEntry(
            action=d["action"], shape_key=d["shape_key"],
            gain=_num(d, "gain", 1.0, where, source), offset=_num(d, "offset", 0.0, where, source),
            clamp_min=_num(d, "clamp_min", 0.0, where, source), clamp_max=_num(d, "clamp_max", 1.0, where, source),
            side=str(d.get("side", "positive"))))
    td = doc.get("timing", {})
    if not isinstance(td, dict):
        raise FaceMapError("'timing' must be an object", source)
    bad = sorted(set(td) - set(_TIMING_FIELDS))
    if bad:
        raise FaceMapError(f"timing: unknown field(s) {bad}; fields are {list(_TIMING_FIELDS)}", source)
    rng = td.get("neutral_range", [0, 0])
    if (not isinstance(rng, list) or len(rng) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in rng)):
        raise FaceMapError(f"timing: 'neutral_range' must be two integers [first, last], not {rng!r}", source)
    retime_flag = td.get("retime", True)
    if not isinstance(retime_flag, bool):
        raise FaceMapError(f"timing: 'retime' must be true or false, not {retime_flag!r}", source)
    timing = Timing(neutral=str(td.get("neutral", "none")),
                    neutral_frame=_int(td, "neutral_frame", 0, "timing", source),
                    neutral_range=(rng[0], rng[1]),
                    start_frame=_int(td, "start_frame", 1, "timing", source),
                    retime=retime_flag, lost=str(td.get("lost", "auto")))
    mapping = Mapping(entries, sign_mode, timing)
    mapping.validate(source)
    return mapping


def save_mapping(path: str | Path, mapping: Mapping) -> None:
    """Write a preset JSON atomically."""
    from ..io.files import write_text_atomic  # local: keeps this module importable alone in Blender

    mapping.validate(path)
    write_text_atomic(path, json.dumps(mapping_to_json(mapping), indent=2) + "\n")


def load_mapping(path: str | Path) -> Mapping:
    """Read and validate a preset JSON; every error names the file (and line for bad JSON)."""
    from ..io.files import read_text  # local: keeps this module importable alone in Blender

    p = Path(path)
    text = read_text(p, "mapping preset")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise FaceMapError(f"invalid JSON: {e.msg}", p, e.lineno) from None
    return mapping_from_json(doc, p)
