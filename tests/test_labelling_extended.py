"""`facemap label` beyond Table 1: the jaw from the inner-lip gap, each blink from its eye's
opening, on the synthetic actor's takes and on real clips with reference landmarks."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED_DATA, TEST_IDENTITY, TEST_IDENTITY_B, frames_of

from facemap_core import synth
from facemap_core.actions import DEFAULT_ACTIONS
from facemap_core.annotate.labelling import format_measures_csv, propose_labels
from facemap_core.annotate.measures import eye_aspect_ratio, geometric_measures, mouth_gap
from facemap_core.io.landmarks import read_landmarks_csv
from facemap_core.synth.takes import _runs

EXTRA = ("jaw_open", "left_eye_blink", "right_eye_blink")
CLIPS = ("posed_woman", "posed_man", "person_c_take1")
needs_clips = pytest.mark.skipif(not all((SHARED_DATA / f"{c}.landmarks68.csv").exists() for c in CLIPS),
                                 reason=f"reference landmarks not present at {SHARED_DATA}")


def noisy(take: synth.SynthTake, sigma: float = 0.3) -> np.ndarray:
    return take.landmarks + np.random.default_rng(5).normal(0.0, sigma, take.landmarks.shape)


def test_measures_follow_the_jaw_and_the_lids():
    actor = synth.get_actor(TEST_IDENTITY)
    v = np.zeros(len(actor.names))
    frames = [actor.points]
    for w in ({"jaw_open": 1.0}, {"left_eye_blink": 1.0}, {"right_eye_blink": 1.0}):
        x = v.copy()
        for a, val in w.items():
            x[actor.names.index(a)] = val
        frames.append(actor.shape(x))
    m = geometric_measures(np.stack(frames), "facemap77", 0)
    assert m["inner_lip_gap"][1] > 0.2 and abs(m["inner_lip_gap"][2]) < 1e-9
    assert m["left_eye_opening"][2] < -0.08 and abs(m["right_eye_opening"][2]) < 1e-9  # subject's own left
    assert m["right_eye_opening"][3] < -0.08 and abs(m["left_eye_opening"][3]) < 1e-9
    left, right = eye_aspect_ratio(np.stack(frames))
    assert left[2] < 0.15 * left[0] and right[2] == pytest.approx(right[0])


def test_training_take_proposals_cover_the_truths_segments():
    take = synth.make_take(TEST_IDENTITY, "training", extended=True)
    prop = propose_labels(noisy(take), "facemap77")
    for a in EXTRA:
        want = frames_of(take.labels[a])
        got = frames_of(prop.labels[a])
        assert want and len(want & got) >= 0.9 * len(want), a
        active = take.truth[:, DEFAULT_ACTIONS.index(a)] > 0
        assert got <= set(np.flatnonzero(active).tolist()), a  # nothing where the action is absent
    # a jaw drop or closed eyes is not neutral (a blink's low threshold is 25 % closed)
    extra = take.truth[:, [DEFAULT_ACTIONS.index(a) for a in EXTRA]].max(axis=1)
    assert extra[sorted(frames_of(prop.labels["neutral"]))].max() < 0.3
    assert "score_jaw_open" in format_measures_csv(prop).splitlines()[0]


def test_brief_blinks_are_proposed_in_a_performance():
    take = synth.make_take(TEST_IDENTITY_B, "performance", extended=True)
    prop = propose_labels(noisy(take), "facemap77")
    for a in ("left_eye_blink", "right_eye_blink"):
        col = take.truth[:, DEFAULT_ACTIONS.index(a)]
        closures = _runs(col >= 0.5)
        assert closures and all(b - s + 1 <= 8 for s, b in closures)
        found = [c for c in closures if frames_of([c]) & frames_of(prop.labels[a])]
        assert len(found) >= len(closures) - 1, (a, closures, prop.labels[a])  # a blink in a frown may hide
        assert all(col[s:e + 1].max() > 0.3 for s, e in prop.labels[a]), a
    jaw = take.truth[:, DEFAULT_ACTIONS.index("jaw_open")]
    got = sorted(frames_of(prop.labels["jaw_open"]))
    assert got and jaw[got].mean() > 2 * jaw.mean()
    assert frames_of(_runs(jaw >= 0.5)) <= frames_of(prop.labels["jaw_open"]) | frames_of(
        [(a - 2, b + 2) for a, b in prop.labels["jaw_open"]])


def _clip(name: str) -> np.ndarray:
    return read_landmarks_csv(SHARED_DATA / f"{name}.landmarks68.csv")[1]


@pytest.mark.realdata
@needs_clips
@pytest.mark.parametrize("name", CLIPS)
def test_real_jaw_proposals_are_where_the_lips_part_most(name):
    pts = _clip(name)
    prop = propose_labels(pts, "ibug68")
    gap = mouth_gap(pts)
    jaw = sorted(frames_of(prop.labels["jaw_open"]))
    assert jaw, name
    widest = np.flatnonzero(gap >= np.nanpercentile(gap, 97))
    assert np.isin(widest, jaw).mean() >= 0.9  # the widest openings are proposed
    closed = sorted(frames_of(prop.labels["neutral"]))
    assert np.nanmedian(gap[jaw]) > 3 * np.nanmedian(gap[closed])  # proposed frames are open, neutral ones not
    assert np.nanpercentile(gap[jaw], 10) > np.nanpercentile(gap, 40)


@pytest.mark.realdata
@needs_clips
def test_real_blink_proposals_are_where_the_eye_aspect_ratio_dips():
    pts = _clip("posed_woman")  # eyes closed over frames 54-100, winks at 6-21 (left) and 34-46 (right)
    prop = propose_labels(pts, "ibug68")
    left, right = eye_aspect_ratio(pts)
    for a, ear, wink in (("left_eye_blink", left, 13), ("right_eye_blink", right, 40)):
        got = sorted(frames_of(prop.labels[a]))
        assert set(range(60, 96)) <= set(got) and wink in got, (a, prop.labels[a])
        wide = np.percentile(ear, 90)  # her eyes are closed or narrowed for half the clip
        assert np.median(ear[got]) < 0.5 * wide  # the eye's opening dips where a blink is proposed
        for s, e in prop.labels[a]:
            assert ear[s:e + 1].min() < 0.5 * wide, (a, s, e)
    # the strong frown (108-165, 229-270) narrows the eyes as much, but it is not a blink
    for a in ("left_eye_blink", "right_eye_blink"):
        assert not frames_of(prop.labels[a]) & (set(range(120, 165)) | set(range(235, 270))), a
    man = propose_labels(_clip("posed_man"), "ibug68")  # the jaw drop and the wide smile narrow his eyes
    l_man, r_man = eye_aspect_ratio(_clip("posed_man"))
    for a, ear in (("left_eye_blink", l_man), ("right_eye_blink", r_man)):
        for s, e in man.labels[a]:
            assert ear[s:e + 1].min() < 0.6 * np.percentile(ear, 90), (a, s, e)
