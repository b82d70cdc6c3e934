"""The label proposals on every real clip, through its hand labels (scripts/hand_labels): the rules chosen across
people cost no person against the hand-set ones, and the blinks and jaw openings the hand labels see are proposed
(docs/notes/people.md, "Choosing the rules across people")."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
if str(SCRIPTS) not in sys.path:
    sys.path.insert(0, str(SCRIPTS))

from people_labels import HIT_SHARE, mask, proposed_labels  # noqa: E402
from people_rules import MAX_LOSS, MIN_GAIN, START, Scores, load_people  # noqa: E402

from facemap_core.annotate.rules import DEFAULT  # noqa: E402

PEOPLE = ("posed_woman", "posed_man", "grimaces_woman", "sad_to_happy_woman", "person_c_take1", "talking_face")
needs_people = pytest.mark.skipif(not all((SHARED_DATA / f"{c}.landmarks68.csv").exists() for c in PEOPLE),
                                  reason=f"reference landmarks not present at {SHARED_DATA}")
#: Share of the hand labels' sure segments of an action, over all the clips, that the proposals must find.
FOUND_SHARE = 0.85


@pytest.fixture(scope="module")
def people() -> dict:
    return load_people(PEOPLE)


def _found(people: dict, actions: tuple[str, ...]) -> tuple[int, list[str]]:
    """How many of the sure, scored hand segments showing any of ``actions`` have each of them proposed on
    ``HIT_SHARE`` of its apex frames (default thresholds), and the ones missed."""
    hits, missed = 0, []
    for name, p in people.items():
        n = len(p.points)
        labels = proposed_labels(p.points, 0, n, DEFAULT, p.neutral)
        for s in p.clip.scored():
            want = [a for a in s.actions if a in actions]
            if not want:
                continue
            ok = all((mask(labels.get(a, []), n) & mask([s.apex_of(a)], n)).sum()
                     >= HIT_SHARE * (mask([s.apex_of(a)], n)).sum() for a in want)
            hits += ok
            if not ok:
                missed.append(f"{name} {s.label()}")
    return hits, missed


@pytest.mark.realdata
@needs_people
def test_the_rules_chosen_across_people_cost_no_person_against_the_hand_set_ones(people: dict) -> None:
    """``rules.DEFAULT`` (the search's choice on everyone) against the thresholds set by hand one clip at a time
    (``people_rules.START``): no person's figure falls by more than the search allows, and their mean rises."""
    scores = Scores(people, None, "test")
    start, default = scores(START), scores(DEFAULT)
    for name in PEOPLE:
        assert default[name] >= start[name] - MAX_LOSS, (name, start[name], default[name])
    assert np.mean(list(default.values())) >= np.mean(list(start.values())) + MIN_GAIN, (start, default)


@pytest.mark.realdata
@needs_people
@pytest.mark.parametrize("actions", [("left_eye_blink", "right_eye_blink"), ("jaw_open",)])
def test_the_hand_labels_blinks_and_jaw_openings_are_proposed(people: dict, actions: tuple[str, ...]) -> None:
    """Over the six people, the proposals find nearly every sure blink (each eye) and jaw opening that the hand
    labels mark."""
    hits, missed = _found(people, actions)
    assert hits >= FOUND_SHARE * (hits + len(missed)), missed
