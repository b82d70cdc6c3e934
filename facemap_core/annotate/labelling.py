"""Proposing action labels (§2, Table 1) from landmark geometry, for a person to review: one score per action
from the geometric measures, smoothed and cut into segments by hysteresis (docs/notes/annotation.md)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter

from ..actions import ACTIONS
from ..io.files import write_text_atomic
from ..model.schemes import Scheme
from .measures import check_points, geometric_measures, pick_neutral_frame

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
    """Propose action segments from landmark geometry (docs/notes/annotation.md).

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
    p = check_points(points)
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


__all__ = ["SCORES", "LabelProposal", "action_scores", "format_measures_csv", "hysteresis_segments", "jitter",
           "propose_labels", "write_measures_csv"]
