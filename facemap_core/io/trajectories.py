"""Action trajectories files: CSV (``frame,time_s,<actions>``) and JSON.

numpy only: the Blender add-on reads these files with Blender's own numpy.
A positive value means the action is present. The action columns are a model's
actions, by name: Table 1's ten, the built-in extended ones, and a user's own
(declared by the file: a first line ``# user actions: name ...`` in CSV, a
``"user_actions"`` list in JSON; or passed as ``known=``). Extra columns (``quality``,
``lost``, the head pose ``HEAD_COLUMNS``) may follow the actions and are kept in ``Trajectories.extra``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..actions import ACTIONS, DEFAULT_ACTIONS, RESERVED_PREFIXES, is_well_formed, known_actions, register_user_actions
from ..errors import FaceMapError

FORMAT = "facemap-trajectories"
VERSION = 1
#: Head pose columns that may follow the actions (``fit.headpose``): degrees, then pixels.
HEAD_COLUMNS: tuple[str, ...] = ("head_roll", "head_yaw", "head_pitch", "head_x", "head_y", "head_scale")
#: Non-action columns a trajectories CSV may carry after its actions (``head_*`` names are never actions).
EXTRA_COLUMNS = ("quality", "lost", "residual", *HEAD_COLUMNS)
#: The CSV comment that declares a file's user-defined action columns.
USER_ACTIONS_PREFIX = "# user actions:"


def user_actions(actions: tuple[str, ...] | list[str]) -> list[str]:
    """Those of ``actions`` that are not built in (a file declares them)."""
    return [a for a in actions if a not in DEFAULT_ACTIONS]


def csv_preamble(actions: tuple[str, ...] | list[str]) -> list[str]:
    """The comment line before a CSV's header: the declaration of user actions, if any."""
    extra = user_actions(actions)
    return [f"{USER_ACTIONS_PREFIX} {' '.join(extra)}"] if extra else []


def _is_extra(name: str) -> bool:
    return name in EXTRA_COLUMNS or name.startswith(RESERVED_PREFIXES)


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


def fps_from_times(time_s: np.ndarray, frames: np.ndarray) -> float:
    """A CSV's frame rate, from its first and last frames and times (25 where they do not tell)."""
    if len(frames) > 1 and time_s[-1] > time_s[0]:
        return float((frames[-1] - frames[0]) / (time_s[-1] - time_s[0]))
    return 25.0


def format_csv(traj: Trajectories, decimals: int = 5) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    for line in csv_preamble(traj.actions):
        out.write(line + "\n")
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

    extra = user_actions(traj.actions)
    return {"format": FORMAT, "version": VERSION, "fps": traj.fps, "actions": list(traj.actions),
            **({"user_actions": extra} if extra else {}),
            "frames": [int(f) for f in traj.frames], "time_s": [float(t) for t in traj.time_s],
            "values": {a: clean(traj.values[:, i]) for i, a in enumerate(traj.actions)},
            "extra": {k: [v.item() if hasattr(v, "item") else v for v in arr] for k, arr in traj.extra.items()}}


def write_trajectories(path: str | Path, traj: Trajectories) -> None:
    """Write CSV or JSON (by suffix), atomically."""
    from .files import write_text_atomic  # local: keeps this module importable alone in Blender

    p = Path(path)
    text = json.dumps(to_json(traj)) if p.suffix.lower() == ".json" else format_csv(traj)
    write_text_atomic(p, text)


def read_trajectories(path: str | Path, require_all: bool = False, allow_nan: bool = True,
                      known: tuple[str, ...] | list[str] = ()) -> Trajectories:
    """Read a trajectories CSV or JSON file, with errors that name the file and line.

    ``require_all`` insists on Table 1's 10 action columns; otherwise any non-empty
    subset of known actions is accepted: the built-in ones, those the file declares
    and ``known`` (a model's or an actions file's). ``allow_nan=False`` rejects NaN values.
    """
    from .files import read_text  # local: keeps this module importable alone in Blender

    p = Path(path)
    text = read_text(p, "trajectories file")
    json_text = text.lstrip().startswith("{")
    traj = _parse_json(text, p, tuple(known)) if json_text else _parse_csv(text, p, tuple(known))
    register_user_actions([a for a in traj.actions if a not in DEFAULT_ACTIONS])  # known from now on, by name
    if require_all:
        missing = [a for a in ACTIONS if a not in traj.actions]
        if missing:
            raise FaceMapError(f"missing action columns {missing}", p, 1)
    if not allow_nan and not np.isfinite(traj.values).all():
        r, c = np.argwhere(~np.isfinite(traj.values))[0]
        first = 2 + _comment_lines(text) if not json_text else 2
        raise FaceMapError(f"NaN value for {traj.actions[c]} at frame {traj.frames[r]}", p, int(r) + first)
    return traj


def _comment_lines(text: str) -> int:
    n, lines = 0, text.splitlines()
    while n < len(lines) and lines[n].startswith("#"):
        n += 1
    return n


def _declared(lines: list[str], p: Path) -> list[str]:
    """User actions declared by a CSV's leading comment lines."""
    out: list[str] = []
    for i, line in enumerate(lines):
        if line.startswith(USER_ACTIONS_PREFIX):
            names = line[len(USER_ACTIONS_PREFIX):].replace(",", " ").split()
            bad = [n for n in names if not is_well_formed(n)]
            if bad:
                raise FaceMapError(f"user action name(s) {bad} are not lower-case identifiers", p, i + 1)
            out += names
    return out


def _parse_csv(text: str, p: Path, known: tuple[str, ...] = ()) -> Trajectories:
    n_comments = _comment_lines(text)
    lines = text.splitlines()
    declared = _declared(lines[:n_comments], p)
    names = known_actions((*known, *declared))
    rows = [r for r in csv.reader(io.StringIO("\n".join(lines[n_comments:]))) if r and any(c.strip() for c in r)]
    hl = n_comments + 1  # the header's line number
    if not rows:
        raise FaceMapError("trajectories file has no header", p, hl)
    header = [h.strip() for h in rows[0]]
    if header[:2] != ["frame", "time_s"]:
        raise FaceMapError(f"the header must start with 'frame,time_s', found {','.join(header[:2])!r}", p, hl)
    actions = [h for h in header[2:] if h in names]
    others = [h for h in header[2:] if h not in names]
    unknown = [h for h in others if not _is_extra(h)]
    if unknown:
        raise FaceMapError(f"unknown column(s) {unknown}; action columns are {list(names)} (a file declares "
                           f"its own actions in a first line '{USER_ACTIONS_PREFIX} name ...')", p, hl)
    if len(set(header)) != len(header):
        raise FaceMapError(f"a column appears twice in {','.join(header)!r}", p, hl)
    if not actions:
        raise FaceMapError(f"no action columns; expected some of {list(names)}", p, hl)
    if len(rows) < 2:
        raise FaceMapError("trajectories file has a header but no rows", p)
    idx = {h: i for i, h in enumerate(header)}
    n = len(rows) - 1
    frames = np.zeros(n, dtype=np.int64)
    time_s = np.zeros(n)
    values = np.zeros((n, len(actions)))
    extra: dict[str, list[str]] = {k: [] for k in others}
    for r, row in enumerate(rows[1:]):
        line = r + 1 + hl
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
        raise FaceMapError("frame numbers must increase", p, bad + 1 + hl)
    ex = {}
    for k, v in extra.items():
        try:
            ex[k] = np.array([float(x) for x in v])
        except ValueError:
            ex[k] = np.array(v)
    return Trajectories(frames, time_s, values, tuple(actions), fps_from_times(time_s, frames), ex)


def _parse_json(text: str, p: Path, known: tuple[str, ...] = ()) -> Trajectories:
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise FaceMapError(f"invalid JSON: {e.msg}", p, e.lineno) from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise FaceMapError(f"not a trajectories JSON file (needs \"format\": \"{FORMAT}\")", p)
    if d.get("version") != VERSION:
        raise FaceMapError(f"unsupported trajectories version {d.get('version')!r}", p)
    vals = d.get("values", {})
    declared = d.get("user_actions", [])
    if not isinstance(declared, list) or not all(is_well_formed(a) for a in declared):
        raise FaceMapError("\"user_actions\" must be a list of lower-case identifiers", p)
    if not isinstance(vals, dict):
        raise FaceMapError("\"values\" must map action names to value lists", p)
    names = known_actions((*known, *declared))
    unknown = [a for a in vals if a not in names]
    if unknown:
        raise FaceMapError(f"unknown action(s) {unknown}", p)
    order = d["actions"] if isinstance(d.get("actions"), list) else list(vals)
    actions = tuple(a for a in order if a in vals) + tuple(a for a in vals if a not in order)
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
