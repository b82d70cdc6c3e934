"""What FaceMap must do on real footage, on ``../shared/data`` (skipped where it is absent).

* Semi-automatic annotation: from 5 keyframes of ``person_c_take1.mp4`` given
  their reference landmarks, the propagated landmarks of the whole clip have a
  median error of at most 0.03 inter-ocular distances (points 36 and 45)
  against the reference (lost frames count as infinitely wrong).
* Real actions on "another take": we have one take of this person, so its
  second half is the other take. As a new user would: ``facemap label``'s
  proposals (``propose_labels``) on the first half's landmarks give the labels,
  an action-specific model is built from the first half (every 2nd frame, as the
  README's walkthrough does) and
  fitted to the second half with no landmarks (``fit_video``); its brow-raise
  and smile trajectories are correlated with geometric measures
  (``geometric_measures``) of the second half's reference landmarks.

Run with ``-s`` to see the measured numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import PERSON_C_HALF, frames_from

from facemap_core.annotate.annotation import annotate_video
from facemap_core.annotate.labelling import propose_labels
from facemap_core.annotate.measures import geometric_measures
from facemap_core.annotate.propagate import KEYFRAME, LOST
from facemap_core.annotate.review import landmark_error
from facemap_core.fit.tracking import fit_video
from facemap_core.io.labels import read_labels
from facemap_core.io.landmark_formats import read_landmarks, write_landmarks
from facemap_core.io.landmark_set import LandmarkSet
from facemap_core.model.build import load_training_data
from facemap_core.model.schemes import load_scheme

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
VIDEO = DATA / "person_c_take1.mp4"
REFERENCE = DATA / "person_c_take1.landmarks68.csv"

pytestmark = [pytest.mark.realdata,
              pytest.mark.skipif(not (VIDEO.exists() and REFERENCE.exists()),
                                 reason=f"real data folder {DATA} is absent")]

MIN_R = 0.6


def _r(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


@pytest.fixture(scope="module")
def reference() -> LandmarkSet:
    return read_landmarks(REFERENCE)


# ------------------------------------------------------------------------------------------ annotation


def five_keyframes(n_frames: int) -> np.ndarray:
    """The centres of five equal parts of the clip."""
    return (2 * np.arange(5) + 1) * n_frames // 10


@pytest.fixture(scope="module")
def annotation(reference: LandmarkSet, tmp_path_factory: pytest.TempPathFactory):
    kf = five_keyframes(reference.n_frames)
    path = tmp_path_factory.mktemp("real_annotate") / "keyframes.csv"
    write_landmarks(path, LandmarkSet(kf, reference.points[kf]))
    return annotate_video(VIDEO, path, "ibug68", rounds=2)


def test_annotation_from_five_keyframes(annotation, reference: LandmarkSet):
    ann = annotation
    assert ann.points.shape == reference.points.shape
    err = landmark_error(ann.points, reference.points, load_scheme("ibug68"))
    strict = np.where(np.isfinite(err), err, np.inf)  # a lost frame counts as infinitely wrong
    tracked = ann.status != LOST
    print(f"\n[annotate] keyframes {ann.keyframes.tolist()}: median error {np.median(strict):.4f} IOD "
          f"(tracked frames {np.median(err[tracked]):.4f}, 90th percentile {np.percentile(err[tracked], 90):.4f}), "
          f"lost {ann.n_lost}/{len(err)}, rounds: "
          + "; ".join(f"{s.round}: {s.model_frames} frames, median residual {s.median_residual:.4f}, "
                      f"{s.seconds:.0f} s" for s in ann.rounds))
    assert np.median(strict) <= 0.03
    assert ann.n_lost <= 0.1 * len(err)
    np.testing.assert_array_equal(ann.points[ann.keyframes], reference.points[ann.keyframes])
    assert (ann.status[ann.keyframes] == KEYFRAME).all()


def test_review_ranks_the_worst_frames_first(annotation, reference: LandmarkSet):
    """The frames the review puts first are really worse than the typical frame."""
    err = landmark_error(annotation.guess, reference.points, load_scheme("ibug68"))
    worst = annotation.review_order()[:40]
    print(f"\n[annotate] 40 worst-ranked frames: mean error {np.nanmean(err[worst]):.4f} IOD, all frames "
          f"{np.nanmean(err):.4f}")
    assert np.nanmean(err[worst]) > 2 * np.nanmedian(err)


# ------------------------------------------------------------------------------------------ real actions


@pytest.fixture(scope="module")
def other_take(reference: LandmarkSet, person_c_model: dict, person_c_second_half: tuple) -> dict:
    """Model from the first half (labels proposed from its landmarks), fitted to the second half.

    The labels, the model and its track are conftest's (``person_c_model``: ``facemap label`` and ``facemap
    build --every 2`` on the first half, the model ``build_tracked_model`` gives from the proposals).
    """
    half = reference.n_frames // 2
    assert half == PERSON_C_HALF
    first = LandmarkSet(reference.frames[:half], reference.points[:half])
    proposal = propose_labels(first.points, "ibug68")
    labels = read_labels(person_c_model["labels"])
    assert labels == {a: [(int(s), int(e)) for s, e in v] for a, v in proposal.labels.items()}  # facemap label's
    data = load_training_data(VIDEO, person_c_model["first_half"], "ibug68", every=2)
    model, track = person_c_second_half
    measures = geometric_measures(reference.points, "ibug68", reference.points[proposal.neutral_frame])
    second = {k: v[half:] for k, v in measures.items()}
    # is each action present in the other take? (the same proposals, on its own landmarks)
    present = propose_labels(reference.points[half:], "ibug68").labels
    return {"labels": labels, "model": model, "track": track, "measures": second, "half": half,
            "present": present, "data": data, "reference": reference.points}


def test_the_action_model_loses_no_more_frames_than_a_standard_model_of_the_same_frames(other_take: dict):
    """Head turns: the action model tracks with its standard-model tracker, so it keeps every frame
    a standard model of the same training frames keeps."""
    from facemap_core.model.build import build_model

    standard = build_model(other_take["data"], standard=True)
    std_track = fit_video(standard, frames_from(VIDEO, other_take["half"]), fps=25.0)
    print(f"\n[actions] lost frames of the second half: action model {other_take['track'].n_lost}, standard model "
          f"{std_track.n_lost}, of {len(std_track)}")
    assert other_take["track"].n_lost <= std_track.n_lost


def test_jaw_open_follows_the_inner_lip_gap(other_take: dict):
    """The first half's talking is proposed as jaw_open, and its trajectory follows the gap."""
    assert other_take["labels"].get("jaw_open"), "the label proposals found no jaw_open in the first half"
    v = _trajectory(other_take, "jaw_open")
    r = _r(v, other_take["measures"]["inner_lip_gap"])
    print(f"\n[actions] jaw_open: r = {r:.3f} against inner_lip_gap")
    assert r >= 0.8


def _trajectory(other_take: dict, action: str) -> np.ndarray:
    tr = other_take["track"]
    v = tr.values[:, list(tr.actions).index(action)].copy()  # the model's columns
    v[tr.lost] = np.nan
    return v


def test_brow_raise_trajectory_follows_brow_height(other_take: dict):
    labels = other_take["labels"]
    labelled = [a for a in ("surprised_forehead", "left_brow_raise", "right_brow_raise") if labels.get(a)]
    assert labelled, "the label proposals found no brow raise in the first half (he raises his brows there)"
    action = labelled[0]  # both brows (surprised forehead) where labelled, else one brow
    measure = {"surprised_forehead": "brow_height", "left_brow_raise": "left_brow_height",
               "right_brow_raise": "right_brow_height"}[action]
    present = other_take["present"].get(action) or other_take["present"].get("surprised_forehead")
    assert present, f"the label proposals found no {action} in the second half"
    r = _r(_trajectory(other_take, action), other_take["measures"][measure])
    tr = other_take["track"]
    print(f"\n[actions] labels found in the first half: "
          f"{ {a: len(v) for a, v in labels.items() if v and a != 'neutral'} }; brow raise = {action}: "
          f"r = {r:.3f} against {measure} over {int((~tr.lost).sum())} tracked frames "
          f"({tr.n_lost} lost) of the second half")
    assert r >= MIN_R


def test_smile_trajectory_follows_mouth_corner_spread(other_take: dict):
    assert other_take["labels"].get("smile"), "the label proposals found no smile in the first half"
    assert other_take["present"].get("smile"), "the label proposals found no smile in the second half"
    v = _trajectory(other_take, "smile")
    r = _r(v, other_take["measures"]["mouth_corner_spread"])
    print(f"\n[actions] smile: r = {r:.3f} against mouth_corner_spread (trajectory zero in "
          f"{np.nanmean(v == 0):.0%} of tracked frames)")
    assert r >= MIN_R


def test_the_blinks_peak_at_the_second_halfs_blink_and_follow_the_eye_aspect_ratio(other_take: dict):
    """The first half's shut eyes (frames 97-115) give the model both blinks. Fitted to the second
    half, each blink trajectory peaks at his one blink there (frames 425-431, seen in the video), frame by
    frame, and follows the eye aspect ratio at r >= 0.6 (a loose bar, since most of that ratio's variance is
    not his blink but narrowings the fitted lids follow: ``model.lids``)."""
    from facemap_core.annotate.measures import eye_aspect_ratio

    labels, half = other_take["labels"], other_take["half"]
    left, right = eye_aspect_ratio(other_take["reference"][half:])
    for a, ear in (("left_eye_blink", left), ("right_eye_blink", right)):
        assert labels.get(a), f"the label proposals found no {a} in the first half (his eyes are shut at 97-115)"
        v = _trajectory(other_take, a)
        peak = half + int(np.nanargmax(v))
        print(f"\n[actions] {a}: peak {np.nanmax(v):.2f} at frame {peak}, median {np.nanmedian(v):.2f}; "
              f"r = {_r(v, -ear):.3f} against the eye aspect ratio")
        assert 424 <= peak <= 432
        assert np.nanmax(v) > 0.5 and np.nanmedian(v) < 0.2 * np.nanmax(v)
        assert _r(v, -ear) >= 0.6
