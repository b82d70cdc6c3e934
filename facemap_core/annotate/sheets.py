"""Contact sheets of proposed action segments (§2), for reviewing labels: frames cropped to the face with their
landmarks drawn, the action's own points highlighted."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from ..io.files import write_bytes_atomic
from ..progress import Progress
from .measures import LEFT_BROW, LEFT_EYE, RIGHT_BROW, RIGHT_EYE

#: Points drawn in the highlight colour for each action's sheets.
ACTION_POINTS: dict[str, tuple[int, ...]] = {
    "surprised_forehead": RIGHT_BROW + LEFT_BROW,
    "sad_forehead": RIGHT_BROW + LEFT_BROW,
    "annoyed_forehead": RIGHT_BROW + LEFT_BROW,
    "left_brow_raise": LEFT_BROW,
    "left_brow_lower": LEFT_BROW,
    "right_brow_raise": RIGHT_BROW,
    "right_brow_lower": RIGHT_BROW,
    "smile": tuple(range(48, 68)),
    "frown": tuple(range(48, 68)),
    "nose_wrinkle": (31, 32, 33, 34, 35, 48, 49, 50, 51, 52, 53, 54),
    "jaw_open": tuple(range(5, 12)) + tuple(range(48, 68)),
    "left_eye_blink": LEFT_EYE,
    "right_eye_blink": RIGHT_EYE,
}

THUMB = 200  # thumbnail side, pixels


def _read_frames(video_path: str | Path, wanted: set[int]) -> dict[int, np.ndarray]:
    """The frames numbered in ``wanted`` (decoding the video once, up to the last of them)."""
    from ..io.video import VideoReader

    out: dict[int, np.ndarray] = {}
    if not wanted:
        return out
    last = max(wanted)
    reader = VideoReader(video_path)
    bar = Progress(last + 1, "reading frames for contact sheets")
    try:
        for i, frame in enumerate(reader):
            if i in wanted:
                out[i] = frame
            bar.update()
            if i >= last:
                break
    finally:
        reader.close()
        bar.close()
    return out


def _sheet_frames(ranges: Sequence[Sequence[int]], per_segment: int) -> list[list[int]]:
    rows = []
    for a, b in ranges:
        k = min(per_segment, b - a + 1)
        rows.append(sorted({int(round(x)) for x in np.linspace(a, b, k)}))
    return rows


def _thumbnail(frame: np.ndarray | None, pts: np.ndarray | None, centre: np.ndarray, side: float, label: str,
               highlight: Sequence[int]) -> np.ndarray:
    s = THUMB / side
    m = np.array([[s, 0.0, THUMB / 2 - s * centre[0]], [0.0, s, THUMB / 2 - s * centre[1]]])
    if frame is None:
        img = np.full((THUMB, THUMB, 3), 40, np.uint8)
        cv2.putText(img, "no frame", (8, THUMB // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1, cv2.LINE_AA)
    else:
        img = cv2.warpAffine(frame, m, (THUMB, THUMB), flags=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=(40, 40, 40))
    if pts is not None and np.isfinite(pts).all():
        hl = set(highlight)
        q = pts[:, :2] @ m[:, :2].T + m[:, 2]
        for k, (x, y) in enumerate(q):
            colour = (0, 0, 255) if k in hl else (0, 220, 0)
            cv2.circle(img, (int(round(x)), int(round(y))), 2 if k in hl else 1, colour, -1, cv2.LINE_AA)
    elif frame is not None:
        cv2.putText(img, "no landmarks", (8, THUMB - 28), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 255), 1, cv2.LINE_AA)
    cv2.rectangle(img, (0, THUMB - 18), (THUMB, THUMB), (0, 0, 0), -1)
    cv2.putText(img, label, (4, THUMB - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def _render_sheet(frames: Mapping[int, np.ndarray], points: np.ndarray, rows: Sequence[tuple[str, list[int]]],
                  neutral_frame: int | None, title: str, offset: int = 0) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    shown = [f for _, fs in rows for f in fs] + ([neutral_frame] if neutral_frame is not None else [])
    ok = [f for f in shown if 0 <= f < len(p) and np.isfinite(p[f]).all()]
    if ok:
        ext = np.nanmax(p[ok], axis=1) - np.nanmin(p[ok], axis=1)
        side = 1.35 * float(np.max(ext))
    else:
        side = 200.0
    side = max(side, 16.0)
    n_cols = max(len(fs) for _, fs in rows) + (1 if neutral_frame is not None else 0)
    header = 26
    sheet = np.full((header + len(rows) * (THUMB + 4), n_cols * (THUMB + 4), 3), 255, np.uint8)
    cv2.putText(sheet, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    last_centre = np.array([side / 2, side / 2])
    for r, (name, fs) in enumerate(rows):
        cells = ([("neutral", neutral_frame)] if neutral_frame is not None else []) + [(name, f) for f in fs]
        for c, (kind, f) in enumerate(cells):
            pts = p[f] if 0 <= f < len(p) else None
            if pts is not None and np.isfinite(pts).all():
                last_centre = 0.5 * (np.nanmax(pts, axis=0) + np.nanmin(pts, axis=0))
            label = f"neutral {f + offset}" if kind == "neutral" else f"{name[:12]} {f + offset}"
            tile = _thumbnail(frames.get(f), pts, last_centre, side, label,
                              () if kind == "neutral" else ACTION_POINTS.get(name, ()))
            y0, x0 = header + r * (THUMB + 4), c * (THUMB + 4)
            sheet[y0:y0 + THUMB, x0:x0 + THUMB] = tile
    return sheet


def _write_png(path: str | Path, image: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise FaceMapError("cannot encode the contact sheet as PNG", path)
    write_bytes_atomic(path, buf.tobytes())


def contact_sheet_png(video_path: str | Path, points: np.ndarray,
                      ranges: Sequence[tuple[int, int]] | Mapping[str, Sequence[tuple[int, int]]],
                      out_png: str | Path, action: str = "", neutral_frame: int | None = None,
                      per_segment: int = 5) -> Path:
    """A PNG with one row per segment: the neutral frame (if given), then ``per_segment``
    frames spread over the segment, each cropped to the face with its landmarks drawn
    (the action's own points in red) and labelled with the action and frame number.

    ``ranges``: a list of inclusive (start, end) frame ranges (all of ``action``), or
    a ``{action: ranges}`` mapping. ``points[i]`` are frame i's landmarks.
    """
    if isinstance(ranges, Mapping):
        pairs = [(name, tuple(r)) for name, rs in ranges.items() for r in rs]
    else:
        pairs = [(action, tuple(r)) for r in ranges]
    if not pairs:
        raise FaceMapError("no segments to show on a contact sheet", out_png)
    rows = [(name, fs) for (name, _), fs in zip(pairs, _sheet_frames([r for _, r in pairs], per_segment))]
    wanted = {f for _, fs in rows for f in fs} | ({neutral_frame} if neutral_frame is not None else set())
    frames = _read_frames(video_path, wanted)
    title = f"{action or ', '.join(sorted({n for n, _ in pairs}))}: " + ", ".join(f"{a}-{b}" for _, (a, b) in pairs[:4])
    _write_png(out_png, _render_sheet(frames, points, rows, neutral_frame, title))
    return Path(out_png)


def nearest_frame(frames: Sequence[int], a: int, b: int) -> int | None:
    """The frame of ``frames`` nearest in time to the range a..b (inside it if one is), or None."""
    if not frames:
        return None
    return min(frames, key=lambda f: (max(a - f, 0, f - b), f))


def write_contact_sheets(video_path: str | Path, points: np.ndarray, labels: Mapping[str, Sequence[tuple[int, int]]],
                         out_dir: str | Path, neutral_frame: int | Sequence[int] | None = None, per_segment: int = 5,
                         max_neutral_rows: int = 8, frame_offset: int = 0, prefix: str = "") -> list[Path]:
    """One contact sheet PNG per action segment, ``out_dir/<prefix><action>_<start>-<end>.png``, and
    ``out_dir/<prefix>neutral.png`` with a row for each of the first ``max_neutral_rows`` neutral
    segments. Reads the video once.

    ``neutral_frame``: the frame shown first in every row, or several local neutral frames (each sheet
    shows the one nearest its segment). ``frame_offset``: the video's frame 0 is frame ``frame_offset``
    of ``labels`` and ``neutral_frame`` (a clip joined after others); ``points`` are the video's own.
    """
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise FaceMapError("cannot write contact sheets here: it is a file, not a folder", d)
    parent = d.parent if str(d.parent) else Path(".")
    if not parent.is_dir():
        raise FaceMapError("cannot write here: the folder does not exist", parent)
    d.mkdir(exist_ok=True)
    off = int(frame_offset)
    rest = [] if neutral_frame is None else [int(neutral_frame)] if isinstance(neutral_frame, int | np.integer) \
        else [int(f) for f in neutral_frame]
    rest = [f - off for f in rest if 0 <= f - off < len(points)]

    def local(rs: Sequence[tuple[int, int]]) -> list[tuple[int, int]]:
        return [(int(a) - off, int(b) - off) for a, b in rs if 0 <= int(a) - off and int(b) - off < len(points)]

    segs = [(name, r) for name, rs in labels.items() if name != "neutral" for r in local(rs)]
    plans = [(name, r, _sheet_frames([r], per_segment)[0], nearest_frame(rest, *r)) for name, r in segs]
    neutral_ranges = local(labels.get("neutral", []))[:max_neutral_rows]
    neutral_rows = [("neutral", fs) for fs in _sheet_frames(neutral_ranges, per_segment)]
    first = nearest_frame(rest, 0, 0)
    wanted = {f for _, _, fs, _ in plans for f in fs} | {f for _, fs in neutral_rows for f in fs}
    wanted |= {n for *_, n in plans if n is not None} | ({first} if first is not None else set())
    frames = _read_frames(video_path, wanted)
    out = []
    for name, (a, b), fs, n in plans:
        path = d / f"{prefix}{name}_{a + off:06d}-{b + off:06d}.png"
        _write_png(path, _render_sheet(frames, points, [(name, fs)], n,
                                       f"{name}: frames {a + off}-{b + off}", off))
        out.append(path)
    if neutral_rows:
        path = d / f"{prefix}neutral.png"
        title = "neutral: " + ", ".join(f"{a + off}-{b + off}" for a, b in neutral_ranges)
        _write_png(path, _render_sheet(frames, points, neutral_rows, first, title, off))
        out.append(path)
    return out


__all__ = ["ACTION_POINTS", "contact_sheet_png", "write_contact_sheets"]
