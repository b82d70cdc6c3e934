"""Proposing action labels (§2, Table 1) from landmark geometry, for a person to review.

One score per action from the geometric measures, taken from each clip's neutral frame (or, with
``local``, its local rest level), smoothed and cut into segments by hysteresis, opposing actions
flagged; and whole-clip labels for a clip of one action (docs/notes/annotation.md)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..actions import DEFAULT_ACTIONS
from ..errors import FaceMapError
from ..io.files import write_text_atomic
from ..model.schemes import Scheme
from .baseline import (
    find_cuts,
    hysteresis_segments,
    jitter,
    local_baseline,
    measure_matrix,
    smooth_series,
    split_pieces,
    tolerances,
)
from .measures import MEASURES, REST_MEASURES, check_points, geometric_measures, neutral_problems, pick_neutral_frame
from .proposals_extended import (
    BLINK_CLOSED,
    BRIEF,
    blink_beyond_squint,
    blink_thresholds,
    brief,
    companion_blinks,
    jaw_beyond_wrinkle,
    keep_blinks,
)

#: How far the mouth corners' heights may differ (inter-ocular distances) before a smile counts as lopsided.
ASYMMETRY_SLACK = 0.02

#: How far the mouth corners drop below the nose per inter-ocular distance the jaw opens (no frown in that).
JAW_DROP = 0.75

#: How far the mouth opens in speech (inter-ocular distances): a neutral frame may be this open (talking is
#: no action of Table 1, and the model's neutral frames should cover it), not more (a jaw drop, a yawn).
SPEECH_OPEN = 0.1

#: How each action's score is made from the measures (positive = action present).
SCORES: dict[str, str] = {
    "surprised_forehead": "min(left_brow_height, right_brow_height): both brows raised",
    "smile": "1.5 * min(mouth_corner_spread, 2 * mouth_corner_height) - lopsided: the corners pulled out and up "
             "(both: a mouth stretched or pressed wider without raising its corners, or opened by a jaw drop, is "
             "not a smile), on both sides (lopsided = how far |mouth_corner_asymmetry| exceeds ASYMMETRY_SLACK: a "
             "one-sided lip pull is not a smile); 1.5 * min(...) is spread + height when the spread is twice the "
             "height",
    "sad_forehead": "brow_obliqueness",
    "frown": "max(-mouth_corner_height, -mouth_corner_lift - 0.75 * max(mouth_open, 0)) "
             "- 0.5 * max(mouth_corner_spread, 0) - max(-nose_lip_distance, 0): the corners down, below the lips' "
             "centre or with the whole mouth (beyond what opening the jaw lowers them, JAW_DROP), not because the "
             "upper lip went up",
    "annoyed_forehead": "-brow_distance + max(min(-left_brow_height, -right_brow_height), 0)",
    "nose_wrinkle": "min(-nose_lip_distance - max(0.5 * mouth_corner_spread + mouth_corner_height "
                    "- lopsided, 0), 2 * nostril_height): the upper lip drawn up to the nose beyond "
                    "what a smile does, with the nostrils raised (pursed or stretched lips shorten the nose-lip "
                    "distance too, but do not raise the nostrils)",
    "left_brow_raise": "left_brow_height - max(right_brow_height, 0): the left brow more than the right",
    "left_brow_lower": "-left_brow_height - max(-right_brow_height, 0)",
    "right_brow_raise": "right_brow_height - max(left_brow_height, 0)",
    "right_brow_lower": "-right_brow_height - max(-left_brow_height, 0)",
    "jaw_open": "inner_lip_gap: the inner lips apart (a jaw drop, and speech); within a proposed nose wrinkle, "
                "less its upper_lip_raise (proposals_extended.jaw_beyond_wrinkle: a sneer bares the teeth with "
                "the jaw shut)",
    "left_eye_blink": "-left_eye_opening: the subject's left eye's lids closing (thresholds: BLINK_CLOSED of its "
                      "open level, or BLINK_BRIEF_CLOSED for at most BLINK_BRIEF_FRAMES frames, "
                      "proposals_extended.blink_thresholds); within a proposed annoyed forehead, less "
                      "how far the brows came together or both down (a frown's squint; "
                      "proposals_extended.blink_beyond_squint)",
    "right_eye_blink": "-right_eye_opening, as the left",
}


def upper_lip_raise(measures: Mapping[str, np.ndarray]) -> np.ndarray:
    """How far the upper lip is drawn up to the nose beyond what a smile raises it (nose_wrinkle's first term)."""
    m = measures
    with np.errstate(invalid="ignore"):
        lopsided = np.maximum(np.abs(m["mouth_corner_asymmetry"]) - ASYMMETRY_SLACK, 0.0)
        return -m["nose_lip_distance"] - np.maximum(0.5 * m["mouth_corner_spread"] + m["mouth_corner_height"]
                                                    - lopsided, 0.0)


def action_scores(measures: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One score per action of ``DEFAULT_ACTIONS`` that has one (``SCORES``), from ``geometric_measures``; positive =
    present."""
    m = measures
    lb, rb = m["left_brow_height"], m["right_brow_height"]
    spread, corner = m["mouth_corner_spread"], m["mouth_corner_height"]
    with np.errstate(invalid="ignore"):
        lopsided = np.maximum(np.abs(m["mouth_corner_asymmetry"]) - ASYMMETRY_SLACK, 0.0)
        s = {
            "surprised_forehead": np.minimum(lb, rb),
            "smile": 1.5 * np.minimum(spread, 2.0 * corner) - lopsided,
            "sad_forehead": m["brow_obliqueness"],
            "frown": np.maximum(-corner, -m["mouth_corner_lift"] - JAW_DROP * np.maximum(m["mouth_open"], 0.0))
                     - 0.5 * np.maximum(spread, 0.0) - np.maximum(-m["nose_lip_distance"], 0.0),
            "annoyed_forehead": -m["brow_distance"] + np.maximum(np.minimum(-lb, -rb), 0.0),
            "nose_wrinkle": np.minimum(upper_lip_raise(m), 2.0 * m["nostril_height"]),
            "left_brow_raise": lb - np.maximum(rb, 0.0),
            "left_brow_lower": -lb - np.maximum(-rb, 0.0),
            "right_brow_raise": rb - np.maximum(lb, 0.0),
            "right_brow_lower": -rb - np.maximum(-lb, 0.0),
            "jaw_open": m["inner_lip_gap"],
            "left_eye_blink": -m["left_eye_opening"],
            "right_eye_blink": -m["right_eye_opening"],
        }
    return {a: s[a] for a in DEFAULT_ACTIONS if a in s}


#: Pairs of actions that cannot show at once: frames proposed for both are flagged and given to one.
OPPOSITES: tuple[tuple[str, str], ...] = (("smile", "frown"), ("surprised_forehead", "annoyed_forehead"),
                                          ("left_brow_raise", "left_brow_lower"),
                                          ("right_brow_raise", "right_brow_lower"))


@dataclass
class LabelProposal:
    """What ``propose_labels`` found.

    ``labels``: ``{action: [(start, end), ...]}`` for every action of ``DEFAULT_ACTIONS``
    (possibly empty) plus ``"neutral"``, inclusive frame numbers, ready for
    ``labels.write_labels``. ``measures``: ``geometric_measures`` of each piece
    (0 at its neutral frame); ``baseline``: each measure's local rest level, which
    the ``scores`` (smoothed action scores) are measured from; ``peaks``: the frame
    of highest score in each segment. ``pieces``: inclusive frame ranges (clips, or
    parts of a take split at a cut), ``neutral_frames`` their neutral frames
    (``neutral_frame`` is the first); ``rest``: the stretches at rest the baseline
    comes from. ``flags``: frames proposed for two opposing actions (``OPPOSITES``),
    each ``{"frames": [start, end], "actions": [a, b], "kept": a}``; ``warnings``:
    neutral frames that do not look neutral, one line each. It unpacks as
    ``labels, measures = propose_labels(...)``.
    """

    labels: dict[str, list[tuple[int, int]]]
    measures: dict[str, np.ndarray]
    scores: dict[str, np.ndarray]
    neutral_frame: int
    thresholds: dict[str, tuple[float, float]]
    peaks: dict[str, list[int]] = field(default_factory=dict)
    neutral_frames: list[int] = field(default_factory=list)
    pieces: list[tuple[int, int]] = field(default_factory=list)
    baseline: dict[str, np.ndarray] = field(default_factory=dict)
    flags: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    rest: list[tuple[int, int]] = field(default_factory=list)

    def __iter__(self) -> Iterator[dict]:
        yield self.labels
        yield self.measures

    @property
    def rest_frames(self) -> list[int]:
        """Local neutral frames: each piece's neutral frame and the middle of each rest stretch."""
        mids = [(a + b) // 2 for a, b in self.rest]
        return sorted(set(mids) | set(self.neutral_frames or [self.neutral_frame]))

    def summary(self) -> str:
        frames = self.neutral_frames or [self.neutral_frame]
        lines = [f"neutral frame {frames[0]}" if len(frames) == 1 else
                 "neutral frames " + ", ".join(f"{n} (frames {a}-{b})" for n, (a, b) in zip(frames, self.pieces))]
        for name, ranges in self.labels.items():
            n = sum(b - a + 1 for a, b in ranges)
            shown = ", ".join(f"{a}-{b}" for a, b in ranges[:6]) + (" ..." if len(ranges) > 6 else "")
            lines.append(f"{name:>20}: {len(ranges)} segment(s), {n} frames{'  ' + shown if ranges else ''}")
        return "\n".join(lines)


def _pieces(p: np.ndarray, clips: Sequence[int] | None, cuts: bool) -> list[tuple[int, int]]:
    starts = list(clips or [])
    if cuts:
        iod = np.linalg.norm(p[:, 45] - p[:, 36], axis=1)
        if np.isfinite(iod).any():
            starts += find_cuts(p, float(np.nanmedian(iod)))
    return split_pieces(len(p), starts)


def _piece_measures(p: np.ndarray, scheme: Scheme | str | None, pieces: Sequence[tuple[int, int]],
                    neutral_frame: int | Sequence[int | None] | None) -> tuple[dict[str, np.ndarray], list[int]]:
    """Each piece's measures against its own neutral frame (given, or ``pick_neutral_frame`` of the piece)."""
    given = [neutral_frame] if isinstance(neutral_frame, int | np.integer) else list(neutral_frame or [])
    out = {k: np.full(len(p), np.nan) for k in MEASURES}
    refs = []
    for a, b in pieces:
        mine = [int(f) for f in given if f is not None and a <= int(f) <= b]
        part = p[a:b + 1]
        if not np.isfinite(part).all(axis=(1, 2)).any():
            refs.append(a)
            continue
        ref = mine[0] if mine else a + pick_neutral_frame(part, scheme)
        refs.append(ref)
        for k, v in geometric_measures(part, scheme, ref - a).items():
            out[k][a:b + 1] = v
    if not any(np.isfinite(v).any() for v in out.values()):
        raise FaceMapError("no frame has landmarks, so there is no neutral frame")
    return out, refs


def _quiet(scores: Mapping[str, np.ndarray], thresholds: Mapping[str, tuple[float, float]],
           mouth_open: np.ndarray) -> np.ndarray:
    """Frames where every action score is below its ``low`` threshold and the mouth is open no more than in
    speech (``SPEECH_OPEN``); NaN frames are not quiet."""
    with np.errstate(invalid="ignore"):
        quiet = np.all([s < thresholds[a][1] for a, s in scores.items()], axis=0)
        return quiet & (mouth_open < SPEECH_OPEN)


def _local_scores(measures: Mapping[str, np.ndarray], base: np.ndarray, smooth: int
                  ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    local = {k: v - base[:, i] for i, (k, v) in enumerate(measures.items())}
    return {a: smooth_series(v, brief(a, smooth, 0)[0]) for a, v in action_scores(local).items()}, local


def _rest(measures: dict[str, np.ndarray], pieces: list[tuple[int, int]], refs: list[int],
          thresholds: Mapping[str, tuple[float, float]], low: float, high: float, min_length: int, smooth: int,
          local: bool, rounds: int = 2) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """(F, K) local baseline and the stretches at rest it comes from (docs/notes/annotation.md).

    Each piece starts from its neutral level: the median over the frames whose every measure lies within
    its tolerance (``baseline.tolerances`` of ``low``) of the neutral frame's (so one frame's landmark noise
    does not offset the piece). A frame is at rest when, measured from the baseline so far, every action
    score lies within its ``low`` threshold of zero on either side (no action, nor its opposite), the mouth
    is closed (``mouth_open`` within ``low``), and every measure lies within ``high`` of the neutral level
    (a rest level never drifts as far as an action). The baseline follows the rest stretches
    (``baseline.local_baseline``); it is found ``rounds`` times, each from the last. Without ``local``:
    zero (every frame measured from its neutral frame), no stretches."""
    x = measure_matrix(measures, smooth)
    shape = [k in REST_MEASURES for k in measures]  # the rest is found on the face's shape
    tols = tolerances(x, low)
    level = np.zeros_like(x)
    for ref, (a, b) in zip(refs, pieces):
        part = x[a:b + 1]
        with np.errstate(invalid="ignore"):
            near = np.all((np.abs(part - x[ref]) <= tols)[:, shape], axis=1)
        level[a:b + 1] = np.nanmedian(part[near], axis=0) if near.any() else 0.0
    if not local:
        return np.zeros_like(x), []
    with np.errstate(invalid="ignore"):
        near_ref = np.all((np.abs(x - level) <= high)[:, shape], axis=1)
    base = level
    stretches: list[tuple[int, int]] = []
    for _ in range(rounds):
        scores, loc = _local_scores(measures, base, smooth)
        with np.errstate(invalid="ignore"):
            still = np.all([np.abs(v) < thresholds[a][1] for a, v in scores.items()], axis=0)
            rest = near_ref & still & (np.abs(smooth_series(loc["mouth_open"], smooth)) < low)
        stretches = hysteresis_segments(np.where(rest, 1.0, 0.0), 0.5, 0.5, min_length, 0)
        found = local_baseline(x, stretches, pieces)
        has = np.zeros(len(x), dtype=bool)
        for a, b in pieces:
            has[a:b + 1] = any(a <= s and e <= b for s, e in stretches)
        base = np.where(has[:, None], found, level)
    return base, stretches


def _cut(ranges: list[tuple[int, int]], a: int, b: int, min_length: int) -> list[tuple[int, int]]:
    """``ranges`` without frames a..b (pieces shorter than ``min_length`` dropped)."""
    out = []
    for x, y in ranges:
        for s, e in ((x, min(y, a - 1)), (max(x, b + 1), y)):
            if e - s + 1 >= max(min_length, 1):
                out.append((s, e))
    return out


def resolve_opposites(labels: dict[str, list[tuple[int, int]]], scores: Mapping[str, np.ndarray],
                      thresholds: Mapping[str, tuple[float, float]], min_length: int = 1) -> list[dict]:
    """Frames proposed for both actions of an ``OPPOSITES`` pair go to the one whose score, over those frames,
    is further above its ``high`` threshold; ``labels`` is changed in place. Returns one flag per overlap:
    ``{"frames": [start, end], "actions": [a, b], "kept": a or b}``."""
    flags = []
    for a, b in OPPOSITES:
        for x, y in list(labels.get(a, [])):
            for u, v in list(labels.get(b, [])):
                s, e = max(x, u), min(y, v)
                if s > e:
                    continue
                ra = np.nanmean(scores[a][s:e + 1]) / thresholds[a][0]
                rb = np.nanmean(scores[b][s:e + 1]) / thresholds[b][0]
                keep, drop = (a, b) if ra >= rb else (b, a)
                labels[drop] = _cut(labels[drop], s, e, min_length)
                flags.append({"frames": [int(s), int(e)], "actions": [a, b], "kept": keep})
    return sorted(flags, key=lambda f: f["frames"])


def propose_labels(points: np.ndarray, scheme: Scheme | str | None = None,
                   neutral_frame: int | Sequence[int | None] | None = None, high: float = 0.04, low: float = 0.02,
                   min_length: int = 6, max_gap: int = 2, smooth: int = 5, noise_factor: float = 3.0,
                   clips: Sequence[int] | None = None, local: bool = False, cuts: bool = True) -> LabelProposal:
    """Propose action segments from landmark geometry (docs/notes/annotation.md).

    ``points``: (F, 68 or 77, 2), row i being frame i (NaN rows for missing
    frames: reindex a LandmarkSet first). ``clips``: first frames of the clips
    joined in ``points`` (each clip is a piece of its own); with ``cuts``, the take
    is also split where the face jumps (``baseline.find_cuts``). Each piece has its
    own neutral frame: ``neutral_frame`` (a frame, or one per piece) where given,
    else ``pick_neutral_frame`` of the piece. With ``local``, every measure is taken
    from its local rest level (the stretches at rest nearest in time, ``rest``),
    not from the neutral frame alone.
    ``high`` / ``low``: hysteresis thresholds on the action scores, in
    inter-ocular distances; each is raised, per action, to at least
    ``noise_factor`` (``/2`` for ``low``) times the score's frame-to-frame
    jitter, so noisy landmarks do not make segments. ``min_length``: shortest
    segment, in frames. ``smooth``: median filter width, frames.
    Neutral segments are where every action score is below ``low``: no action of
    Table 1, though the mouth may be as open as in speech (``SPEECH_OPEN``), which
    the model's neutral frames should cover; a jaw drop is not neutral. Frames proposed for two opposing actions
    go to one of them and are listed in ``flags``; neutral frames that do not look
    neutral (``measures.neutral_problems``) are listed in ``warnings``.
    """
    p = check_points(points)
    pieces = _pieces(p, clips, cuts)
    measures, refs = _piece_measures(p, scheme, pieces, neutral_frame)
    raw = action_scores(measures)
    jitters = {a: jitter(v) for a, v in raw.items()}
    noise = {a: (noise_factor * j, 0.5 * noise_factor * j) for a, j in jitters.items()}
    thresholds = {a: (max(high, j), max(low, k)) for a, (j, k) in noise.items()}
    deep = blink_thresholds(p, refs, thresholds, noise)
    base, rest = _rest(measures, pieces, refs, thresholds, low, high, min_length, smooth, local)
    scores, loc = _local_scores(measures, base, smooth)
    labels: dict[str, list[tuple[int, int]]] = {}
    for a, s in scores.items():
        labels[a] = keep_blinks(hysteresis_segments(s, *thresholds[a], brief(a, smooth, min_length)[1], max_gap),
                                s, deep.get(a))
    flags = resolve_opposites(labels, scores, thresholds, min_length)
    jaw_beyond_wrinkle(labels, scores, loc["inner_lip_gap"], upper_lip_raise(loc), thresholds, smooth, min_length,
                       max_gap)
    blink_beyond_squint(labels, scores, loc, thresholds, smooth, min_length, max_gap, deep)
    companion_blinks(labels, scores, thresholds, brief("left_eye_blink", smooth, min_length)[1])
    quiet = _quiet(scores, thresholds, smooth_series(loc["mouth_open"], smooth))
    labels["neutral"] = hysteresis_segments(np.where(quiet, 1.0, 0.0), 0.5, 0.5, min_length, 0)
    peaks = {a: [int(x + np.nanargmax(scores[a][x:y + 1])) for x, y in labels[a]] for a in scores}
    peaks["neutral"] = [next((r for r in refs if a <= r <= b), (a + b) // 2) for a, b in labels["neutral"]]
    warnings = []
    for ref, (first, last) in zip(refs, pieces):
        if np.isfinite(p[ref]).all():
            for problem in neutral_problems(p[first:last + 1], ref - first, scheme=scheme):
                warnings.append(f"neutral frame {ref} does not look neutral: {problem}")
    return LabelProposal(labels, measures, scores, refs[0], thresholds, peaks, refs, pieces,
                         {k: base[:, i] for i, k in enumerate(measures)}, flags, warnings, rest)


def labels_for_clip(points: np.ndarray, action: str, scheme: Scheme | str | None = None,
                    neutral_frame: int | None = None, apex: float = 0.5, high: float = 0.04, low: float = 0.02,
                    min_length: int = 6, smooth: int = 5) -> dict[str, list[tuple[int, int]]]:
    """Whole-clip labels for a clip known to show one ``action`` (say, a clip recorded as "smile"):
    ``{action: apex ranges, "neutral": neutral ranges}``, inclusive frame numbers of the clip, ready for
    ``io.labels.write_labels`` (shift them with ``io.labels.shift_labels`` to join clips).

    The clip is measured as ``propose_labels`` does (local rest levels from its neutral frame); the
    neutral frame is ``neutral_frame`` if given, else picked (``pick_neutral_frame``) among the frames
    where ``action`` is weakest (its score within ``low`` of the clip's 20th percentile), since a clip
    of one action may show it for more than half its frames. The apex frames are those whose score for ``action`` reaches ``apex`` times
    the clip's highest score (and at least ``high``); the neutral frames are the clip's neutral segments
    (every action score below ``low`` for ``min_length`` frames). A FaceMapError if the score never
    reaches ``high``: the clip does not show the action (or its neutral frame is wrong).
    """
    if action not in DEFAULT_ACTIONS:
        raise FaceMapError(f"unknown action {action!r}; known actions are {list(DEFAULT_ACTIONS)}")
    kw: dict[str, Any] = {"high": high, "low": low, "min_length": min_length, "smooth": smooth, "cuts": False}
    if neutral_frame is None:
        first = propose_labels(points, scheme, **kw).scores[action]
        with np.errstate(invalid="ignore"):
            weakest = first <= np.nanpercentile(first, 20) + low
        neutral_frame = pick_neutral_frame(points, scheme, among=weakest)
    prop = propose_labels(points, scheme, neutral_frame, **kw)
    s = prop.scores[action]
    hi = prop.thresholds[action][0]
    peak = float(np.nanmax(s)) if np.isfinite(s).any() else float("nan")
    if not peak >= hi:
        raise FaceMapError(f"the clip does not show {action}: its score peaks at {peak:.3f} inter-ocular distances, "
                           f"below {hi:.3f} (measured from neutral frame {prop.neutral_frame}); check the clip, "
                           "or give its neutral frame")
    cut = max(apex * peak, hi)
    return {action: hysteresis_segments(s, cut, cut, 1, 2), "neutral": list(prop.labels["neutral"])}


def format_measures_csv(proposal: LabelProposal, decimals: int = 5) -> str:
    """``frame``, every measure, then ``score_<action>`` for every action; empty where NaN."""
    names = list(proposal.measures)
    scored = [a for a in DEFAULT_ACTIONS if a in proposal.scores]
    cols = [proposal.measures[k] for k in names] + [proposal.scores[a] for a in scored]
    header = ["frame"] + names + [f"score_{a}" for a in scored]
    lines = [",".join(header)]
    for i in range(len(cols[0])):
        vals = [("" if not np.isfinite(c[i]) else f"{c[i]:.{decimals}f}") for c in cols]
        lines.append(",".join([str(i)] + vals))
    return "\n".join(lines) + "\n"


def write_measures_csv(path: str | Path, proposal: LabelProposal) -> None:
    write_text_atomic(path, format_measures_csv(proposal))


__all__ = ["ASYMMETRY_SLACK", "BLINK_CLOSED", "BRIEF", "JAW_DROP", "SPEECH_OPEN", "OPPOSITES", "SCORES", "LabelProposal",
           "action_scores", "format_measures_csv", "upper_lip_raise",
           "hysteresis_segments", "jitter", "labels_for_clip", "propose_labels", "resolve_opposites",
           "write_measures_csv"]
