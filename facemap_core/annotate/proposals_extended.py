"""The extended actions' rules in ``labelling.propose_labels`` (§2's labels beyond Table 1: the jaw, the blinks).

A blink is brief and nearly closes the lids (``Thresholds.blink_*``), and the eyes blink together
(``companion_blinks``); a jaw opening is the inner lips parted by more than a nose wrinkle's drawn-up upper lip
parts them (``jaw_beyond_wrinkle``). Every function returns new labels and scores; none changes its arguments.
docs/notes/annotation.md, "Label proposals".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..io.labels import frames_mask
from .baseline import hysteresis_segments, smooth_series
from .face_roles import FaceRoles
from .measures import eye_openings
from .rules import RULES, Thresholds, squint, upper_lip_raise

Labels = dict[str, list[tuple[int, int]]]
Cut = dict[str, tuple[float, float]]

BLINKS = ("left_eye_blink", "right_eye_blink")


def brief(action: str, t: Thresholds) -> tuple[int, int]:
    """(smoothing width, shortest segment) for ``action``: a blink lasts a few frames (4-8 at 25 fps), so its are
    ``blink_smooth`` and ``blink_min_length``, at most the other actions' ``smooth`` and ``min_length``."""
    if action in BLINKS:
        return min(t.blink_smooth, t.smooth), min(t.blink_min_length, t.min_length)
    return t.smooth, t.min_length


def blink_thresholds(p: np.ndarray, roles: FaceRoles, refs: Sequence[int], noise: Mapping[str, tuple[float, float]],
                     t: Thresholds) -> tuple[Cut, dict[str, float]]:
    """Each blink's (high, low): where the eye's lids have closed by ``blink_brief`` and ``blink_brief_low`` of its
    open level, measured from its opening at the pieces' neutral frames; at least the score's ``noise`` floor.
    And per blink, the score of a ``blink_closed`` closing, which a segment longer than ``blink_brief_frames``
    must reach (``keep_blinks``). The open level is the larger of the neutral opening and the median over ``p``:
    a neutral frame's eyes may be half lowered, and a take may keep its eyes shut for long. Not the other
    actions' ``high``: a small eye's whole closing can be below it."""
    cut: Cut = {}
    deep: dict[str, float] = {}
    for action, eye, open_ in zip(BLINKS, eye_openings(p[list(refs)], roles), eye_openings(p, roles)):
        if action in noise and np.isfinite(eye).any():
            rest = float(np.nanmedian(eye))
            level = max(rest, float(np.nanmedian(open_)))
            hi, lo = noise[action]
            cut[action] = (_closed(rest, level, t.blink_brief, hi), _closed(rest, level, t.blink_brief_low, lo))
            deep[action] = _closed(rest, level, t.blink_closed, hi)
    return cut, deep


def _closed(rest: float, level: float, fraction: float, floor: float) -> float:
    """The blink score (how far the eye's opening has fallen from ``rest``) where the lids are closed by
    ``fraction`` of the open ``level``; at least ``floor``."""
    return max(floor, rest - (1.0 - fraction) * level)


def keep_blinks(segments: list[tuple[int, int]], score: np.ndarray, deep: float | None,
                t: Thresholds) -> list[tuple[int, int]]:
    """The blink segments that are brief (``blink_brief_frames``) or close the lids by ``blink_closed`` (score
    ``deep``, from ``blink_thresholds``); all of them without a ``deep``."""
    if deep is None:
        return list(segments)
    return [(a, b) for a, b in segments
            if b - a + 1 <= t.blink_brief_frames or np.nanmax(score[a:b + 1]) >= deep]


def jaw_beyond_wrinkle(labels: Mapping[str, list[tuple[int, int]]], local: Mapping[str, np.ndarray],
                       cut: tuple[float, float], t: Thresholds) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """``jaw_open``'s (score, segments) when, within the proposed nose wrinkles, its rule's score
    (``rules.jaw_open``) is at most the inner lips' gap beyond the upper lip's raise (``rules.upper_lip_raise``):
    a sneer bares the teeth with the jaw shut, and its parted lips belong to the nose wrinkle's mode.
    ``local``: the measures from the rest level. Elsewhere (speech, a jaw drop) the score is the rule's."""
    gap = local["inner_lip_gap"]
    wrinkle = frames_mask(dict(labels), "nose_wrinkle", np.arange(len(gap)))
    rule = RULES["jaw_open"](local, t)
    with np.errstate(invalid="ignore"):
        raw = np.where(wrinkle, np.minimum(rule, gap - np.maximum(upper_lip_raise(local, t), 0.0)), rule)
    smooth, shortest = brief("jaw_open", t)
    score = smooth_series(raw, smooth)
    return score, hysteresis_segments(score, *cut, shortest, t.max_gap)


def blink_beyond_squint(labels: Mapping[str, list[tuple[int, int]]], local: Mapping[str, np.ndarray],
                        cuts: Mapping[str, tuple[float, float]], deep: Mapping[str, float], t: Thresholds
                        ) -> dict[str, tuple[np.ndarray, list[tuple[int, int]]]]:
    """Each blink's (score, segments) when, within the proposed annoyed foreheads, it counts only the lids'
    closing beyond the frown's ``squint``: a strong frown narrows the eyes as much as shutting them does.
    Elsewhere a blink is the lids' closing alone: shutting the eyes draws the brows in a little, and
    subtracting that everywhere hides shut eyes. ``local``: the measures from the rest level."""
    frames = np.arange(len(local["brow_distance"]))
    sq = np.where(frames_mask(dict(labels), "annoyed_forehead", frames), squint(local), 0.0)
    out = {}
    for action in BLINKS:
        if action not in cuts:
            continue
        smooth, shortest = brief(action, t)
        with np.errstate(invalid="ignore"):
            score = smooth_series(RULES[action](local, t) - sq, smooth)
        segments = hysteresis_segments(score, *cuts[action], shortest, t.max_gap)
        out[action] = (score, keep_blinks(segments, score, deep.get(action), t))
    return out


def companion_blinks(labels: Mapping[str, list[tuple[int, int]]], scores: Mapping[str, np.ndarray],
                     cuts: Mapping[str, tuple[float, float]], t: Thresholds) -> dict[str, list[tuple[int, int]]]:
    """Each blink's segments with the other eye's brief blinks joined: where one eye's blink is brief
    (``blink_brief_frames``) and the other eye's lids close within it by its ``low`` threshold and by
    ``companion_share`` of the first eye's closing, the other eye blinks too (the eyes blink together, and a
    small or blurred eye's closing can stay under its ``high``). A wink is held, or closes the other eye much
    less."""
    pairs = (BLINKS, BLINKS[::-1])
    out = {a: list(labels.get(a, [])) for a in BLINKS}
    shortest = brief(BLINKS[0], t)[1]
    for action, other in pairs:
        if other not in scores or other not in cuts:
            continue
        score, low = np.nan_to_num(scores[other], nan=-np.inf), cuts[other][1]
        for a, b in labels.get(action, []):
            if b - a + 1 > t.blink_brief_frames or any(s <= b and a <= e for s, e in labels.get(other, [])):
                continue
            own = np.nan_to_num(scores[action][a:b + 1], nan=-np.inf).max()
            peak = a + int(np.argmax(score[a:b + 1]))
            if not np.isfinite(own) or score[peak] < max(low, t.companion_share * own):
                continue
            lo, hi = peak, peak
            while lo > a and score[lo - 1] >= low:
                lo -= 1
            while hi < b and score[hi + 1] >= low:
                hi += 1
            if hi - lo + 1 >= shortest:
                out[other] = sorted([*out[other], (lo, hi)])
    return out


__all__ = ["BLINKS", "blink_beyond_squint", "blink_thresholds", "brief", "companion_blinks", "jaw_beyond_wrinkle",
           "keep_blinks"]
