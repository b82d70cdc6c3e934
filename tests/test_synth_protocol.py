"""The synthetic actor following a recording protocol: the truth follows the prompt windows, late by its lag,
in a recording that is offset and stretched against the prompts; labels and true windows to check an
alignment against."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from facemap_core import synth
from facemap_core.io.labels import read_labels
from facemap_core.io.trajectories import read_trajectories
from facemap_core.synth.takes import TRUTH_ACTIONS

IDENT = 5
SEGMENTS = [(0.0, 6.0, {}), (6.0, 9.0, {"surprised_forehead": 1.0, "smile": 1.0}), (9.0, 15.0, {}),
            (15.0, 17.5, {"left_brow_raise": 0.7}), (17.5, 20.0, {}), (20.0, 22.5, {"jaw_open": 0.9}),
            (22.5, 25.0, {})]
LAG, JITTER, RAMP = 0.4, 0.1, 0.5
EYES = ("left_eye_blink", "right_eye_blink")


def take_for(offset_s: float, rate: float, **kw) -> synth.SynthTake:
    return synth.make_protocol_take(IDENT, SEGMENTS, fps=25.0, offset_s=offset_s, rate=rate, lag_s=LAG,
                                    jitter_s=JITTER, ramp_s=RAMP, **kw)


@pytest.mark.parametrize("offset_s, rate", [(1.5, 1.0), (2.0, 1.03), (-1.2, 0.97)])
def test_the_truth_follows_each_window_late_by_the_lag_in_recording_time(offset_s: float, rate: float):
    take = take_for(offset_s, rate)
    t_prompt = (np.arange(take.n_frames) / take.fps - offset_s) / rate
    assert take.n_frames == math.ceil((offset_s + rate * SEGMENTS[-1][1]) * 25.0)
    col = {a: take.truth[:, TRUTH_ACTIONS.index(a)] for a in TRUTH_ACTIONS}
    for s0, s1, acts in SEGMENTS:
        inside = (t_prompt >= s0) & (t_prompt < s1)
        early = inside & (t_prompt < s0 + LAG - JITTER)
        hold = (t_prompt > s0 + LAG + JITTER + RAMP) & (t_prompt < s1 - JITTER - RAMP)
        for a, v in col.items():
            if a in acts:
                assert np.all(v[early] == 0) and np.all(v[(t_prompt >= s1) & (t_prompt < s1 + 1)] == 0), a
                if hold.any():
                    assert v[hold].min() >= 0.95 * acts[a] - 1e-9 and v[hold].max() <= acts[a] + 1e-9, a
            elif a not in EYES or acts:
                assert np.all(v[inside] == 0), (a, s0)
    assert np.all(take.truth[t_prompt < 0] == 0)  # before the prompts start the actor is at rest


def test_the_actor_blinks_in_neutral_windows_only():
    take = take_for(1.0, 1.0)
    t_prompt = (np.arange(take.n_frames) / take.fps - 1.0) / 1.0
    blink = take.truth[:, [TRUTH_ACTIONS.index(a) for a in EYES]].max(axis=1)
    neutral = np.zeros(take.n_frames, bool)
    for s0, s1, acts in SEGMENTS:
        if not acts:
            neutral |= (t_prompt >= s0 + 0.3) & (t_prompt <= s1 - 0.3)
    assert blink.max() > 0.85 and np.all(blink[~neutral] == 0)
    starts = np.flatnonzero(np.diff((blink > 0.5).astype(int)) == 1)
    assert len(starts) >= 3 and np.all(np.diff(starts) >= 25)  # blinks at least 1 s apart
    assert (blink > 0.5).sum() <= 0.35 * 25 * len(starts)  # each under a third of a second


def test_labels_and_true_windows_in_recording_frames():
    offset_s, rate = 2.0, 1.03
    take = take_for(offset_s, rate)
    truth = take.protocol
    assert (truth.offset_s, truth.rate, truth.lag_s) == (offset_s, rate, LAG)
    assert len(truth.windows) == len(SEGMENTS)
    assert all(a.last + 1 == b.first for a, b in zip(truth.windows, truth.windows[1:]))  # they tile the take
    for w, (s0, s1, acts) in zip(truth.windows, SEGMENTS):
        assert (w.start_s, w.end_s, w.actions) == (s0, s1, acts)
        assert w.first == math.ceil((offset_s + rate * s0) * 25 - 1e-9)
        assert w.last == min(take.n_frames - 1, math.ceil((offset_s + rate * s1) * 25 - 1e-9) - 1)
        if not acts:
            assert w.onset is None and w.release is None
            continue
        assert w.first + (LAG - JITTER) * rate * 25 - 1 <= w.onset <= w.first + (LAG + JITTER) * rate * 25 + 1
        assert w.last - JITTER * rate * 25 - 1 <= w.release <= w.last
        for a in acts:
            ranges = [r for r in take.labels[a] if w.first <= r[0] <= w.last]
            assert len(ranges) == 1, (a, take.labels[a])
            a0, a1 = ranges[0]
            assert w.onset < a0 < a1 < w.release
            v = take.truth[:, TRUTH_ACTIONS.index(a)]
            assert np.all(v[a0:a1 + 1] >= 0.45 * acts[a])  # half its window's peak, whatever the intensity
    neutral = take.labels["neutral"]
    rest = np.zeros(take.n_frames, bool)
    for a, b in neutral:
        rest[a:b + 1] = True
    np.testing.assert_array_equal(rest, np.all(take.truth == 0, axis=1))


def test_the_landmarks_perform_the_truth():
    take = take_for(0.5, 1.0)
    smile = take.truth[:, TRUTH_ACTIONS.index("smile")]
    width = np.linalg.norm(take.landmarks[:, 54] - take.landmarks[:, 48], axis=1) / np.exp(take.pose[:, 2])
    assert width[smile > 0.95].min() > width[np.all(take.truth == 0, axis=1)].max() + 5.0
    actor = take.actor
    i = int(np.argmax(smile))
    np.testing.assert_allclose(take.landmarks[i], actor.posed(take.truth[i], take.pose[i]))


def test_the_same_arguments_give_the_same_take_and_the_seed_changes_the_jitter():
    a, b = take_for(1.0, 1.0), take_for(1.0, 1.0)
    np.testing.assert_array_equal(a.truth, b.truth)
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    c = take_for(1.0, 1.0, seed=99)
    assert not np.array_equal(a.truth, c.truth)
    assert [w.onset for w in a.protocol.windows] != [w.onset for w in c.protocol.windows]


def test_a_protocol_take_is_written_with_its_labels_and_windows(tmp_path: Path):
    take = synth.make_protocol_take(IDENT, [(0.0, 1.0, {}), (1.0, 2.2, {"smile": 1.0}), (2.2, 3.0, {})],
                                    offset_s=0.4, rate=1.02, size=(96, 96), session=2)
    paths = synth.write_take(take, tmp_path)
    labels = read_labels(paths["labels"])
    assert labels["smile"] == take.labels["smile"] and labels["neutral"] == take.labels["neutral"]
    doc = json.loads(paths["labels"].read_text())
    assert doc["take"] == "protocol" and doc["session"] == 2
    assert doc["protocol"]["offset_s"] == 0.4 and doc["protocol"]["rate"] == 1.02
    w = doc["protocol"]["windows"][1]
    assert w["actions"] == {"smile": 1.0} and w["frames"] == [take.protocol.windows[1].first,
                                                              take.protocol.windows[1].last]
    traj = read_trajectories(paths["truth"])
    np.testing.assert_allclose(traj.values, take.truth, atol=1e-5)
    assert traj.actions == TRUTH_ACTIONS


@pytest.mark.parametrize("segments, message", [
    ([(0.0, 2.0, {}), (1.5, 3.0, {"smile": 1.0})], "before the previous one ends"),
    ([(0.0, 2.0, {"grin": 1.0})], "unknown action"),
    ([(2.0, 2.0, {})], "not after its start"),
    ([(0.0, 2.0, {"smile": 1.5})], "intensities"),
    ([], "at least one segment"),
])
def test_bad_segments_are_refused(segments, message: str):
    with pytest.raises(ValueError, match=message):
        synth.make_protocol_take(IDENT, segments)
