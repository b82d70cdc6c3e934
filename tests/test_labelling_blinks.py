"""Blink proposals: a blink is the lids' closing measured against the eye's open level, not the
other actions' 0.04 floor, and the frown's squint is taken off only inside a proposed annoyed forehead
(``proposals_extended.blink_thresholds``, ``blink_beyond_squint``); on generated landmarks and on the real
clips' reference landmarks."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED_DATA, TEST_IDENTITY, frames_of, reference_points

from facemap_core import synth
from facemap_core.annotate.labelling import propose_labels
from facemap_core.annotate.proposals_extended import (
    BLINK_BRIEF_CLOSED,
    BLINK_BRIEF_FRAMES,
    BLINK_CLOSED,
    COMPANION_SHARE,
)

UPPER_LIDS = (37, 38, 43, 44)
LOWER_LIDS = (40, 41, 46, 47)
#: (point, x direction) of the inner brow ends, each drawn towards the face's centre by +x.
INNER_BROWS = ((21, 1.0), (22, -1.0))
BROWS = tuple(range(17, 27))


def _face(opening: float) -> tuple[np.ndarray, float]:
    """The synthetic actor's neutral 68 points with each eye's lid gap set to ``opening`` inter-ocular
    distances; and the inter-ocular distance in pixels."""
    p = synth.get_actor(TEST_IDENTITY).points[:68].copy()
    iod = float(np.linalg.norm(p[45] - p[36]))
    for up, low in ((37, 41), (38, 40), (43, 47), (44, 46)):
        mid, gap = 0.5 * (p[up, 1] + p[low, 1]), opening * iod
        p[up, 1], p[low, 1] = mid - 0.5 * gap, mid + 0.5 * gap
    return p, iod


def _pose(p: np.ndarray, iod: float, close: float = 0.0, opening: float = 0.0, brows_in: float = 0.0,
          brows_down: float = 0.0) -> np.ndarray:
    """``p`` with the lids closed by ``close`` of ``opening`` (both in inter-ocular distances), the inner
    brows drawn together by ``brows_in`` in all and every brow point lowered by ``brows_down``."""
    q = p.copy()
    q[list(UPPER_LIDS), 1] += 0.5 * close * opening * iod
    q[list(LOWER_LIDS), 1] -= 0.5 * close * opening * iod
    for k, sx in INNER_BROWS:
        q[k, 0] += sx * 0.5 * brows_in * iod
    q[list(BROWS), 1] += brows_down * iod
    return q


def _take(rest: np.ndarray, poses: list[tuple[np.ndarray, int]]) -> np.ndarray:
    """Each pose held for its frame count, eased in and out over 2 frames from ``rest``; landmark noise."""
    out = []
    for pose, n in poses:
        ramp = np.minimum(1.0, np.minimum(np.arange(1, n + 1), np.arange(n, 0, -1)) / 2.0)
        out += [rest + w * (pose - rest) for w in ramp]
    return np.stack(out) + np.random.default_rng(4).normal(0.0, 0.15, (len(out), 68, 2))


def test_a_small_eyes_closing_is_a_blink_though_it_is_under_the_other_actions_floor():
    """A lid gap of 0.07 inter-ocular distances closing by 55 % (0.0385, under the 0.04 every other action
    needs) is a blink; narrowing by 25 % is not."""
    rest, iod = _face(0.07)
    blink = _pose(rest, iod, close=0.55, opening=0.07)
    narrow = _pose(rest, iod, close=0.25, opening=0.07)
    prop = propose_labels(_take(rest, [(rest, 40), (blink, 6), (rest, 40), (narrow, 12), (rest, 40)]), "ibug68")
    for a in ("left_eye_blink", "right_eye_blink"):
        got = frames_of(prop.labels[a])
        assert {42, 43} <= got, (a, prop.labels[a])
        assert not got & set(range(86, 98)), (a, prop.labels[a])
        assert got <= set(range(40, 46)), (a, prop.labels[a])


def test_shut_eyes_that_draw_the_brows_in_are_blinks_but_a_frowns_squint_is_not():
    """Shutting the eyes draws the inner brows in a little (0.03, no annoyed forehead): a blink. Inside a
    proposed annoyed forehead (brows knitted 0.08 and lowered 0.03) eyes narrowed by half are not."""
    rest, iod = _face(0.12)
    shut = _pose(rest, iod, close=0.6, opening=0.12, brows_in=0.03)
    frown = _pose(rest, iod, close=0.5, opening=0.12, brows_in=0.08, brows_down=0.03)
    prop = propose_labels(_take(rest, [(rest, 40), (shut, 8), (rest, 40), (frown, 30), (rest, 40)]), "ibug68")
    assert set(range(95, 112)) <= frames_of(prop.labels["annoyed_forehead"]), prop.labels["annoyed_forehead"]
    assert not frames_of(prop.labels["annoyed_forehead"]) & set(range(40, 48))
    for a in ("left_eye_blink", "right_eye_blink"):
        got = frames_of(prop.labels[a])
        assert set(range(42, 46)) <= got, (a, prop.labels[a])
        assert not got & set(range(88, 118)), (a, prop.labels[a])


def test_a_neutral_frame_with_lowered_lids_does_not_hide_a_blink():
    """The neutral frame given has its lids half lowered (0.07 of an eye open 0.12 most of the take): shut
    eyes (0.035) close by only 0.035 from it, yet they are closed by 71 % of the eye's open level."""
    open_, iod = _face(0.12)
    lowered = _face(0.07)[0]
    shut = _face(0.035)[0]
    take = _take(open_, [(open_, 30), (lowered, 10), (open_, 30), (shut, 8), (open_, 30)])
    take[35] = lowered + np.random.default_rng(6).normal(0.0, 0.15, (68, 2))
    prop = propose_labels(take, "ibug68", neutral_frame=35)
    for a in ("left_eye_blink", "right_eye_blink"):
        got = frames_of(prop.labels[a])
        assert set(range(72, 76)) <= got, (a, prop.labels[a])
        assert not got & set(range(0, 30)), (a, prop.labels[a])  # the open eyes are no blink


def test_a_shallow_closing_is_a_blink_only_where_it_is_brief():
    """Lids closed by 40 % of the open level (under ``BLINK_CLOSED``'s 45 %) for 5 frames: a blink (a small
    eye's real blink); for 14 frames: a squint, no blink; shut by 60 % for 20 frames: a blink."""
    rest, iod = _face(0.1)
    shallow = _pose(rest, iod, close=0.4, opening=0.1)
    shut = _pose(rest, iod, close=0.6, opening=0.1)
    prop = propose_labels(_take(rest, [(rest, 40), (shallow, 5), (rest, 40), (shallow, 14), (rest, 40),
                                       (shut, 20), (rest, 40)]), "ibug68")
    assert BLINK_BRIEF_CLOSED[0] < 0.4 < BLINK_CLOSED[0] and 5 <= BLINK_BRIEF_FRAMES < 14
    for a in ("left_eye_blink", "right_eye_blink"):
        got = frames_of(prop.labels[a])
        assert {41, 42, 43} <= got <= set(range(39, 46)) | set(range(139, 161)), (a, prop.labels[a])
        assert not got & set(range(85, 99)), (a, prop.labels[a])  # the held squint
        assert set(range(142, 158)) <= got, (a, prop.labels[a])


def test_the_other_eye_blinks_with_a_brief_blink_but_not_with_a_wink():
    """The left lids close by 50 % for 5 frames while the right close by 30 % (under the 36 % a brief blink
    needs alone): both blink. A wink (left 60 %, right 5 %) and a held one (18 frames, right 40 %) leave the
    right eye unproposed (``companion_blinks``)."""
    rest, iod = _face(0.1)

    def eyes(left: float, right: float) -> np.ndarray:
        q = _pose(rest, iod, close=left, opening=0.1)
        q[36:42] = _pose(rest, iod, close=right, opening=0.1)[36:42]
        return q

    prop = propose_labels(_take(rest, [(rest, 40), (eyes(0.5, 0.3), 5), (rest, 40), (eyes(0.6, 0.05), 5),
                                       (rest, 40), (eyes(0.6, 0.4), 18), (rest, 40)]), "ibug68")
    assert 0.3 < BLINK_BRIEF_CLOSED[0] and 0.3 / 0.5 >= COMPANION_SHARE > 0.4 / 0.6 - 0.1
    left, right = frames_of(prop.labels["left_eye_blink"]), frames_of(prop.labels["right_eye_blink"])
    assert {41, 42, 43} <= left and {86, 87, 88} <= left and set(range(133, 145)) <= left, prop.labels
    assert {41, 42, 43} & right and right <= set(range(39, 46)), prop.labels["right_eye_blink"]


needs_clips = pytest.mark.skipif(not all((SHARED_DATA / f"{c}.landmarks68.csv").exists()
                                         for c in ("person_c_take1", "posed_man")),
                                 reason=f"reference landmarks not present at {SHARED_DATA}")


@pytest.mark.realdata
@needs_clips
def test_person_cs_shut_eyes_and_posed_mans_blink_are_proposed():
    """Person C shuts both eyes at frames 97-115 of his first half (his reference lids close by only 0.048
    and 0.034 inter-ocular distances) and lowers them at 56-61; in his second half his left lids close by
    40 % at 426-429, and his right with them. posed_man blinks at 94-98 and 186-188; his open smile's squint
    (113-155) is no blink. Nothing else in either is a blink."""
    points = reference_points("person_c_take1")
    first = propose_labels(points[:382], "ibug68").labels
    second = propose_labels(points[382:], "ibug68").labels
    man = propose_labels(reference_points("posed_man"), "ibug68").labels
    for a in ("left_eye_blink", "right_eye_blink"):
        got = frames_of(first[a])
        assert set(range(99, 112)) <= got <= set(range(93, 118)) | set(range(54, 64)), (a, first[a])
        assert {95, 96, 97, 187} <= frames_of(man[a]) <= set(range(92, 101)) | set(range(184, 191)), (a, man[a])
    assert {426, 427, 428} <= {f + 382 for f in frames_of(second["left_eye_blink"])} <= set(range(424, 432))
    # his right lids close with the left, by less than a blink needs alone: proposed with it
    assert {427, 428} <= {f + 382 for f in frames_of(second["right_eye_blink"])} <= set(range(424, 432))
