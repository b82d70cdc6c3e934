"""The label proposals' rules (§2, Table 1 and the extended actions): each action's score, a pure function of the
geometric measures (``measures.geometric_measures``, inter-ocular distances from the rest), positive where the
action shows; and the named thresholds the proposals cut them with (``Thresholds``).

docs/notes/annotation.md has the table of the rules (``scripts/rules_table.py`` writes it from these docstrings and
the thresholds' comments); docs/notes/people.md says how the thresholds were chosen across people.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from ..actions import DEFAULT_ACTIONS

Measures = Mapping[str, np.ndarray]


@dataclass(frozen=True)
class Thresholds:
    """The proposals' thresholds. IOD: the neutral frame's inter-ocular distance; noise: the score's
    frame-to-frame noise over the take (``baseline.jitter``); open level: the eye's opening at rest."""

    #: IOD: a segment's score reaches this (Table 1's actions and the jaw).
    high: float = 0.04
    #: IOD: ... and stays above this over the whole segment.
    low: float = 0.02
    #: multiples of the score's frame-to-frame noise that ``high`` is raised to on a noisy take.
    noise_high: float = 3.0
    #: multiples of the noise that ``low`` is raised to (it may pass ``high``'s: a segment then spans where the
    #: score stays clear of the take's noise).
    noise_low: float = 4.0
    #: frames: the shortest segment.
    min_length: int = 4
    #: frames: the longest gap joined within a segment.
    max_gap: int = 2
    #: frames: the width of the median filter the scores are smoothed with.
    smooth: int = 5
    #: IOD: how far the mouth corners' heights may differ before a smile counts as lopsided.
    asymmetry_slack: float = 0.02
    #: IOD of the corners' drop per IOD the jaw opens: how far opening the jaw lowers the mouth corners.
    jaw_drop: float = 0.75
    #: IOD: a neutral frame's mouth may be open this far (speech), not more.
    speech_open: float = 0.1
    #: share of the eye's open level: a blink closes the lids this far (its ``high``), however long.
    blink_closed: float = 0.45
    #: share of the open level: ... and stays closed this far (its ``low``).
    blink_closed_low: float = 0.3
    #: share of the open level: a shallower closing that is a blink where it is brief (its ``high``).
    blink_brief: float = 0.36
    #: share of the open level: the brief blink's ``low``.
    blink_brief_low: float = 0.25
    #: frames: the longest brief blink.
    blink_brief_frames: int = 8
    #: frames: a blink's smoothing width.
    blink_smooth: int = 3
    #: frames: a blink's shortest segment.
    blink_min_length: int = 2
    #: share of the blinking eye's closing that the other eye's must reach to blink with it.
    companion_share: float = 0.6
    #: share of the mouth corners' spread a frown's score loses.
    frown_spread: float = 0.0
    #: share of an eye's closing a brow raise's score loses (the eye corners' landmarks drop in a blink).
    brow_blink: float = 1.0
    #: share of the inner lips' parting beyond the lower lip's drop that the jaw's score loses (a sneer).
    jaw_sneer: float = 1.0


DEFAULT = Thresholds()


def lopsided(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """How far the mouth corners' difference in height exceeds ``asymmetry_slack``: a one-sided lip pull."""
    with np.errstate(invalid="ignore"):
        return np.maximum(np.abs(m["mouth_corner_asymmetry"]) - t.asymmetry_slack, 0.0)


def upper_lip_raise(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """How far the upper lip is drawn up to the nose beyond what a smile raises it: the nose-lip distance's
    shortening less half the corners' spread plus their rise (not lopsided)."""
    with np.errstate(invalid="ignore"):
        return -m["nose_lip_distance"] - np.maximum(0.5 * m["mouth_corner_spread"] + m["mouth_corner_height"]
                                                    - lopsided(m, t), 0.0)


def squint(m: Measures) -> np.ndarray:
    """How far the brows came together or both down (a frown's squint, which narrows the eyes)."""
    with np.errstate(invalid="ignore"):
        return np.maximum(-m["brow_distance"], 0.0) + np.maximum(np.minimum(-m["left_brow_height"],
                                                                            -m["right_brow_height"]), 0.0)


def closing(m: Measures, side: str) -> np.ndarray:
    """How far the ``side`` ("left", "right" or "both": the more closed) eye's lids have closed (0 if opened)."""
    if side == "both":
        return np.maximum(closing(m, "left"), closing(m, "right"))
    with np.errstate(invalid="ignore"):
        return np.maximum(-m[f"{side}_eye_opening"], 0.0)


def surprised_forehead(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """Both brows raised: the lower of the two brows' heights, less ``brow_blink`` of the eyes' closing."""
    return np.minimum(m["left_brow_height"], m["right_brow_height"]) - t.brow_blink * closing(m, "both")


def smile(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The mouth corners pulled out and up, on both sides: 1.5 x the lesser of the corners' spread and twice their
    rise over the lips' middle, less how lopsided they are. A mouth widened without raising its corners, or
    opened by the jaw, is no smile; nor is a one-sided lip pull."""
    with np.errstate(invalid="ignore"):
        return 1.5 * np.minimum(m["mouth_corner_spread"], 2.0 * m["mouth_corner_height"]) - lopsided(m, t)


def sad_forehead(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The brows' inner ends raised over their outer ends (their obliqueness)."""
    return m["brow_obliqueness"]


def frown(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The mouth corners down: below the lips' middle, or with the whole mouth below the nose beyond what the
    jaw's opening lowers them (``jaw_drop``); less ``frown_spread`` of the corners' spread, and less how far the
    upper lip rose (a sneer shortens the mouth's height from above, no frown)."""
    with np.errstate(invalid="ignore"):
        down = np.maximum(-m["mouth_corner_height"],
                          -m["mouth_corner_lift"] - t.jaw_drop * np.maximum(m["mouth_open"], 0.0))
        return down - t.frown_spread * np.maximum(m["mouth_corner_spread"], 0.0) - np.maximum(-m["nose_lip_distance"],
                                                                                              0.0)


def annoyed_forehead(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The brows drawn together, plus how far both are lowered."""
    with np.errstate(invalid="ignore"):
        return -m["brow_distance"] + np.maximum(np.minimum(-m["left_brow_height"], -m["right_brow_height"]), 0.0)


def nose_wrinkle(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The upper lip drawn up to the nose beyond what a smile does (``upper_lip_raise``), with the nostrils
    raised: the lesser of the two (twice the nostrils' rise). Pursed or stretched lips shorten the nose-lip
    distance too, but do not raise the nostrils."""
    return np.minimum(upper_lip_raise(m, t), 2.0 * m["nostril_height"])


def left_brow_raise(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The left brow raised more than the right: its height less the right's rise, less ``brow_blink`` of the left
    eye's closing."""
    return m["left_brow_height"] - np.maximum(m["right_brow_height"], 0.0) - t.brow_blink * closing(m, "left")


def left_brow_lower(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The left brow lowered more than the right: its fall less the right's fall."""
    return -m["left_brow_height"] - np.maximum(-m["right_brow_height"], 0.0)


def right_brow_raise(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The right brow raised more than the left: its height less the left's rise, less ``brow_blink`` of the right
    eye's closing."""
    return m["right_brow_height"] - np.maximum(m["left_brow_height"], 0.0) - t.brow_blink * closing(m, "right")


def right_brow_lower(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The right brow lowered more than the left: its fall less the left's fall."""
    return -m["right_brow_height"] - np.maximum(-m["left_brow_height"], 0.0)


def jaw_open(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The inner lips apart (a jaw drop, and speech), less ``jaw_sneer`` of how far their parting exceeds the
    lower lip's drop below the nose (a sneer or a lip pull parts them from above, the jaw shut); inside a nose
    wrinkle the proposals also take off the upper lip's raise (``proposals_extended.jaw_beyond_wrinkle``)."""
    gap = m["inner_lip_gap"]
    with np.errstate(invalid="ignore"):
        return gap - t.jaw_sneer * np.maximum(gap - m["lower_lip_drop"], 0.0)


def left_eye_blink(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The left eye's lids closing (its lid gap's fall); cut at shares of the eye's open level
    (``proposals_extended.blink_thresholds``)."""
    return -m["left_eye_opening"]


def right_eye_blink(m: Measures, t: Thresholds = DEFAULT) -> np.ndarray:
    """The right eye's lids closing, as the left's."""
    return -m["right_eye_opening"]


Rule = Callable[[Measures, Thresholds], np.ndarray]

#: Each action's rule, in ``DEFAULT_ACTIONS`` order.
RULES: dict[str, Rule] = {a: f for a, f in (
    ("surprised_forehead", surprised_forehead), ("smile", smile), ("sad_forehead", sad_forehead), ("frown", frown),
    ("annoyed_forehead", annoyed_forehead), ("nose_wrinkle", nose_wrinkle), ("left_brow_raise", left_brow_raise),
    ("left_brow_lower", left_brow_lower), ("right_brow_raise", right_brow_raise),
    ("right_brow_lower", right_brow_lower), ("jaw_open", jaw_open), ("left_eye_blink", left_eye_blink),
    ("right_eye_blink", right_eye_blink))}
RULES = {a: RULES[a] for a in DEFAULT_ACTIONS if a in RULES}


def action_scores(measures: Measures, t: Thresholds = DEFAULT) -> dict[str, np.ndarray]:
    """Every action's score (``RULES``) from the measures; positive = present."""
    with np.errstate(invalid="ignore"):
        return {a: rule(measures, t) for a, rule in RULES.items()}


__all__ = ["DEFAULT", "RULES", "Measures", "Thresholds", "action_scores", "lopsided", "squint", "upper_lip_raise"]
