"""Proposing action labels (§2, Table 1) from landmark geometry, for a person to review.

One score per action (``rules.RULES``) from the geometric measures, taken from each clip's neutral frame (or,
with ``local``, its local rest level), smoothed and cut into segments by hysteresis, opposing actions flagged;
and whole-clip labels for a clip of one action (docs/notes/annotation.md)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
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
from .face_roles import FaceRoles, check_points, face_roles
from .measures import MEASURES, REST_MEASURES, geometric_measures, neutral_problems, pick_neutral_frame
from .neutral import RECORD_NEUTRAL, no_neutral
from .proposals_extended import (
    BLINKS,
    blink_beyond_squint,
    blink_thresholds,
    brief,
    companion_blinks,
    jaw_beyond_wrinkle,
    keep_blinks,
)
from .rules import DEFAULT, Thresholds, action_scores

Labels = dict[str, list[tuple[int, int]]]
Cut = dict[str, tuple[float, float]]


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
    neutral frames that do not look neutral, one line each; ``no_neutral``: one line when a piece has no neutral
    face at all (``neutral.no_neutral``) saying which and what to record instead, else ''. It unpacks as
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
    no_neutral: str = ""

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


def _pieces(p: np.ndarray, roles: FaceRoles, clips: Sequence[int] | None, cuts: bool) -> list[tuple[int, int]]:
    starts = list(clips or [])
    if cuts:
        starts += find_cuts(p, roles.rigid, roles.inter_ocular)
    return split_pieces(len(p), starts)


def _piece_measures(p: np.ndarray, roles: FaceRoles, pieces: Sequence[tuple[int, int]],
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
        ref = mine[0] if mine else a + pick_neutral_frame(part, roles)
        refs.append(ref)
        for k, v in geometric_measures(part, roles, ref - a).items():
            out[k][a:b + 1] = v
    if not any(np.isfinite(v).any() for v in out.values()):
        raise FaceMapError("no frame has landmarks, so there is no neutral frame")
    return out, refs


def _cuts(raw: Mapping[str, np.ndarray], t: Thresholds) -> tuple[Cut, Cut]:
    """Each action's (high, low) cut, and the score's noise floor (``noise_high``, ``noise_low`` times its
    frame-to-frame jitter): the cut is ``high`` / ``low`` (IOD), raised to the floor on a noisy take."""
    noise = {a: (t.noise_high * j, t.noise_low * j) for a, j in ((a, jitter(v)) for a, v in raw.items())}
    return {a: (max(t.high, hi), max(t.low, lo)) for a, (hi, lo) in noise.items()}, noise


def _quiet(scores: Mapping[str, np.ndarray], cuts: Cut, mouth_open: np.ndarray, t: Thresholds) -> np.ndarray:
    """Frames where every action score is below its ``low`` cut and the mouth is open no more than in
    speech (``speech_open``); NaN frames are not quiet."""
    with np.errstate(invalid="ignore"):
        quiet = np.all([s < cuts[a][1] for a, s in scores.items()], axis=0)
        return quiet & (mouth_open < t.speech_open)


def _local_scores(measures: Mapping[str, np.ndarray], base: np.ndarray, t: Thresholds
                  ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The smoothed action scores and the measures, both from the rest level ``base`` (F, K)."""
    local = {k: v - base[:, i] for i, (k, v) in enumerate(measures.items())}
    return {a: smooth_series(v, brief(a, t)[0]) for a, v in action_scores(local, t).items()}, local


def _rest(measures: dict[str, np.ndarray], pieces: list[tuple[int, int]], refs: list[int], cuts: Cut,
          t: Thresholds, local: bool, rounds: int = 2) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """(F, K) local baseline and the stretches at rest it comes from (docs/notes/annotation.md).

    Each piece starts from its neutral level: the median over the frames whose every measure lies within
    its tolerance (``baseline.tolerances`` of ``low``) of the neutral frame's (so one frame's landmark noise
    does not offset the piece). A frame is at rest when, measured from the baseline so far, every action
    score lies within its ``low`` cut of zero on either side (no action, nor its opposite), the mouth
    is closed (``mouth_open`` within ``low``), and every measure lies within ``high`` of the neutral level
    (a rest level never drifts as far as an action). The baseline follows the rest stretches
    (``baseline.local_baseline``); it is found ``rounds`` times, each from the last. Without ``local``:
    zero (every frame measured from its neutral frame), no stretches."""
    if not local:
        return np.zeros((len(next(iter(measures.values()))), len(measures))), []
    x = measure_matrix(measures, t.smooth)
    shape = [k in REST_MEASURES for k in measures]  # the rest is found on the face's shape
    tols = tolerances(x, t.low)
    level = np.zeros_like(x)
    for ref, (a, b) in zip(refs, pieces):
        part = x[a:b + 1]
        with np.errstate(invalid="ignore"):
            near = np.all((np.abs(part - x[ref]) <= tols)[:, shape], axis=1)
        level[a:b + 1] = np.nanmedian(part[near], axis=0) if near.any() else 0.0
    with np.errstate(invalid="ignore"):
        near_ref = np.all((np.abs(x - level) <= t.high)[:, shape], axis=1)
    base = level
    stretches: list[tuple[int, int]] = []
    for _ in range(rounds):
        scores, loc = _local_scores(measures, base, t)
        with np.errstate(invalid="ignore"):
            still = np.all([np.abs(v) < cuts[a][1] for a, v in scores.items()], axis=0)
            rest = near_ref & still & (np.abs(smooth_series(loc["mouth_open"], t.smooth)) < t.low)
        stretches = hysteresis_segments(np.where(rest, 1.0, 0.0), 0.5, 0.5, t.min_length, 0)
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


def resolve_opposites(labels: Mapping[str, list[tuple[int, int]]], scores: Mapping[str, np.ndarray], cuts: Cut,
                      min_length: int = 1) -> tuple[Labels, list[dict]]:
    """Frames proposed for both actions of an ``OPPOSITES`` pair go to the one whose score, over those frames,
    is further above its ``high`` cut. Returns new labels, and one flag per overlap:
    ``{"frames": [start, end], "actions": [a, b], "kept": a or b}``."""
    out = {k: list(v) for k, v in labels.items()}
    flags = []
    for a, b in OPPOSITES:
        for x, y in list(out.get(a, [])):
            for u, v in list(out.get(b, [])):
                s, e = max(x, u), min(y, v)
                if s > e:
                    continue
                ra = np.nanmean(scores[a][s:e + 1]) / cuts[a][0]
                rb = np.nanmean(scores[b][s:e + 1]) / cuts[b][0]
                keep, drop = (a, b) if ra >= rb else (b, a)
                out[drop] = _cut(out[drop], s, e, min_length)
                flags.append({"frames": [int(s), int(e)], "actions": [a, b], "kept": keep})
    return out, sorted(flags, key=lambda f: f["frames"])


def _segments(scores: Mapping[str, np.ndarray], cuts: Cut, deep: Mapping[str, float], t: Thresholds) -> Labels:
    """Each action's segments: hysteresis on its score (``cuts``), blinks kept where brief or deep."""
    out = {}
    for a, s in scores.items():
        segs = hysteresis_segments(s, *cuts[a], brief(a, t)[1], t.max_gap)
        out[a] = keep_blinks(segs, s, deep.get(a), t) if a in BLINKS else segs
    return out


def _thresholds(t: Thresholds, high: float | None, low: float | None, min_length: int | None,
                max_gap: int | None, smooth: int | None, noise_factor: float | None) -> Thresholds:
    given: dict[str, Any] = {"high": high, "low": low, "min_length": min_length, "max_gap": max_gap, "smooth": smooth}
    given |= {} if noise_factor is None else {"noise_high": noise_factor, "noise_low": 0.5 * noise_factor}
    return replace(t, **{k: v for k, v in given.items() if v is not None})


def propose_labels(points: np.ndarray, scheme: Scheme | str | None = None,
                   neutral_frame: int | Sequence[int | None] | None = None, high: float | None = None,
                   low: float | None = None, min_length: int | None = None, max_gap: int | None = None,
                   smooth: int | None = None, noise_factor: float | None = None, clips: Sequence[int] | None = None,
                   local: bool = False, cuts: bool = True, thresholds: Thresholds = DEFAULT) -> LabelProposal:
    """Propose action segments from landmark geometry (docs/notes/annotation.md).

    ``points``: (F, n, 2) in ``scheme``'s order, row i being frame i (NaN rows for missing frames: reindex a
    LandmarkSet first). ``clips``: first frames of the clips joined in ``points`` (each clip is a piece of its
    own); with ``cuts``, the take is also split where the face jumps (``baseline.find_cuts``). Each piece has
    its own neutral frame: ``neutral_frame`` (a frame, or one per piece) where given, else
    ``pick_neutral_frame`` of the piece. With ``local``, every measure is taken from its local rest level (the
    stretches at rest nearest in time, ``rest``), not from the neutral frame alone. ``thresholds``: the named
    thresholds (``rules.Thresholds``); ``high``, ``low``, ``min_length``, ``max_gap``, ``smooth`` and
    ``noise_factor`` (``noise_high``, half of it ``noise_low``) replace theirs.

    The steps, each a function of the last ones' results (none changes its arguments):
    1. pieces and their neutral frames, and each piece's measures from its neutral frame;
    2. the cuts: ``high`` / ``low`` raised to the scores' noise floor, the blinks' from the eyes' open level;
    3. the rest level (zero without ``local``) and the action scores from it (``rules.RULES``), smoothed;
    4. each action's segments by hysteresis (blinks kept where brief or deep);
    5. frames proposed for two opposing actions (``OPPOSITES``) given to the stronger, listed in ``flags``;
    6. the jaw beyond a nose wrinkle's raised upper lip, the blinks beyond an annoyed forehead's squint, both
       from 5's segments; then the other eye's blinks beside a brief blink, from those;
    7. neutral segments: every action score below ``low``, the mouth no more open than in speech
       (``speech_open``), which the model's neutral frames should cover; neutral frames that do not look
       neutral (``measures.neutral_problems``) are listed in ``warnings``.
    """
    t = _thresholds(thresholds, high, low, min_length, max_gap, smooth, noise_factor)
    roles = face_roles(scheme, np.shape(points)[1])
    p = check_points(points, roles)
    pieces = _pieces(p, roles, clips, cuts)
    measures, refs = _piece_measures(p, roles, pieces, neutral_frame)
    cut, noise = _cuts(action_scores(measures, t), t)
    blink_cut, deep = blink_thresholds(p, roles, refs, noise, t)
    cut |= blink_cut
    base, rest = _rest(measures, pieces, refs, cut, t, local)
    scores, loc = _local_scores(measures, base, t)
    labels, flags = resolve_opposites(_segments(scores, cut, deep, t), scores, cut, t.min_length)
    if "jaw_open" in scores and labels.get("nose_wrinkle"):
        scores["jaw_open"], labels["jaw_open"] = jaw_beyond_wrinkle(labels, loc, cut["jaw_open"], t)
    if labels.get("annoyed_forehead"):
        for a, (score, segs) in blink_beyond_squint(labels, loc, cut, deep, t).items():
            scores[a], labels[a] = score, segs
    labels |= companion_blinks(labels, scores, cut, t)
    quiet = _quiet(scores, cut, smooth_series(loc["mouth_open"], t.smooth), t)
    labels["neutral"] = hysteresis_segments(np.where(quiet, 1.0, 0.0), 0.5, 0.5, t.min_length, 0)
    peaks = {a: [int(x + np.nanargmax(scores[a][x:y + 1])) for x, y in labels[a]] for a in scores}
    peaks["neutral"] = [next((r for r in refs if a <= r <= b), (a + b) // 2) for a, b in labels["neutral"]]
    warnings = []
    for ref, (first, last) in zip(refs, pieces):
        if np.isfinite(p[ref]).all():
            for problem in neutral_problems(p[first:last + 1], ref - first, scheme=roles):
                warnings.append(f"neutral frame {ref} does not look neutral: {problem}")
    return LabelProposal(labels, measures, scores, refs[0], cut, peaks, refs, pieces,
                         {k: base[:, i] for i, k in enumerate(measures)}, flags, warnings, rest,
                         _no_neutral(p, roles, pieces, refs))


def _no_neutral(p: np.ndarray, roles: FaceRoles, pieces: Sequence[tuple[int, int]], refs: Sequence[int]) -> str:
    """One line when pieces of the take have no neutral face (``neutral.no_neutral``), else ''."""
    found = [((a, b), why) for ref, (a, b) in zip(refs, pieces) if np.isfinite(p[ref]).all()
             for why in [no_neutral(p[a:b + 1], roles, ref - a)] if why]
    if not found:
        return ""
    where = "this take" if len(pieces) == 1 else "frames " + ", ".join(f"{a}-{b}" for (a, b), _ in found)
    return (f"no frame of {where} is neutral ({found[0][1]}), so its proposals are measured from a face that is "
            f"not at rest: {RECORD_NEUTRAL}")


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


__all__ = ["OPPOSITES", "LabelProposal", "Thresholds", "action_scores", "format_measures_csv", "hysteresis_segments",
           "labels_for_clip", "propose_labels", "resolve_opposites", "write_measures_csv"]
