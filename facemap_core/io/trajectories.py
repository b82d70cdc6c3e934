"""Action trajectories files: CSV (``frame,time_s,<10 actions>``) and JSON.

numpy only: the Blender add-on reads these files with Blender's own numpy.
A positive value means the action is present. Extra columns (``quality``,
``lost``) may follow the actions and are kept in ``Trajectories.extra``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..actions import ACTIONS
from ..errors import FaceMapError

FORMAT = "facemap-trajectories"
VERSION = 1


@dataclass
class Trajectories:
    frames: np.ndarray  # (F,) int
    time_s: np.ndarray  # (F,) float
    values: np.ndarray  # (F, A) float, columns in ``actions`` order
    actions: tuple[str, ...] = ACTIONS
    fps: float = 25.0
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frames)

    def column(self, action: str) -> np.ndarray:
        return self.values[:, self.actions.index(action)]

    def as_dict(self) -> dict[str, np.ndarray]:
        return {a: self.values[:, i] for i, a in enumerate(self.actions)}


def _fps_from_times(time_s: np.ndarray, frames: np.ndarray) -> float:
    if len(frames) > 1 and time_s[-1] > time_s[0]:
        return float((frames[-1] - frames[0]) / (time_s[-1] - time_s[0]))
    return 25.0


def format_csv(traj: Trajectories, decimals: int = 5) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    extra_names = list(traj.extra)
    w.writerow(["frame", "time_s", *traj.actions, *extra_names])
    for i in range(len(traj)):
        row = [int(traj.frames[i]), f"{traj.time_s[i]:.6f}"]
        row += ["nan" if not math.isfinite(v) else f"{v:.{decimals}f}" for v in traj.values[i]]
        row += [_fmt_extra(traj.extra[k][i]) for k in extra_names]
        w.writerow(row)
    return out.getvalue()


def _fmt_extra(v: object) -> str:
    if isinstance(v, (float, np.floating)):
        return "nan" if not math.isfinite(float(v)) else f"{float(v):.5f}"
    return str(v)


def to_json(traj: Trajectories) -> dict:
    def clean(a: np.ndarray) -> list:
        return [None if not math.isfinite(float(v)) else float(v) for v in a]

    return {"format": FORMAT, "version": VERSION, "fps": traj.fps, "actions": list(traj.actions),
            "frames": [int(f) for f in traj.frames], "time_s": [float(t) for t in traj.time_s],
            "values": {a: clean(traj.values[:, i]) for i, a in enumerate(traj.actions)},
            "extra": {k: [v.item() if hasattr(v, "item") else v for v in arr] for k, arr in traj.extra.items()}}


def write_trajectories(path: str | Path, traj: Trajectories) -> None:
    """Write CSV or JSON (by suffix), atomically."""
    from .files import write_text_atomic  # local: keeps this module importable alone in Blender

    p = Path(path)
    text = json.dumps(to_json(traj)) if p.suffix.lower() == ".json" else format_csv(traj)
    write_text_atomic(p, text)


def read_trajectories(path: str | Path, require_all: bool = False, allow_nan: bool = True) -> Trajectories:
    """Read a trajectories CSV or JSON file, with errors that name the file and line.

    ``require_all`` insists on all 10 action columns; otherwise any non-empty
    subset of known actions is accepted. ``allow_nan=False`` rejects NaN values.
    """
    from .files import read_text  # local: keeps this module importable alone in Blender

    p = Path(path)
    text = read_text(p, "trajectories file")
    traj = _parse_json(text, p) if text.lstrip().startswith("{") else _parse_csv(text, p)
    if require_all:
        missing = [a for a in ACTIONS if a not in traj.actions]
        if missing:
            raise FaceMapError(f"missing action columns {missing}", p, 1)
    if not allow_nan and not np.isfinite(traj.values).all():
        r, c = np.argwhere(~np.isfinite(traj.values))[0]
        raise FaceMapError(f"NaN value for {traj.actions[c]} at frame {traj.frames[r]}", p, int(r) + 2)
    return traj


def _parse_csv(text: str, p: Path) -> Trajectories:
    rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
    header = [h.strip() for h in rows[0]]
    if header[:2] != ["frame", "time_s"]:
        raise FaceMapError(f"the header must start with 'frame,time_s', found {','.join(header[:2])!r}", p, 1)
    actions = [h for h in header[2:] if h in ACTIONS]
    others = [h for h in header[2:] if h not in ACTIONS]
    unknown = [h for h in others if h not in ("quality", "lost", "residual")]
    if unknown:
        raise FaceMapError(f"unknown column(s) {unknown}; action columns are {list(ACTIONS)}", p, 1)
    if not actions:
        raise FaceMapError(f"no action columns; expected some of {list(ACTIONS)}", p, 1)
    if len(rows) < 2:
        raise FaceMapError("trajectories file has a header but no rows", p)
    idx = {h: i for i, h in enumerate(header)}
    n = len(rows) - 1
    frames = np.zeros(n, dtype=np.int64)
    time_s = np.zeros(n)
    values = np.zeros((n, len(actions)))
    extra = {k: [] for k in others}
    for r, row in enumerate(rows[1:]):
        line = r + 2
        if len(row) != len(header):
            raise FaceMapError(f"row has {len(row)} fields but the header has {len(header)}", p, line)
        try:
            frames[r] = int(float(row[0]))
            time_s[r] = float(row[1])
            for j, a in enumerate(actions):
                cell = row[idx[a]].strip()
                values[r, j] = float(cell) if cell else math.nan
        except ValueError as e:
            raise FaceMapError(f"not a number ({e})", p, line) from None
        for k in others:
            extra[k].append(row[idx[k]])
    if np.any(np.diff(frames) <= 0):
        bad = int(np.nonzero(np.diff(frames) <= 0)[0][0]) + 1
        raise FaceMapError("frame numbers must increase", p, bad + 2)
    ex = {}
    for k, v in extra.items():
        try:
            ex[k] = np.array([float(x) for x in v])
        except ValueError:
            ex[k] = np.array(v)
    return Trajectories(frames, time_s, values, tuple(actions), _fps_from_times(time_s, frames), ex)


def _parse_json(text: str, p: Path) -> Trajectories:
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise FaceMapError(f"invalid JSON: {e.msg}", p, e.lineno) from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise FaceMapError(f"not a trajectories JSON file (needs \"format\": \"{FORMAT}\")", p)
    if d.get("version") != VERSION:
        raise FaceMapError(f"unsupported trajectories version {d.get('version')!r}", p)
    vals = d.get("values", {})
    unknown = [a for a in vals if a not in ACTIONS]
    if unknown:
        raise FaceMapError(f"unknown action(s) {unknown}", p)
    actions = tuple(a for a in ACTIONS if a in vals)
    if not actions:
        raise FaceMapError("no action values", p)
    frames = np.asarray(d.get("frames", []), dtype=np.int64)
    if len(frames) == 0:
        raise FaceMapError("no frames", p)
    values = np.array([[math.nan if v is None else float(v) for v in vals[a]] for a in actions]).T
    if values.shape[0] != len(frames):
        raise FaceMapError("value lists and frames differ in length", p)
    fps = float(d.get("fps", 25.0))
    time_s = np.asarray(d.get("time_s", frames / fps), dtype=np.float64)
    extra = {k: np.asarray(v) for k, v in d.get("extra", {}).items()}
    return Trajectories(frames, time_s, values, actions, fps, extra)
