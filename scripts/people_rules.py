"""The proposals' rules and thresholds chosen across people: each candidate ``Thresholds`` is scored per person
against the hand labels (``people_labels.agreement``), and each person's figure is that of the thresholds chosen
on the other five (leave-one-person-out). Used by ``scripts/evaluate_people.py --lopo``; docs/notes/people.md
says what is searched and why.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from people_labels import Clip, agreement, load_clip, proposed_labels

from facemap_core.annotate.labelling import propose_labels
from facemap_core.annotate.rules import DEFAULT, Thresholds
from facemap_core.model.build import read_any_landmarks

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"

#: Where the search starts: the thresholds as they were set by hand, one clip at a time, and the rules without
#: the three shares (a frown losing half the corners' spread, no brow raise losing the eyes' closing, the jaw
#: the whole inner-lip gap). Its proposals are the "before" figures. Every field is spelled out, so that the
#: start does not move when ``rules.DEFAULT`` (the search's result) does.
START = Thresholds(high=0.04, low=0.02, noise_high=3.0, noise_low=1.5, min_length=6, max_gap=2, smooth=5,
                   asymmetry_slack=0.02, jaw_drop=0.75, speech_open=0.1, blink_closed=0.45, blink_closed_low=0.3,
                   blink_brief=0.36, blink_brief_low=0.25, blink_brief_frames=8, blink_smooth=3, blink_min_length=2,
                   companion_share=0.6, frown_spread=0.5, brow_blink=0.0, jaw_sneer=0.0)

#: The values tried for each threshold (the start's own value is among them). Not the IOD floors ``high`` and
#: ``low``: searched too, the five people without posed_woman chose a ``high`` of 0.05, over her surprise's
#: brow raise (0.044), and the held-out mean fell; nor ``noise_high``: chosen at 6 on the labels' figure, it
#: cut person_c_take1's faint smiles (unsure in the hand labels, so not scored) and its model had no smile
#: (docs/notes/people.md).
GRID: dict[str, tuple] = {
    "noise_low": (1.0, 1.5, 2.0, 3.0, 4.0),
    "min_length": (4, 6, 8),
    "asymmetry_slack": (0.01, 0.02, 0.03),
    "blink_closed": (0.45, 0.55, 0.65),
    "blink_brief": (0.3, 0.36, 0.42),
    "blink_brief_frames": (6, 8, 10),
    "companion_share": (0.45, 0.6, 0.75),
    "frown_spread": (0.0, 0.25, 0.5),
    "brow_blink": (0.0, 0.5, 1.0),
    "jaw_sneer": (0.0, 1.0, 1.5, 2.0),
}

#: A false action (one the hand labels do not show, on frames they judge) costs one action's F1 when it covers this
#: many judged frames (about a second), less in proportion.
FALSE_ACTION_FRAMES = 30


@dataclass(frozen=True)
class Person:
    """One clip's landmarks, hand segments and the neutral frames ``propose_labels`` picks on it (no threshold
    searched here changes them, so they are found once)."""

    clip: Clip
    points: np.ndarray
    neutral: list[int]


def load_people(names: Sequence[str]) -> dict[str, Person]:
    out = {}
    for name in names:
        _, points = read_any_landmarks(DATA / f"{name}.landmarks68.csv")
        out[name] = Person(load_clip(name), points, propose_labels(points, "ibug68").neutral_frames)
    return out


def person_score(ag: dict) -> float:
    """One person's figure from ``agreement``: the mean over the actions the hand labels show (neutral too) of the
    F1 of recall and precision, with an item per action they do not show but the labels give on judged frames
    (``1 - frames / FALSE_ACTION_FRAMES``, at least 0)."""
    items = []
    for r in ag["actions"].values():
        if r["hand_frames"] > 0:
            rec = r["recall"]
            prec = 1.0 if math.isnan(r["precision"]) else r["precision"]
            items.append(0.0 if rec + prec == 0 else 2 * rec * prec / (rec + prec))
        elif r["labelled_frames"] > 0:
            items.append(max(0.0, 1.0 - r["labelled_frames"] / FALSE_ACTION_FRAMES))
    return float(np.mean(items)) if items else float("nan")


def key(t: Thresholds) -> str:
    return json.dumps(asdict(t), sort_keys=True)


class Scores:
    """Per-person figures of candidate thresholds, computed once each (cached on disk under ``work``)."""

    def __init__(self, people: dict[str, Person], work: Path | None, code: str) -> None:
        self.people, self.code = people, code
        self.path = None if work is None else work / f"rules-{code}.json"
        self.memo: dict[str, dict[str, float]] = {}
        if self.path is not None and self.path.exists():
            self.memo = json.loads(self.path.read_text())
        self.fresh = 0

    def __call__(self, t: Thresholds) -> dict[str, float]:
        k = key(t)
        if k not in self.memo:
            self.memo[k] = {name: person_score(agreement(proposed_labels(p.points, 0, len(p.points), t, p.neutral),
                                                         p.clip)) for name, p in self.people.items()}
            self.fresh += 1
            if self.path is not None and self.fresh % 10 == 0:
                self.save()
        return self.memo[k]

    def save(self) -> None:
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text(json.dumps(self.memo))
            tmp.replace(self.path)


def mean_over(scores: dict[str, float], names: Sequence[str]) -> float:
    return float(np.nanmean([scores[n] for n in names]))


#: A change of threshold is taken only if it costs no training person more than this (a rule that helps some
#: people by hurting another is not a rule of the measures).
MAX_LOSS = 0.01
#: ... and only if it raises their mean by at least this much (a smaller gain is noise on a handful of people).
MIN_GAIN = 0.005


def search(scores: Scores, names: Sequence[str], start: Thresholds = START, rounds: int = 2,
           grid: dict[str, tuple] = GRID, max_loss: float = MAX_LOSS, min_gain: float = MIN_GAIN) -> Thresholds:
    """Coordinate search over ``grid`` for the thresholds with the best mean figure over ``names``: each
    threshold in turn set to its best value with the others held, ``rounds`` times (ties keep the current),
    taking only values that raise the mean by ``min_gain`` and cost no person of ``names`` more than
    ``max_loss``."""
    best = start
    best_s = scores(best)
    best_v = mean_over(best_s, names)
    for _ in range(rounds):
        changed = False
        for field, values in grid.items():
            for v in values:
                cand = replace(best, **{field: v})
                cs = scores(cand)
                cv = mean_over(cs, names)
                if cv > best_v + min_gain and all(cs[n] >= best_s[n] - max_loss for n in names):
                    best, best_s, best_v, changed = cand, cs, cv, True
        if not changed:
            break
    return best


def lopo(scores: Scores, names: Sequence[str], start: Thresholds = START) -> dict[str, dict]:
    """Per held-out person: the thresholds chosen on the others, and its own figure with them, with the
    start's, and with the thresholds chosen on everyone (``rules.DEFAULT`` should be those)."""
    everyone = search(scores, names, start)
    out = {}
    for held in names:
        rest = [n for n in names if n != held]
        chosen = search(scores, rest, start)
        out[held] = {"chosen": changed_fields(chosen, start), "held_out": scores(chosen)[held],
                     "train": mean_over(scores(chosen), rest), "start": scores(start)[held],
                     "everyone": scores(everyone)[held]}
    out["_everyone"] = {"chosen": changed_fields(everyone, start), "mean": mean_over(scores(everyone), names),
                        "is_default": everyone == DEFAULT, "default": changed_fields(DEFAULT, start)}
    scores.save()
    return out


def changed_fields(t: Thresholds, start: Thresholds) -> dict:
    a, b = asdict(t), asdict(start)
    return {k: v for k, v in a.items() if v != b[k]}


def source_digest() -> str:
    """A digest of the label proposals' sources (annotate/) and schemes: cached figures are of this code."""
    h = hashlib.sha1()
    for p in sorted((REPO / "facemap_core" / "annotate").glob("*.py")) + sorted(
            (REPO / "facemap_core" / "data" / "schemes").glob("*.json")):
        h.update(p.read_bytes())
    return h.hexdigest()[:10]


__all__ = ["FALSE_ACTION_FRAMES", "GRID", "MAX_LOSS", "MIN_GAIN", "START", "Person", "Scores", "load_people", "lopo",
           "person_score", "search", "source_digest"]
