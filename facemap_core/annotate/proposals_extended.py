"""The extended actions' rules in ``labelling.propose_labels`` (§2's labels beyond Table 1: the jaw, the blinks).

A blink is brief and nearly closes the lids (``BRIEF``, ``BLINK_CLOSED``), and the eyes blink together
(``companion_blinks``); a jaw opening is the inner lips
parted by more than a nose wrinkle's drawn-up upper lip parts them (``jaw_beyond_wrinkle``). docs/method.md,
"Label proposals".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..io.labels import frames_mask
from .baseline import hysteresis_segments, smooth_series
from .measures import eye_openings

#: A blink is proposed where an eye's lids close by this fraction of its open level (``low``: where the
#: segment ends), however long they stay closed: a smile's or a frown's squint narrows the eye by a third at most.
BLINK_CLOSED = (0.45, 0.3)

#: A shallower closing is a blink too where it is brief (at most ``BLINK_BRIEF_FRAMES``): the reference lids of a
#: small or blurred eye close by 40 % in a real blink (person C's second one), while a squint lasts as long as the
#: smile or frown that makes it (posed_man's open smile: 11 frames at 40 %).
BLINK_BRIEF_CLOSED = (0.36, 0.25)
BLINK_BRIEF_FRAMES = 8

#: Actions that last a few frames (a blink: 4-8 frames at 25 fps): (smoothing width, shortest segment), at
#: most the caller's.
BRIEF: dict[str, tuple[int, int]] = {"left_eye_blink": (3, 2), "right_eye_blink": (3, 2)}


def brief(action: str, smooth: int, min_length: int) -> tuple[int, int]:
    """(smoothing width, shortest segment) for ``action``: ``BRIEF``'s for a brief one, at most the caller's."""
    w, n = BRIEF.get(action, (smooth, min_length))
    return min(w, smooth), min(n, min_length)


def blink_thresholds(p: np.ndarray, refs: Sequence[int], thresholds: dict[str, tuple[float, float]],
                     noise: Mapping[str, tuple[float, float]]) -> dict[str, float]:
    """Set the blinks' thresholds where the eye's lids have closed by ``BLINK_BRIEF_CLOSED`` of its open level,
    measured from its opening at the pieces' neutral frames; at least the score's ``noise`` floor. Returns,
    per blink, the score of a ``BLINK_CLOSED`` closing, which a segment longer than ``BLINK_BRIEF_FRAMES`` must
    reach (``keep_blinks``). The open
    level is the larger of the neutral opening and the median over ``p``: a neutral frame's eyes may be
    half lowered (person C's), and a take may keep its eyes shut for long (posed_woman's). Not the other
    actions' ``high``: a small eye's whole closing can be below it (person C's right eye: 0.034 inter-ocular
    distances)."""
    whole = eye_openings(p)
    deep: dict[str, float] = {}
    for action, eye, open_ in zip(("left_eye_blink", "right_eye_blink"), eye_openings(p[list(refs)]), whole):
        if action in thresholds and np.isfinite(eye).any():
            rest = float(np.nanmedian(eye))
            level = max(rest, float(np.nanmedian(open_)))
            hi, lo = noise[action]
            at = (rest, level)
            thresholds[action] = (_closed(*at, BLINK_BRIEF_CLOSED[0], hi), _closed(*at, BLINK_BRIEF_CLOSED[1], lo))
            deep[action] = _closed(*at, BLINK_CLOSED[0], hi)
    return deep


def _closed(rest: float, level: float, fraction: float, floor: float) -> float:
    """The blink score (how far the eye's opening has fallen from ``rest``) where the lids are closed by
    ``fraction`` of the open ``level``; at least ``floor``."""
    return max(floor, rest - (1.0 - fraction) * level)


def keep_blinks(segments: list[tuple[int, int]], score: np.ndarray, deep: float | None) -> list[tuple[int, int]]:
    """The blink segments that are brief (``BLINK_BRIEF_FRAMES``) or close the lids by ``BLINK_CLOSED`` (score
    ``deep``, from ``blink_thresholds``); all of them without a ``deep``."""
    if deep is None:
        return segments
    return [(a, b) for a, b in segments if b - a + 1 <= BLINK_BRIEF_FRAMES or np.nanmax(score[a:b + 1]) >= deep]


def jaw_beyond_wrinkle(labels: dict[str, list[tuple[int, int]]], scores: dict[str, np.ndarray],
                       lip_gap: np.ndarray, lip_raise: np.ndarray, thresholds: dict[str, tuple[float, float]],
                       smooth: int, min_length: int, max_gap: int) -> None:
    """Within the proposed nose wrinkles, ``jaw_open`` counts only the inner lips' gap beyond the upper lip's
    raise (``lip_raise``, the wrinkle's own term, from the rest level): a sneer bares the teeth with the jaw
    shut, and its parted lips belong to the nose wrinkle's mode (both modes taking those frames made the
    nose wrinkle read in a frown). ``lip_gap``: the inner-lip gap from the rest level. Elsewhere (speech, a
    jaw drop) the score is unchanged. ``labels["jaw_open"]`` and ``scores["jaw_open"]`` are changed in place
    (compatible actions, so no flag: the score shows what was taken)."""
    if "jaw_open" not in scores or not labels.get("nose_wrinkle"):
        return
    wrinkle = frames_mask(labels, "nose_wrinkle", np.arange(len(lip_gap)))
    with np.errstate(invalid="ignore"):
        raw = lip_gap - np.where(wrinkle, np.maximum(lip_raise, 0.0), 0.0)
    scores["jaw_open"] = smooth_series(raw, brief("jaw_open", smooth, 0)[0])
    labels["jaw_open"] = hysteresis_segments(scores["jaw_open"], *thresholds["jaw_open"],
                                             brief("jaw_open", smooth, min_length)[1], max_gap)


def squint(measures: Mapping[str, np.ndarray]) -> np.ndarray:
    """How far the brows came together or both down (the annoyed forehead's score, from the rest level): a
    frown's squint, which narrows the eyes."""
    m = measures
    with np.errstate(invalid="ignore"):
        return np.maximum(-m["brow_distance"], 0.0) + np.maximum(np.minimum(-m["left_brow_height"],
                                                                            -m["right_brow_height"]), 0.0)


def blink_beyond_squint(labels: dict[str, list[tuple[int, int]]], scores: dict[str, np.ndarray],
                        local: Mapping[str, np.ndarray], thresholds: dict[str, tuple[float, float]],
                        smooth: int, min_length: int, max_gap: int, deep: Mapping[str, float] | None = None) -> None:
    """Within the proposed annoyed foreheads, a blink counts only the lids' closing beyond the frown's
    ``squint``: a strong frown narrows the eyes as much as shutting them does (posed_woman's). Elsewhere a
    blink is the lids' closing alone: shutting the eyes draws the brows in a little, and subtracting that
    everywhere hid person C's shut eyes. ``local``: the measures from the rest level. Changed in place, as
    ``jaw_beyond_wrinkle`` (without an annoyed forehead, the scores and labels are already these)."""
    if not labels.get("annoyed_forehead"):
        return
    frames = np.arange(len(local["brow_distance"]))
    sq = np.where(frames_mask(labels, "annoyed_forehead", frames), squint(local), 0.0)
    for action, eye in (("left_eye_blink", "left_eye_opening"), ("right_eye_blink", "right_eye_opening")):
        if action not in scores:
            continue
        with np.errstate(invalid="ignore"):
            raw = -local[eye] - sq
        scores[action] = smooth_series(raw, brief(action, smooth, 0)[0])
        labels[action] = keep_blinks(hysteresis_segments(scores[action], *thresholds[action],
                                                         brief(action, smooth, min_length)[1], max_gap),
                                     scores[action], (deep or {}).get(action))


#: The other eye's closing, as a share of the blinking eye's, that makes it blink too (``companion_blinks``).
COMPANION_SHARE = 0.6


def companion_blinks(labels: dict[str, list[tuple[int, int]]], scores: Mapping[str, np.ndarray],
                     thresholds: Mapping[str, tuple[float, float]], min_length: int = 2) -> None:
    """Where one eye's blink is brief (``BLINK_BRIEF_FRAMES``) and the other eye's lids close within it by its
    ``low`` threshold and by ``COMPANION_SHARE`` of the first eye's closing, the other eye blinks too: the eyes
    blink together, and a small or blurred eye's closing can stay under its ``high`` (person C's right eye at
    426-429). A wink is held, or closes the other eye much less (posed_woman's, with a nose wrinkle, is held
    for 18 frames and squeezes the other eye by two thirds as much). In place."""
    pairs = (("left_eye_blink", "right_eye_blink"), ("right_eye_blink", "left_eye_blink"))
    found = {a: list(labels.get(a, [])) for a, _ in pairs}
    for action, other in pairs:
        if other not in scores or other not in thresholds:
            continue
        score, low = np.nan_to_num(scores[other], nan=-np.inf), thresholds[other][1]
        for a, b in found[action]:
            if b - a + 1 > BLINK_BRIEF_FRAMES or any(s <= b and a <= e for s, e in labels.get(other, [])):
                continue
            own = np.nan_to_num(scores[action][a:b + 1], nan=-np.inf).max()
            peak = a + int(np.argmax(score[a:b + 1]))
            if not np.isfinite(own) or score[peak] < max(low, COMPANION_SHARE * own):
                continue
            lo, hi = peak, peak
            while lo > a and score[lo - 1] >= low:
                lo -= 1
            while hi < b and score[hi + 1] >= low:
                hi += 1
            if hi - lo + 1 >= min_length:
                labels[other] = sorted([*labels.get(other, []), (lo, hi)])


__all__ = ["BLINK_BRIEF_CLOSED", "BLINK_BRIEF_FRAMES", "BLINK_CLOSED", "BRIEF", "COMPANION_SHARE",
           "blink_beyond_squint", "blink_thresholds", "brief", "companion_blinks", "jaw_beyond_wrinkle",
           "keep_blinks", "squint"]
