"""Mapping action trajectories onto morph-target (shape-key) weights, §3.3 and Eq. 1.

numpy + stdlib only: the Blender add-on imports this module with Blender's own
numpy, which has no scipy or OpenCV.

Eq. 1
-----
The paper prints Eq. 1 as ``E = N + Σ((w_i m_i) − N)``. Taken literally that
subtracts the neutral ``N`` once per target and scales the *positions* ``m_i``
rather than the displacements, so with all weights 0 it gives ``N − nN`` instead
of the neutral face. The text around it says what is meant: "the magnitude of a
morph-target is its linear displacement from a neutral expression". The intended
equation is therefore::

    E = N + Σ_i w_i (m_i − N)

which is exactly Blender's *relative* shape keys (each key block relative to the
Basis, ``value`` = ``w_i``). :func:`eq1_blend` implements it; the Blender tests
check the depsgraph-evaluated mesh against it.

The mapping table
-----------------
Each :class:`MappingEntry` maps one action (a trajectory column) to one shape
key, with a ``gain``, an ``offset`` and a clamp::

    w = clip(gain * x + offset, clamp_min, clamp_max)

where ``x`` is the action's (neutral-calibrated) trajectory value after the
sign mode is applied:

``"signed"`` (the default)
    Trajectory values are signed (positive = the action is present, negative =
    its opposite: a mouth narrower than neutral reads as a negative smile). An
    entry with ``side="positive"`` gets ``x = max(v, 0)``, one with
    ``side="negative"`` gets ``x = max(-v, 0)``. A paired action therefore
    drives two shape keys: its positive part one key, its negative part the
    other (e.g. ``left_brow_raise`` > 0 raises the left brow, < 0 lowers it).
``"positive"``
    The paper's §3.3: "setting all these values to positive". ``x = |v|``.
    Entries whose ``side`` is ``"negative"`` are not used in this mode. With
    signed trajectories this makes the opposite of an action drive the action's
    key too (a narrowed mouth would smile), which is why it is not the default.

An action may drive several keys, and several entries may drive one key: a key's
weight is the sum of its entries' (clamped) weights, clipped again to the widest
of their clamp ranges (so two [0, 1] rows on one key never push it past 1).

Timing (:class:`Timing`)
------------------------
Neutral calibration subtracts, per action, the value at a chosen trajectory
frame (``neutral="frame"``) or the mean over an inclusive range of trajectory
frames (``neutral="range"``). The take starts at scene frame ``start_frame``
(the start-frame offset). With ``retime`` the trajectory is resampled, by linear
interpolation over its ``time_s`` column, from its own frame rate to the scene's
so that the animation keeps its real-time speed; without it, trajectory frame
``f`` lands on scene frame ``start_frame + f - first_frame``.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..actions import ACTIONS, OPPOSITE_ACTION
from ..errors import FaceMapError
from ..io.trajectories import Trajectories

FORMAT = "facemap-mapping"
VERSION = 1

SIGN_MODES: tuple[str, ...] = ("positive", "signed")
SIDES: tuple[str, ...] = ("positive", "negative")
NEUTRAL_MODES: tuple[str, ...] = ("none", "frame", "range")



@dataclass
class MappingEntry:
    """One row of the mapping table: action -> shape key."""

    action: str
    shape_key: str
    gain: float = 1.0
    offset: float = 0.0
    clamp_min: float = 0.0
    clamp_max: float = 1.0
    side: str = "positive"


@dataclass
class Timing:
    """Neutral calibration, start-frame offset and retiming (see the module docstring)."""

    neutral: str = "none"
    neutral_frame: int = 0
    neutral_range: tuple[int, int] = (0, 0)
    start_frame: int = 1
    retime: bool = True


@dataclass
class Mapping:
    """A mapping table plus its sign mode and timing options."""

    entries: list[MappingEntry] = field(default_factory=list)
    sign_mode: str = "signed"
    timing: Timing = field(default_factory=Timing)

    def shape_keys(self) -> list[str]:
        """Distinct shape-key names, in table order."""
        return list(dict.fromkeys(e.shape_key for e in self.entries))

    def actions(self) -> list[str]:
        """Distinct actions used, in table order."""
        return list(dict.fromkeys(e.action for e in self.entries))

    def validate(self, source: str | Path | None = None) -> None:
        """Raise :class:`FaceMapError` (naming ``source``) on any invalid field."""
        if self.sign_mode not in SIGN_MODES:
            raise FaceMapError(f"sign_mode must be one of {list(SIGN_MODES)}, not {self.sign_mode!r}", source)
        for i, e in enumerate(self.entries):
            where = f"mapping entry {i + 1}"
            if e.action not in ACTIONS:
                raise FaceMapError(f"{where}: unknown action {e.action!r}; known actions are {list(ACTIONS)}", source)
            if not isinstance(e.shape_key, str) or not e.shape_key.strip():
                raise FaceMapError(f"{where}: shape_key must be a non-empty string", source)
            if e.side not in SIDES:
                raise FaceMapError(f"{where}: side must be one of {list(SIDES)}, not {e.side!r}", source)
            for name in ("gain", "offset", "clamp_min", "clamp_max"):
                v = getattr(e, name)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise FaceMapError(f"{where}: {name} must be a finite number, not {v!r}", source)
            if e.clamp_min > e.clamp_max:
                raise FaceMapError(f"{where}: clamp_min {e.clamp_min} is above clamp_max {e.clamp_max}", source)
        t = self.timing
        if t.neutral not in NEUTRAL_MODES:
            raise FaceMapError(f"timing.neutral must be one of {list(NEUTRAL_MODES)}, not {t.neutral!r}", source)
        if t.neutral == "range" and t.neutral_range[0] > t.neutral_range[1]:
            raise FaceMapError(f"timing.neutral_range {list(t.neutral_range)} is reversed", source)


# --------------------------------------------------------------------------- the weights


def signed_input(values: np.ndarray, sign_mode: str, side: str) -> np.ndarray | None:
    """The value ``x`` an entry sees (module docstring), or None if the entry is unused in this mode."""
    if sign_mode == "positive":
        return None if side == "negative" else np.abs(values)
    if sign_mode == "signed":
        return np.maximum(values, 0.0) if side == "positive" else np.maximum(-values, 0.0)
    raise ValueError(f"unknown sign mode {sign_mode!r}")


def entry_weights(values: np.ndarray, entry: MappingEntry, sign_mode: str) -> np.ndarray | None:
    """``clip(gain * x + offset, clamp_min, clamp_max)`` for one entry; None if unused in this mode."""
    x = signed_input(np.asarray(values, dtype=np.float64), sign_mode, entry.side)
    if x is None:
        return None
    return np.clip(entry.gain * x + entry.offset, entry.clamp_min, entry.clamp_max)


def neutral_values(traj: Trajectories, timing: Timing) -> np.ndarray:
    """Per-action values to subtract for neutral calibration, shape (A,)."""
    n_act = traj.values.shape[1]
    if timing.neutral == "none":
        return np.zeros(n_act)
    if timing.neutral == "frame":
        hit = np.nonzero(traj.frames == int(timing.neutral_frame))[0]
        if len(hit) == 0:
            raise FaceMapError(f"neutral frame {timing.neutral_frame} is not in the trajectories "
                               f"(frames {int(traj.frames[0])}..{int(traj.frames[-1])})")
        return traj.values[hit[0]].astype(np.float64)
    if timing.neutral == "range":
        a, b = int(timing.neutral_range[0]), int(timing.neutral_range[1])
        sel = (traj.frames >= a) & (traj.frames <= b)
        if not sel.any():
            raise FaceMapError(f"neutral range {a}..{b} holds no trajectory frame "
                               f"(frames {int(traj.frames[0])}..{int(traj.frames[-1])})")
        return traj.values[sel].mean(axis=0)
    raise FaceMapError(f"unknown neutral mode {timing.neutral!r}; use one of {list(NEUTRAL_MODES)}")


def trajectory_times(traj: Trajectories) -> np.ndarray:
    """Seconds from the first sample: ``time_s`` if it increases, else frames / fps."""
    t = np.asarray(traj.time_s, dtype=np.float64)
    if len(t) == len(traj) and len(t) > 0 and np.all(np.isfinite(t)) and (len(t) < 2 or np.all(np.diff(t) > 0)):
        return t - t[0]
    return (traj.frames - traj.frames[0]) / float(traj.fps)


def retime(times: np.ndarray, values: np.ndarray, dst_fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Resample ``values`` (N, A) sampled at ``times`` (s from 0) onto a ``dst_fps`` grid, linearly.

    Returns (frame offsets 0..M-1 as float, values (M, A)); the grid covers the
    whole take, its last sample at or before the last input time.
    """
    if dst_fps <= 0 or not math.isfinite(dst_fps):
        raise FaceMapError(f"scene frame rate must be positive, not {dst_fps}")
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    dur = float(times[-1] - times[0]) if len(times) else 0.0
    m = int(math.floor(dur * dst_fps + 1e-6)) + 1
    t_out = times[0] + np.arange(m) / dst_fps
    out = np.empty((m, values.shape[1]))
    for j in range(values.shape[1]):
        out[:, j] = np.interp(t_out, times, values[:, j])
    return np.arange(m, dtype=np.float64), out


def check_finite(traj: Trajectories, actions: Iterable[str] | None = None) -> None:
    """Raise :class:`FaceMapError` naming the first NaN/inf among ``actions`` (default: all)."""
    names = list(traj.actions if actions is None else actions)
    cols = [traj.actions.index(a) for a in names if a in traj.actions]
    if not cols:
        return
    sub = traj.values[:, cols]
    bad = ~np.isfinite(sub)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise FaceMapError(f"the trajectory has a NaN/missing value for {traj.actions[cols[c]]} "
                           f"at frame {int(traj.frames[r])}")


def compute_weights(traj: Trajectories, mapping: Mapping, timing: Timing | None = None,
                    scene_fps: float | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Per-frame weights of every mapped shape key.

    ``timing`` overrides ``mapping.timing``; ``scene_fps`` is the target frame
    rate (retiming happens only when it is given, ``timing.retime`` is on and it
    differs from the trajectory's). Entries whose action is not a column of
    ``traj`` are skipped (see :func:`missing_actions`).

    Returns ``(frames, weights)``: scene frame numbers (float, increasing) and
    a dict shape-key name -> weights, each the length of ``frames``.
    """
    mapping.validate()
    timing = mapping.timing if timing is None else timing
    if len(traj) == 0:
        raise FaceMapError("the trajectory has no frames")
    used = [e for e in mapping.entries if e.action in traj.actions]
    if not mapping.entries:
        raise FaceMapError("the mapping table is empty")
    if not used:
        raise FaceMapError(f"none of the mapped actions {mapping.actions()} is a column of the trajectory "
                           f"(it has {list(traj.actions)})")
    check_finite(traj, [e.action for e in used])
    values = np.asarray(traj.values, dtype=np.float64) - neutral_values(traj, timing)[None, :]
    if scene_fps is not None and timing.retime and abs(float(scene_fps) - float(traj.fps)) > 1e-6:
        offs, values = retime(trajectory_times(traj), values, float(scene_fps))
    else:
        offs = (traj.frames - traj.frames[0]).astype(np.float64)
    frames = float(timing.start_frame) + offs
    weights: dict[str, np.ndarray] = {}
    limits: dict[str, tuple[float, float]] = {}
    for e in used:
        w = entry_weights(values[:, traj.actions.index(e.action)], e, mapping.sign_mode)
        if w is None:
            continue
        weights[e.shape_key] = weights[e.shape_key] + w if e.shape_key in weights else w
        lo, hi = limits.get(e.shape_key, (e.clamp_min, e.clamp_max))
        limits[e.shape_key] = (min(lo, e.clamp_min), max(hi, e.clamp_max))
    for k, (lo, hi) in limits.items():
        weights[k] = np.clip(weights[k], lo, hi)
    if not weights:
        raise FaceMapError(f"no mapping entry is active in sign mode {mapping.sign_mode!r} "
                           "(in 'positive' mode entries with side 'negative' are unused)")
    return frames, weights


def missing_actions(traj: Trajectories, mapping: Mapping) -> list[str]:
    """Mapped actions that are not columns of ``traj`` (their entries are skipped)."""
    return [a for a in mapping.actions() if a not in traj.actions]


def check_shape_keys(mapping: Mapping, available: Iterable[str], what: str = "the mesh") -> None:
    """Raise :class:`FaceMapError` listing every mapped shape key not in ``available``."""
    have = set(available)
    missing = [k for k in mapping.shape_keys() if k not in have]
    if missing:
        raise FaceMapError(f"shape key(s) {missing} named in the mapping are not on {what} "
                           f"(it has {sorted(have)})")


def eq1_blend(neutral: np.ndarray, targets: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Eq. 1 as meant: ``E = N + Σ_i w_i (m_i − N)``.

    ``neutral`` (V, 3), ``targets`` (K, V, 3), ``weights`` (K,) -> (V, 3).
    (The printed ``N + Σ((w_i m_i) − N)`` is a typo; see the module docstring.)
    """
    n = np.asarray(neutral, dtype=np.float64)
    m = np.asarray(targets, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if m.ndim != 3 or m.shape[1:] != n.shape or m.shape[0] != w.shape[0]:
        raise ValueError(f"eq1_blend: shapes neutral {n.shape}, targets {m.shape}, weights {w.shape} do not agree")
    return n + np.tensordot(w, m - n[None], axes=1)


def weights_csv(frames: np.ndarray, weights: dict[str, np.ndarray], decimals: int = 6) -> str:
    """A CSV ``frame,<key>,...`` of baked weights (one row per key frame)."""
    names = list(weights)
    lines = [",".join(["frame", *names])]
    for i, f in enumerate(frames):
        fs = str(int(f)) if float(f).is_integer() else f"{float(f):.4f}"
        lines.append(",".join([fs, *(f"{float(weights[k][i]):.{decimals}f}" for k in names)]))
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- auto-matching by name

_SIDE_TOKENS = {"l": "L", "left": "L", "r": "R", "right": "R"}
_TOKEN_RE = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")

#: Other rigs' names for the same ARKit shapes (Character Creator / Reallusion and friends).
_SYNONYMS = {
    "browraiseinner": "browinnerup",
    "browinnerraise": "browinnerup",
    "browraiseouter": "browouterup",
    "browouterraise": "browouterup",
    "browsdown": "browdown",
    "browdrop": "browdown",
}


def normalize_name(name: str) -> tuple[str, str]:
    """``(base, side)`` of a shape-key or action name, ignoring case, separators and side spelling.

    ``browDown_L``, ``browDownLeft``, ``BrowDownLeft``, ``brow_down.l``,
    ``BROW_DOWN_L`` and ``head:browDown_L`` all give ``("browdown", "L")``;
    ``left_brow_raise`` gives ``("browraise", "L")``; ``browInnerUp`` gives
    ``("browinnerup", "")``.
    """
    s = name.strip()
    if ":" in s:  # Maya / FBX namespaces
        s = s.rsplit(":", 1)[1]
    if "." in s:
        head, tail = s.rsplit(".", 1)
        if tail.lower() not in _SIDE_TOKENS and not tail.isdigit() and head:
            s = tail  # "blendShape1.browDown_L" -> "browDown_L"
    tokens = [t.lower() for t in _TOKEN_RE.findall(s)]
    side = ""
    if len(tokens) > 1 and tokens[-1] in _SIDE_TOKENS:
        side = _SIDE_TOKENS[tokens.pop()]
    elif len(tokens) > 1 and tokens[0] in _SIDE_TOKENS:
        side = _SIDE_TOKENS[tokens.pop(0)]
    base = "".join(tokens)
    if not side:
        for suffix in ("left", "right"):
            if base.endswith(suffix) and len(base) > len(suffix) + 2:
                base, side = base[: -len(suffix)], _SIDE_TOKENS[suffix]
                break
    return _SYNONYMS.get(base, base), side


#: Candidate shape-key groups per action, best first. The first group with at
#: least one name present on the mesh is used, with every name of it present.
#: ARKit "Left"/"_L" is the character's own left, as is FaceMap's.
MATCH_CANDIDATES: dict[str, list[list[str]]] = {
    "surprised_forehead": [["surprised_forehead"], ["browInnerUp", "browOuterUp_L", "browOuterUp_R"]],
    "smile": [["smile"], ["mouthSmile_L", "mouthSmile_R"], ["mouthSmile"]],
    "sad_forehead": [["sad_forehead"], ["browInnerUp"]],
    "frown": [["frown"], ["mouthFrown_L", "mouthFrown_R"], ["mouthFrown"]],
    "annoyed_forehead": [["annoyed_forehead"], ["browDown_L", "browDown_R"], ["browDown"]],
    "nose_wrinkle": [["nose_wrinkle"], ["noseSneer_L", "noseSneer_R"], ["noseSneer"]],
    "left_brow_raise": [["left_brow_raise"], ["browOuterUp_L"]],
    "left_brow_lower": [["left_brow_lower"], ["browDown_L"]],
    "right_brow_raise": [["right_brow_raise"], ["browOuterUp_R"]],
    "right_brow_lower": [["right_brow_lower"], ["browDown_R"]],
}


def _lookup(name: str, index: dict[tuple[str, str], str]) -> list[str]:
    base, side = normalize_name(name)
    if (base, side) in index:
        return [index[(base, side)]]
    if not side:  # a sideless ARKit shape (browInnerUp) split per side on some rigs
        return [index[(base, s)] for s in ("L", "R") if (base, s) in index]
    return []


def _match_groups(action: str, index: dict[tuple[str, str], str]) -> list[str]:
    for group in MATCH_CANDIDATES[action]:
        found = [k for n in group for k in _lookup(n, index)]
        if found:
            return list(dict.fromkeys(found))
    return []


def auto_match(shape_keys: Sequence[str], sign_mode: str = "signed", timing: Timing | None = None) -> Mapping:
    """Build a mapping by matching shape-key names to actions (FaceMap names or ARKit spellings).

    ``shape_keys`` should not include the reference (Basis) key. Every action's
    positive part drives its own key(s). In ``"signed"`` mode each brow action's
    negative part also drives its opposite's key(s) (``OPPOSITE_ACTION``), so
    both conventions work: trajectories where a shared mode is one signed
    column (the paper's Fig. 7), and FaceMap's, where raise and lowering are
    separate non-negative columns. Use :func:`unmatched_actions` to list actions
    that found no key.
    """
    if sign_mode not in SIGN_MODES:
        raise FaceMapError(f"sign mode must be one of {list(SIGN_MODES)}, not {sign_mode!r}")
    index: dict[tuple[str, str], str] = {}
    for k in shape_keys:
        index.setdefault(normalize_name(k), k)
    entries: list[MappingEntry] = []
    for action in ACTIONS:
        entries += [MappingEntry(action, k) for k in _match_groups(action, index)]
        if sign_mode == "signed" and action in OPPOSITE_ACTION:
            entries += [MappingEntry(action, k, side="negative")
                        for k in _match_groups(OPPOSITE_ACTION[action], index)]
    return Mapping(entries, sign_mode, timing if timing is not None else Timing())


def unmatched_actions(mapping: Mapping) -> list[str]:
    """Actions of Table 1 that drive no shape key in ``mapping``."""
    used = set(mapping.actions())
    return [a for a in ACTIONS if a not in used]


# --------------------------------------------------------------------------- presets (JSON)

_ENTRY_FIELDS = ("action", "shape_key", "gain", "offset", "clamp_min", "clamp_max", "side")
_TIMING_FIELDS = ("neutral", "neutral_frame", "neutral_range", "start_frame", "retime")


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
                    retime=retime_flag)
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
