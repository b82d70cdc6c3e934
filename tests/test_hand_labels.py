"""The hand labels of the shared clips (scripts/hand_labels) and the measures of scripts/evaluate_people.py:
the files are consistent, agreement scores right and wrong labels apart, and the regions' rest and activity
follow the landmarks that moved (docs/notes/people.md)."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import needs_real_data, reference_points

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
if str(SCRIPTS) not in sys.path:
    sys.path.insert(0, str(SCRIPTS))

from people_labels import HAND, Segment, agreement, hand_labels, load_clip, mask  # noqa: E402
from people_measures import crosstalk, geometry  # noqa: E402

from facemap_core.io.labels import read_labels  # noqa: E402

CLIPS = ("posed_woman", "posed_man", "grimaces_woman", "sad_to_happy_woman", "person_c_take1", "talking_face")


@pytest.mark.parametrize("name", CLIPS)
def test_segments_and_labels_files_agree(name: str) -> None:
    clip = load_clip(name)
    assert 0 < clip.train_end < clip.frame_count
    for s in clip.segments:
        assert 0 <= s.frames[0] <= s.frames[1] < clip.frame_count, s.label()
        for a in s.actions:
            lo, hi = s.apex_of(a)
            assert s.frames[0] <= lo <= hi <= s.frames[1], f"{s.label()}: {a}'s apex outside the segment"
    assert read_labels(HAND / f"{name}.labels.json") == hand_labels(clip), "run scripts/hand_labels/make_labels.py"
    assert clip.scored(lo=clip.train_end), "a test part with nothing scored measures nothing"


def test_agreement_scores_the_hand_labels_perfectly_and_a_shifted_copy_worse() -> None:
    clip = load_clip("posed_man")
    same = agreement(hand_labels(clip), clip)
    assert all(v["recall"] == 1.0 and v["precision"] == 1.0 for v in same["actions"].values())
    assert all(s["found"] for s in same["segments"])
    frown = hand_labels(clip)["frown"]
    moved = {**hand_labels(clip), "frown": [(a + 40, b + 40) for a, b in frown]}  # onto the jaw drop and smile
    worse = agreement(moved, clip)
    assert worse["actions"]["frown"]["precision"] < 0.6
    assert not next(s for s in worse["segments"] if s["segment"].startswith("14-44"))["found"]


@needs_real_data
def test_regions_at_rest_and_active_follow_the_landmarks_that_moved() -> None:
    """A neutral face repeated, with the mouth corners pulled out and up on some frames and the brows raised on
    others: only the moved region is active there, and a smile that follows the brows shows as cross-talk."""
    clip = replace(load_clip("posed_man"), frame_count=90, segments=(Segment((0, 15), "neutral", ("neutral",)),))
    neutral = reference_points("posed_man")[104]
    iod = float(np.linalg.norm(neutral[45] - neutral[36]))
    pts = np.repeat(neutral[None], 90, axis=0)
    smile, brows = np.arange(20, 40), np.arange(50, 70)
    pts[smile[:, None], [48, 54], 0] += np.array([-0.08, 0.08]) * iod
    pts[smile[:, None], [48, 54], 1] -= 0.04 * iod
    pts[brows[:, None], np.arange(17, 27), 1] -= 0.08 * iod
    geo = geometry(pts, clip)
    assert geo["active"]["mouth"][smile].all() and geo["rest"]["brows"][smile].all()
    assert geo["active"]["brows"][brows].all() and geo["rest"]["mouth"][brows].all()
    quiet = np.setdiff1d(np.arange(90), np.r_[smile, brows])
    assert all(geo["rest"][g][quiet].all() for g in ("brows", "mouth", "eyes"))
    names = ["smile"]
    clean = {"values": mask([(20, 39)], 90)[:, None].astype(float), "lost": np.zeros(90, bool), "names": names}
    leaky = {**clean, "values": mask([(20, 39), (50, 69)], 90)[:, None].astype(float)}
    everything = np.ones(90, dtype=bool)
    assert crosstalk(clean, geo, clip, everything)["smile"]["rest_brows"][0] == 0.0
    assert crosstalk(clean, geo, clip, everything)["smile"]["active"][0] == 1.0
    assert crosstalk(leaky, geo, clip, everything)["smile"]["rest_brows"][0] == 1.0


@needs_real_data
def test_named_windows_are_labelled_as_the_build_labels_a_named_clip(tmp_path: Path) -> None:
    """posed_man's training part named as a user would: every name is taken (a weak one warns), each named action
    is labelled in the clip's numbering inside its own window, mostly within its hand segment, and a second call
    gives the same labels from the cache."""
    from conftest import SHARED_DATA
    from people_labels import WINDOW_MARGIN_S, named_labels

    clip = load_clip("posed_man")
    points = reference_points("posed_man")
    video = SHARED_DATA / "posed_man.mp4"
    labels, events = named_labels(points, clip, 0, clip.train_end, video, tmp_path)
    assert {e["name"] for e in events} == {"frown", "jaw_open", "smile"}
    assert all(e["result"] in ("ok", "warning") for e in events)
    assert all(bool(e["warnings"]) == (e["result"] == "warning") for e in events)
    margin = int(round(WINDOW_MARGIN_S * clip.fps))
    n = clip.frame_count
    for s in clip.scored(lo=0, hi=clip.train_end):
        for a in s.say:  # each action is named once in this training part
            got = mask(labels.get(a, []), n)
            assert got.any() and not (got & ~mask([(s.frames[0] - margin, s.frames[1] + margin)], n)).any()
            assert (got & mask([s.frames], n)).sum() >= 0.5 * got.sum(), (a, labels.get(a))
    assert labels.get("neutral")
    again, _ = named_labels(points, clip, 0, clip.train_end, video, tmp_path)
    assert again == labels
