"""Live Link Face CSV files (Epic's iPhone capture app): ARKit's 52 blendshapes per frame, written and read.

numpy + stdlib only (vendored into the Blender add-on). The layout is in ``docs/formats.md``.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FaceMapError

#: ARKit's 52 blendshapes in the order the app writes its CSV columns (Jaw/Mouth Right before Left, unlike
#: Unreal's EARFaceBlendShape enum). "Left" is the subject's own left.
ARKIT_SHAPES: tuple[str, ...] = (
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft", "EyeSquintLeft",
    "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight", "EyeLookOutRight", "EyeLookUpRight",
    "EyeSquintRight", "EyeWideRight", "JawForward", "JawRight", "JawLeft", "JawOpen", "MouthClose", "MouthFunnel",
    "MouthPucker", "MouthRight", "MouthLeft", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft",
    "MouthFrownRight", "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight",
    "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper", "MouthPressLeft", "MouthPressRight",
    "MouthLowerDownLeft", "MouthLowerDownRight", "MouthUpperUpLeft", "MouthUpperUpRight", "BrowDownLeft",
    "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft", "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft",
    "CheekSquintRight", "NoseSneerLeft", "NoseSneerRight", "TongueOut",
)
HEAD_COLUMNS: tuple[str, ...] = ("HeadYaw", "HeadPitch", "HeadRoll")
#: The app's angle unit: degrees / 180, so -1..1 (Unreal's ARKit face support maps -180..180 degrees to -1..1).
ANGLE_UNIT_DEGREES = 180.0
#: FaceMap's head pose columns (``io.trajectories.HEAD_COLUMNS``, degrees) for the app's head angles.
HEAD_POSE: dict[str, str] = {"HeadYaw": "head_yaw", "HeadPitch": "head_pitch", "HeadRoll": "head_roll"}
EYE_COLUMNS: tuple[str, ...] = ("LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
                                "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
ANGLE_COLUMNS: tuple[str, ...] = HEAD_COLUMNS + EYE_COLUMNS
HEADER: tuple[str, ...] = ("Timecode", "BlendShapeCount", *ARKIT_SHAPES, *ANGLE_COLUMNS)
#: Timecode frame rates, for guessing a file's rate from its largest frame number.
STANDARD_RATES: tuple[int, ...] = (24, 25, 30, 48, 50, 60, 100, 120)
_TIMECODE_RE = re.compile(r"^(\d+):(\d{1,2}):(\d{1,2}):(\d+)(?:\.(\d+))?$")


@dataclass
class LiveLinkFaceTake:
    """A Live Link Face CSV read back: seconds, blendshape curves, head and eye angles, the timecode rate."""

    time_s: np.ndarray
    shapes: dict[str, np.ndarray]
    head: dict[str, np.ndarray] = field(default_factory=dict)
    fps: float = 30.0
    source: str = ""

    def __len__(self) -> int:
        return len(self.time_s)


def is_livelinkface(path: str | Path) -> bool:
    """True if the file starts with the Live Link Face header ``Timecode,BlendShapeCount,...``."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            first = f.readline()
    except OSError:
        return False
    cells = [c.strip().lower() for c in first.lstrip("\ufeff").split(",")[:2]]
    return cells == ["timecode", "blendshapecount"]


def format_timecode(t: float, fps: int) -> str:
    """``HH:MM:SS:FF.mmm``: frame ``FF`` of the second at ``fps``, then thousandths of a frame."""
    if not math.isfinite(t) or t < 0:
        raise FaceMapError(f"a Live Link Face timecode needs a time of at least 0 s, not {t}")
    q = round(t * fps * 1000)
    frames, sub = divmod(q, 1000)
    secs, ff = divmod(frames, fps)
    h, rest = divmod(secs, 3600)
    m, s = divmod(rest, 60)
    return f"{h:02d}:{m:02d}:{s:02d}:{ff:02d}.{sub:03d}"


def parse_timecode(text: str) -> tuple[int, int, float]:
    """``(whole seconds, frame, fraction of a frame)`` of ``HH:MM:SS:FF[.mmm]``; ValueError if malformed."""
    m = _TIMECODE_RE.match(text.strip())
    if not m:
        raise ValueError(f"timecode {text.strip()!r} is not HH:MM:SS:FF.mmm")
    h, mi, s, ff = (int(m[i]) for i in range(1, 5))
    sub = float("0." + m[5]) if m[5] else 0.0
    if mi > 59 or s > 59:
        raise ValueError(f"timecode {text.strip()!r} has minutes or seconds above 59")
    return h * 3600 + mi * 60 + s, ff, sub


def _columns(given: Mapping[str, np.ndarray] | None, known: tuple[str, ...], n: int, what: str
             ) -> dict[str, np.ndarray]:
    out = {k: np.zeros(n) for k in known}
    index = {k.lower(): k for k in known}
    for name, values in (given or {}).items():
        col = index.get(name.lower())
        if col is None:
            raise FaceMapError(f"{name!r} is not a Live Link Face {what} column; they are {list(known)}")
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        if len(v) != n:
            raise FaceMapError(f"{what} column {col} has {len(v)} values for {n} frames")
        if not np.isfinite(v).all():
            raise FaceMapError(f"{what} column {col} has a NaN or infinite value")
        out[col] = v
    return out


def format_livelinkface(frames_time_s: np.ndarray, shapes: Mapping[str, np.ndarray],
                        head: Mapping[str, np.ndarray] | None = None, eyes: Mapping[str, np.ndarray] | None = None,
                        fps: float = 60.0, decimals: int = 10) -> str:
    """The CSV text; see :func:`write_livelinkface` (values with ``decimals`` places, 10 as the app writes)."""
    t = np.asarray(frames_time_s, dtype=np.float64).reshape(-1)
    n = len(t)
    if n == 0:
        raise FaceMapError("a Live Link Face CSV needs at least one frame")
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        raise FaceMapError("frame times must increase")
    rate = max(1, round(float(fps)))
    cols = _columns(shapes, ARKIT_SHAPES, n, "blendshape")
    cols.update(_columns(head, HEAD_COLUMNS, n, "head angle"))
    cols.update(_columns(eyes, EYE_COLUMNS, n, "eye angle"))
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(HEADER)
    count = str(len(ARKIT_SHAPES) + len(ANGLE_COLUMNS))
    names = HEADER[2:]
    for i in range(n):
        w.writerow([format_timecode(float(t[i]), rate), count, *(f"{cols[k][i]:.{decimals}f}" for k in names)])
    return out.getvalue()


def write_livelinkface(path: str | Path, frames_time_s: np.ndarray, shapes: Mapping[str, np.ndarray],
                       head: Mapping[str, np.ndarray] | None = None, eyes: Mapping[str, np.ndarray] | None = None,
                       fps: float = 60.0) -> None:
    """Write a Live Link Face CSV atomically: one row per time in ``frames_time_s`` (seconds, increasing).

    ``shapes``: ARKit blendshape weights by name (the app's ``EyeBlinkLeft`` or ARKit's ``eyeBlinkLeft``,
    any case); absent shapes are 0. ``head`` (HeadYaw/Pitch/Roll) and ``eyes`` (LeftEyeYaw..RightEyeRoll),
    absent columns 0. ``fps`` is the timecode's frame rate (rounded to a whole number).
    """
    from .files import write_text_atomic  # local: keeps this module importable alone in Blender

    text = format_livelinkface(frames_time_s, shapes, head, eyes, fps)
    write_text_atomic(path, text)


def guess_rate(max_frame: int) -> int:
    """The smallest standard timecode rate whose frame numbers reach ``max_frame``."""
    return next((r for r in STANDARD_RATES if r > max_frame), max_frame + 1)


def parse_livelinkface(text: str, source: str | Path = "", fps: float | None = None) -> LiveLinkFaceTake:
    """Parse Live Link Face CSV text; errors name ``source`` and the line."""
    p = source or None
    rows = [(i + 1, r) for i, r in enumerate(csv.reader(io.StringIO(text.lstrip("\ufeff")))) if r and any(
        c.strip() for c in r)]
    if not rows:
        raise FaceMapError("Live Link Face CSV is empty", p)
    header = [h.strip() for h in rows[0][1]]
    if [h.lower() for h in header[:2]] != ["timecode", "blendshapecount"]:
        raise FaceMapError(f"the header must start with 'Timecode,BlendShapeCount', found "
                           f"{','.join(header[:2])!r}", p, rows[0][0])
    names = header[2:]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup or any(not n for n in names):
        raise FaceMapError(f"the header has {'repeated columns ' + str(dup) if dup else 'an empty column name'}",
                           p, rows[0][0])
    if len(rows) < 2:
        raise FaceMapError("Live Link Face CSV has a header but no rows", p)
    n = len(rows) - 1
    values = np.zeros((n, len(names)))
    secs = np.zeros(n, dtype=np.int64)
    ff = np.zeros(n, dtype=np.int64)
    sub = np.zeros(n)
    for r, (line, row) in enumerate(rows[1:]):
        if len(row) != len(header):
            raise FaceMapError(f"row has {len(row)} fields but the header has {len(header)}", p, line)
        try:
            secs[r], ff[r], sub[r] = parse_timecode(row[0])
        except ValueError as e:
            raise FaceMapError(str(e), p, line) from None
        for j, cell in enumerate(row[2:]):
            try:
                values[r, j] = float(cell)
            except ValueError:
                raise FaceMapError(f"{names[j]}: not a number: {cell.strip()!r}", p, line) from None
            if not math.isfinite(values[r, j]):
                raise FaceMapError(f"{names[j]}: not a finite number: {cell.strip()!r}", p, line)
    rate = float(fps) if fps else float(guess_rate(int(ff.max())))
    time_s = secs + (ff + sub) / rate
    bad = np.nonzero(np.diff(time_s) <= 0)[0]
    if len(bad):
        raise FaceMapError(f"timecodes must increase (at {rate:g} fps)", p, rows[int(bad[0]) + 2][0])
    angles = {c.lower() for c in ANGLE_COLUMNS}
    shapes = {k: values[:, j] for j, k in enumerate(names) if k.lower() not in angles}
    head = {k: values[:, j] for j, k in enumerate(names) if k.lower() in angles}
    return LiveLinkFaceTake(time_s, shapes, head, rate, str(source))


def read_livelinkface_take(path: str | Path, fps: float | None = None) -> LiveLinkFaceTake:
    """Read a Live Link Face CSV as a :class:`LiveLinkFaceTake`; ``fps`` is the timecode's rate (default:
    the smallest standard rate above the largest frame number)."""
    from .files import read_text  # local: keeps this module importable alone in Blender

    return parse_livelinkface(read_text(path, "Live Link Face CSV file"), Path(path), fps)


def head_pose_columns(take: LiveLinkFaceTake) -> dict[str, np.ndarray]:
    """FaceMap's ``head_yaw``, ``head_pitch``, ``head_roll`` (degrees) of a take's head angles (degrees / 180).

    Empty if the file has no head angle columns. Signs are FaceMap's (``fit.headpose``) as
    :func:`livelinkface_head` writes them; an iPhone take's depend on the app's mirror setting.
    """
    cols = {k.lower(): v for k, v in take.head.items()}
    return {ours: np.asarray(cols[app.lower()], dtype=np.float64) * ANGLE_UNIT_DEGREES
            for app, ours in HEAD_POSE.items() if app.lower() in cols}


def livelinkface_head(columns: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The app's ``HeadYaw``, ``HeadPitch``, ``HeadRoll`` (degrees / 180) of FaceMap head pose columns (degrees)."""
    return {app: np.asarray(columns[ours], dtype=np.float64) / ANGLE_UNIT_DEGREES
            for app, ours in HEAD_POSE.items() if ours in columns}


def read_livelinkface(path: str | Path, fps: float | None = None
                      ) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``(time_s, shapes, head)`` of a Live Link Face CSV: seconds of the timecode, blendshape columns by
    the file's names, and the head and eye angle columns (HeadYaw..RightEyeRoll) by name."""
    take = read_livelinkface_take(path, fps)
    return take.time_s, take.shapes, take.head
