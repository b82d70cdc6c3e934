"""Proposing action labels (§2, Table 1) from landmark geometry, for a person to review.

The paper labelled by hand which frames of the training take show which action.
``propose_labels`` does a first pass automatically:

1. Pick a neutral frame (given, or the frame whose shape is nearest the median
   shape of the take: ``pick_neutral_frame``).
2. Remove rigid head motion: each frame is similarity-aligned (scale, rotation,
   translation) to the neutral frame on points that expressions hardly move
   (eye corners and nose bridge: ``RIGID_POINTS``).
3. Measure distances in the neutral face's own axes (x from the subject's right
   eye to the left eye, y up the face), in units of the neutral frame's
   inter-ocular distance (IOD), as changes from the neutral frame
   (``geometric_measures``; every measure is 0 at the neutral frame).
4. Combine measures into one score per action (``action_scores``; positive means
   "this action is showing"), smooth it, and cut segments by hysteresis
   thresholding: a segment is a run of frames whose score stays above ``low``,
   reaches ``high`` somewhere, and lasts ``min_length`` frames or more.
   Neutral segments are runs where every action score stays below ``low`` and
   the mouth is not open (talking is not neutral).

Only the first 68 points are used (iBUG 68 order), so 68-point landmarks and
77-point ones (iBUG 68 + 9 forehead points, ``facemap77`` or an extended
``ibug68``) both work. "Left" and "right" are the subject's own. Frames with no
landmarks (NaN) get NaN measures and are never in a segment.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.ndimage import median_filter

from ..actions import ACTIONS
from ..errors import FaceMapError
from ..io.files import write_bytes_atomic, write_text_atomic
from ..model.schemes import Scheme, load_scheme
from ..progress import Progress

#: Points that facial actions hardly move: eye corners (36, 39, 42, 45) and the nose bridge (27-30).
RIGID_POINTS: tuple[int, ...] = (27, 28, 29, 30, 36, 39, 42, 45)

RIGHT_BROW = (17, 18, 19, 20, 21)
LEFT_BROW = (22, 23, 24, 25, 26)
RIGHT_EYE_CORNERS = (36, 39)
LEFT_EYE_CORNERS = (42, 45)
INNER_BROW = (20, 21, 22, 23)
OUTER_BROW = (17, 18, 25, 26)

#: Documentation of every measure: (what, sign). All are in neutral-IOD units, 0 at the neutral frame.
MEASURES: dict[str, str] = {
    "left_brow_height": "height of the subject's left brow (22-26) over the left eye corners (42, 45); "
                        "positive = raised",
    "right_brow_height": "height of the subject's right brow (17-21) over the right eye corners (36, 39); "
                         "positive = raised",
    "brow_height": "mean of left_brow_height and right_brow_height; positive = raised",
    "inner_brow_height": "height of the inner brow ends (20-23) over the eye line; positive = raised",
    "outer_brow_height": "height of the outer brow ends (17, 18, 25, 26) over the eye line; positive = raised",
    "brow_obliqueness": "inner_brow_height - outer_brow_height; positive = inner ends raised (sad forehead)",
    "brow_distance": "distance between the inner brow ends (21, 22) across the face; positive = further apart, "
                     "negative = drawn together (annoyed)",
    "mouth_corner_spread": "distance between the mouth corners (48, 54); positive = wider (smile)",
    "mouth_corner_height": "height of the mouth corners (48, 54) over the mouth's vertical centre (51, 57, 62, 66); "
                           "positive = raised (smile), negative = lowered (frown)",
    "mouth_open": "gap between the inner lips (62, 66); positive = more open",
    "nose_lip_distance": "height of the nose bottom (33) over the top of the upper lip (51); positive = longer, "
                         "negative = shorter (nose wrinkle / upper lip raise)",
    "nostril_height": "height of the nostril wings (31, 35) over the eye line; positive = raised (nose wrinkle)",
}

#: How each action's score is made from the measures (positive = action present).
SCORES: dict[str, str] = {
    "surprised_forehead": "min(left_brow_height, right_brow_height): both brows raised",
    "smile": "mouth_corner_spread + mouth_corner_height - 0.5 * max(mouth_open, 0): the corners pulled out "
             "and up; an open mouth (talking) raises the corners over the lips' centre too, so only the part "
             "beyond it counts",
    "sad_forehead": "brow_obliqueness",
    "frown": "-mouth_corner_height - 0.5 * max(mouth_corner_spread, 0) - max(-nose_lip_distance, 0): corners "
             "down, not because the upper lip went up",
    "annoyed_forehead": "-brow_distance + max(min(-left_brow_height, -right_brow_height), 0)",
    "nose_wrinkle": "min(-nose_lip_distance - max(0.5 * mouth_corner_spread + mouth_corner_height, 0), "
                    "2 * nostril_height): the upper lip drawn "
                    "up to the nose beyond what a smile does, with the nostrils raised (pursed or stretched lips "
                    "shorten the nose-lip distance too, but do not raise the nostrils)",
    "left_brow_raise": "left_brow_height - max(right_brow_height, 0): the left brow more than the right",
    "left_brow_lower": "-left_brow_height - max(-right_brow_height, 0)",
    "right_brow_raise": "right_brow_height - max(left_brow_height, 0)",
    "right_brow_lower": "-right_brow_height - max(-left_brow_height, 0)",
}


def _as_scheme(scheme: Scheme | str | None, n_points: int) -> Scheme:
    if isinstance(scheme, Scheme):
        return scheme
    if scheme is None:
        scheme = "ibug68" if n_points == 68 else "facemap77"
    return load_scheme(scheme)


def _check_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 2 or p.shape[1] < 68:
        raise ValueError(f"points must be (F, 68 or more, 2) in iBUG 68 order, got {p.shape}")
    return p[:, :68]


def similarity_align(points: np.ndarray, target: np.ndarray, use: Sequence[int] = RIGID_POINTS) -> np.ndarray:
    """Each frame of ``points`` (F, n, 2) moved by the similarity transform that best maps its
    ``use`` points onto ``target``'s (n, 2) (least squares). NaN frames stay NaN."""
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    idx = list(use)
    z = p[:, idx, 0] + 1j * p[:, idx, 1]
    w = t[idx, 0] + 1j * t[idx, 1]
    zc = z - z.mean(axis=1, keepdims=True)
    wc = w - w.mean()
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.sum(np.conj(zc) * wc[None], axis=1) / np.sum(np.abs(zc) ** 2, axis=1)
    b = w.mean() - a * z.mean(axis=1)
    full = p[..., 0] + 1j * p[..., 1]
    out = a[:, None] * full + b[:, None]
    return np.stack([out.real, out.imag], axis=-1)


def pick_neutral_frame(points: np.ndarray, scheme: Scheme | str | None = None) -> int:
    """The most typical frame: nearest (after alignment) to the per-point median shape.

    Index into ``points``; frames with NaN are never picked.
    """
    p = _check_points(points)
    ok = np.isfinite(p).all(axis=(1, 2))
    if not ok.any():
        raise FaceMapError("no frame has landmarks, so there is no neutral frame")
    ref = p[int(np.argmax(ok))]
    for _ in range(2):
        al = similarity_align(p, ref)
        med = np.nanmedian(al[ok], axis=0)
        d = np.sqrt(np.sum((al - med[None]) ** 2, axis=2)).mean(axis=1)
        d[~ok] = np.inf
        best = int(np.argmin(d))
        ref = p[best]
    return best


def _neutral_shape(p: np.ndarray, neutral: int | np.ndarray) -> np.ndarray:
    if isinstance(neutral, int | np.integer):
        i = int(neutral)
        if not 0 <= i < len(p):
            raise FaceMapError(f"neutral frame {i} is outside the landmarks' frames 0..{len(p) - 1}")
        n = p[i]
    else:
        n = np.asarray(neutral, dtype=np.float64)[:68]
        if n.shape != (68, 2):
            raise ValueError(f"neutral shape must be (68 or more, 2), got {np.shape(neutral)}")
    if not np.isfinite(n).all():
        raise FaceMapError("the neutral frame has no landmarks: choose another (--neutral FRAME)")
    return n


def geometric_measures(points: np.ndarray, scheme: Scheme | str | None, neutral: int | np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame geometric measures of expression (see ``MEASURES`` for each one's sign).

    ``points``: (F, 68 or 77, 2), iBUG 68 order first. ``neutral``: an index into
    ``points`` or a neutral shape (68+, 2). Each measure is an (F,) array in units
    of the neutral frame's inter-ocular distance, after similarity-aligning each
    frame to the neutral frame on ``RIGID_POINTS``, minus its value at the
    neutral frame. NaN for frames without landmarks.

    ``brow_height`` (positive = brows raised) and ``mouth_corner_spread``
    (positive = mouth wider) are meant as independent checks of the brow-raise
    and smile trajectories.
    """
    p = _check_points(points)
    sch = _as_scheme(scheme, np.shape(points)[1])
    n = _neutral_shape(p, neutral)
    al = similarity_align(p, n)
    a, b = sch.inter_ocular
    iod = float(np.linalg.norm(n[b] - n[a]))
    if not iod > 0:
        raise FaceMapError("the neutral frame's inter-ocular distance is zero")
    right_c = n[list(RIGHT_EYE_CORNERS)].mean(axis=0)
    left_c = n[list(LEFT_EYE_CORNERS)].mean(axis=0)
    ex = (left_c - right_c) / max(float(np.linalg.norm(left_c - right_c)), 1e-9)
    up = np.array([ex[1], -ex[0]])  # image y grows downwards
    origin = 0.5 * (right_c + left_c)
    raw = _raw_measures(al, origin, ex, up, iod)
    at_neutral = _raw_measures(n[None], origin, ex, up, iod)
    out = {k: raw[k] - at_neutral[k][0] for k in raw}
    out["brow_height"] = 0.5 * (out["left_brow_height"] + out["right_brow_height"])
    out["brow_obliqueness"] = out["inner_brow_height"] - out["outer_brow_height"]
    return {k: out[k] for k in MEASURES}


def _raw_measures(al: np.ndarray, origin: np.ndarray, ex: np.ndarray, up: np.ndarray,
                  iod: float) -> dict[str, np.ndarray]:
    """Measures of aligned shapes (F, 68, 2) in the neutral face's axes, before subtracting the neutral's."""
    q = al - origin
    u = (q @ ex) / iod  # across the face, towards the subject's left
    v = (q @ up) / iod  # up the face

    def mv(idx: Sequence[int]) -> np.ndarray:
        return v[:, list(idx)].mean(axis=1)

    eye_line = mv(RIGHT_EYE_CORNERS + LEFT_EYE_CORNERS)
    return {
        "left_brow_height": mv(LEFT_BROW) - mv(LEFT_EYE_CORNERS),
        "right_brow_height": mv(RIGHT_BROW) - mv(RIGHT_EYE_CORNERS),
        "inner_brow_height": mv(INNER_BROW) - eye_line,
        "outer_brow_height": mv(OUTER_BROW) - eye_line,
        "brow_distance": u[:, 22] - u[:, 21],
        "mouth_corner_spread": np.hypot(u[:, 54] - u[:, 48], v[:, 54] - v[:, 48]),
        "mouth_corner_height": mv((48, 54)) - mv((51, 57, 62, 66)),
        "mouth_open": v[:, 62] - v[:, 66],
        "nose_lip_distance": v[:, 33] - v[:, 51],
        "nostril_height": mv((31, 35)) - eye_line,
    }


# ----------------------------------------------------------------------------------------------- scores


def action_scores(measures: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One score per action of Table 1 from ``geometric_measures`` (see ``SCORES``); positive = present."""
    m = measures
    lb, rb = m["left_brow_height"], m["right_brow_height"]
    spread, corner = m["mouth_corner_spread"], m["mouth_corner_height"]
    with np.errstate(invalid="ignore"):
        s = {
            "surprised_forehead": np.minimum(lb, rb),
            # an open mouth (talking) also raises the corners: only the part of the smile beyond it counts
            "smile": spread + corner - 0.5 * np.maximum(m["mouth_open"], 0.0),
            "sad_forehead": m["brow_obliqueness"],
            "frown": -corner - 0.5 * np.maximum(spread, 0.0) - np.maximum(-m["nose_lip_distance"], 0.0),
            "annoyed_forehead": -m["brow_distance"] + np.maximum(np.minimum(-lb, -rb), 0.0),
            "nose_wrinkle": np.minimum(-m["nose_lip_distance"] - np.maximum(0.5 * spread + corner, 0.0),
                                       2.0 * m["nostril_height"]),
            "left_brow_raise": lb - np.maximum(rb, 0.0),
            "left_brow_lower": -lb - np.maximum(-rb, 0.0),
            "right_brow_raise": rb - np.maximum(lb, 0.0),
            "right_brow_lower": -rb - np.maximum(-lb, 0.0),
        }
    return {a: s[a] for a in ACTIONS}


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Median filter that leaves NaN frames NaN (and does not spread them)."""
    if width <= 1:
        return x.copy()
    ok = np.isfinite(x)
    filled = np.where(ok, x, np.nanmedian(x) if ok.any() else 0.0)
    out = median_filter(filled, size=width, mode="nearest")
    out[~ok] = np.nan
    return out


def jitter(x: np.ndarray) -> float:
    """Robust frame-to-frame noise level of a measure (MAD of its differences / sqrt 2)."""
    d = np.diff(x)
    d = d[np.isfinite(d)]
    if len(d) < 2:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def hysteresis_segments(score: np.ndarray, high: float, low: float, min_length: int = 6,
                        max_gap: int = 2) -> list[tuple[int, int]]:
    """Inclusive (start, end) index ranges where ``score`` stays above ``low`` and reaches ``high``.

    Runs above ``low`` separated by at most ``max_gap`` frames (none of them NaN) are
    joined first; then runs that never reach ``high`` or are shorter than
    ``min_length`` frames are dropped. NaN is below every threshold.
    """
    s = np.asarray(score, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        above = s > low
    runs: list[list[int]] = []
    i, n = 0, len(s)
    while i < n:
        if above[i]:
            j = i
            while j + 1 < n and above[j + 1]:
                j += 1
            if runs and i - runs[-1][1] - 1 <= max_gap and np.isfinite(s[runs[-1][1] + 1:i]).all():
                runs[-1][1] = j
            else:
                runs.append([i, j])
            i = j + 1
        else:
            i += 1
    out = []
    for a, b in runs:
        if b - a + 1 >= min_length and np.nanmax(s[a:b + 1]) >= high:
            out.append((a, b))
    return out


@dataclass
class LabelProposal:
    """What ``propose_labels`` found.

    ``labels``: ``{action: [(start, end), ...]}`` for every action of ``ACTIONS``
    (possibly empty) plus ``"neutral"``, inclusive frame numbers, ready for
    ``labels.write_labels``. ``measures``: ``geometric_measures``; ``scores``: the
    smoothed action scores; ``peaks``: the frame of highest score in each segment.
    It unpacks as ``labels, measures = propose_labels(...)``.
    """

    labels: dict[str, list[tuple[int, int]]]
    measures: dict[str, np.ndarray]
    scores: dict[str, np.ndarray]
    neutral_frame: int
    thresholds: dict[str, tuple[float, float]]
    peaks: dict[str, list[int]] = field(default_factory=dict)

    def __iter__(self) -> Iterator[dict]:
        yield self.labels
        yield self.measures

    def summary(self) -> str:
        lines = [f"neutral frame {self.neutral_frame}"]
        for name, ranges in self.labels.items():
            frames = sum(b - a + 1 for a, b in ranges)
            shown = ", ".join(f"{a}-{b}" for a, b in ranges[:6]) + (" ..." if len(ranges) > 6 else "")
            lines.append(f"{name:>20}: {len(ranges)} segment(s), {frames} frames{'  ' + shown if ranges else ''}")
        return "\n".join(lines)


def propose_labels(points: np.ndarray, scheme: Scheme | str | None = None, neutral_frame: int | None = None,
                   high: float = 0.04, low: float = 0.02, min_length: int = 6, max_gap: int = 2,
                   smooth: int = 5, noise_factor: float = 3.0) -> LabelProposal:
    """Propose action segments from landmark geometry (see the module docstring).

    ``points``: (F, 68 or 77, 2), row i being frame i (NaN rows for missing
    frames: reindex a LandmarkSet first). ``neutral_frame``: the reference
    frame, or None to pick the most typical one (``pick_neutral_frame``).
    ``high`` / ``low``: hysteresis thresholds on the action scores, in
    inter-ocular distances; each is raised, per action, to at least
    ``noise_factor`` (``/2`` for ``low``) times the score's frame-to-frame
    jitter, so noisy landmarks do not make segments. ``min_length``: shortest
    segment, in frames. ``smooth``: median filter width, frames.
    Neutral segments are where every action score is below ``low`` and the mouth
    is not open by more than twice ``low`` (talking is not neutral).
    """
    p = _check_points(points)
    if neutral_frame is None:
        neutral_frame = pick_neutral_frame(p)
    measures = geometric_measures(points, scheme, int(neutral_frame))
    raw = action_scores(measures)
    scores = {a: _smooth(v, smooth) for a, v in raw.items()}
    labels: dict[str, list[tuple[int, int]]] = {}
    peaks: dict[str, list[int]] = {}
    thresholds: dict[str, tuple[float, float]] = {}
    for a, s in scores.items():
        j = jitter(raw[a])
        hi, lo = max(high, noise_factor * j), max(low, 0.5 * noise_factor * j)
        thresholds[a] = (hi, lo)
        segs = hysteresis_segments(s, hi, lo, min_length, max_gap)
        labels[a] = segs
        peaks[a] = [int(x + np.nanargmax(s[x:y + 1])) for x, y in segs]
    with np.errstate(invalid="ignore"):
        quiet = np.all([s < thresholds[a][1] for a, s in scores.items()], axis=0)
        quiet &= _smooth(measures["mouth_open"], smooth) < 2 * low
    neutral = hysteresis_segments(np.where(quiet, 1.0, 0.0), 0.5, 0.5, min_length, 0)
    labels["neutral"] = neutral
    peaks["neutral"] = [int(neutral_frame) if a <= neutral_frame <= b else (a + b) // 2 for a, b in neutral]
    return LabelProposal(labels, measures, scores, int(neutral_frame), thresholds, peaks)


# ----------------------------------------------------------------------------------------------- contact sheets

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


def _sheet_frames(ranges: Sequence[tuple[int, int]], per_segment: int) -> list[list[int]]:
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
                  neutral_frame: int | None, title: str) -> np.ndarray:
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
            label = f"neutral {f}" if kind == "neutral" else f"{name[:12]} {f}"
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


def write_contact_sheets(video_path: str | Path, points: np.ndarray, labels: Mapping[str, Sequence[tuple[int, int]]],
                         out_dir: str | Path, neutral_frame: int | None = None, per_segment: int = 5,
                         max_neutral_rows: int = 8) -> list[Path]:
    """One contact sheet PNG per action segment, ``out_dir/<action>_<start>-<end>.png``, and
    ``out_dir/neutral.png`` with a row for each of the first ``max_neutral_rows`` neutral
    segments. Reads the video once."""
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise FaceMapError("cannot write contact sheets here: it is a file, not a folder", d)
    parent = d.parent if str(d.parent) else Path(".")
    if not parent.is_dir():
        raise FaceMapError("cannot write here: the folder does not exist", parent)
    d.mkdir(exist_ok=True)
    segs = [(name, (int(a), int(b))) for name, rs in labels.items() if name != "neutral" for a, b in rs]
    plans = [(name, r, _sheet_frames([r], per_segment)[0]) for name, r in segs]
    neutral_ranges = [(int(a), int(b)) for a, b in labels.get("neutral", [])][:max_neutral_rows]
    neutral_rows = [("neutral", fs) for fs in _sheet_frames(neutral_ranges, per_segment)]
    wanted = {f for _, _, fs in plans for f in fs} | {f for _, fs in neutral_rows for f in fs}
    if neutral_frame is not None:
        wanted.add(int(neutral_frame))
    frames = _read_frames(video_path, wanted)
    out = []
    for name, (a, b), fs in plans:
        path = d / f"{name}_{a:06d}-{b:06d}.png"
        _write_png(path, _render_sheet(frames, points, [(name, fs)], neutral_frame, f"{name}: frames {a}-{b}"))
        out.append(path)
    if neutral_rows:
        path = d / "neutral.png"
        title = "neutral: " + ", ".join(f"{a}-{b}" for a, b in neutral_ranges)
        _write_png(path, _render_sheet(frames, points, neutral_rows, neutral_frame, title))
        out.append(path)
    return out


def format_measures_csv(proposal: LabelProposal, decimals: int = 5) -> str:
    """``frame``, every measure, then ``score_<action>`` for every action; empty where NaN."""
    names = list(proposal.measures)
    cols = [proposal.measures[k] for k in names] + [proposal.scores[a] for a in ACTIONS]
    header = ["frame"] + names + [f"score_{a}" for a in ACTIONS]
    lines = [",".join(header)]
    for i in range(len(cols[0])):
        vals = [("" if not np.isfinite(c[i]) else f"{c[i]:.{decimals}f}") for c in cols]
        lines.append(",".join([str(i)] + vals))
    return "\n".join(lines) + "\n"


def write_measures_csv(path: str | Path, proposal: LabelProposal) -> None:
    write_text_atomic(path, format_measures_csv(proposal))
