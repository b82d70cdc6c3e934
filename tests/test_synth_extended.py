"""The synthetic actor beyond Table 1: the jaw opening onto a dark mouth with teeth, the eyelids
closing, their truth columns, training segments, talking and blinks in performances."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import TEST_IDENTITY, TEST_IDENTITY_B

from facemap_core import synth
from facemap_core.actions import ACTIONS, DEFAULT_ACTIONS
from facemap_core.io.labels import read_labels
from facemap_core.io.trajectories import read_trajectories
from facemap_core.model.schemes import load_scheme
from facemap_core.synth.takes import TRUTH_ACTIONS

SCHEME = load_scheme("facemap77")
EXTRA = ("jaw_open", "left_eye_blink", "right_eye_blink")
LIDS = {"left_eye_blink": ((43, 47), (44, 46)), "right_eye_blink": ((38, 40), (37, 41))}
EYE = {"left_eye_blink": list(range(42, 48)), "right_eye_blink": list(range(36, 42))}


def weights(actor: synth.SynthActor, **w: float) -> np.ndarray:
    v = np.zeros(len(actor.names))
    for a, x in w.items():
        v[actor.names.index(a)] = x
    return v


def poly_mask(points: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    m = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillPoly(m, [np.round(points).astype(np.int32)], 1)
    return m.astype(bool)


def signed_areas(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def test_the_truth_has_a_column_for_every_default_action():
    assert TRUTH_ACTIONS == DEFAULT_ACTIONS and set(EXTRA) <= set(TRUTH_ACTIONS)
    assert TRUTH_ACTIONS[:len(ACTIONS)] == ACTIONS  # Table 1's ten first, in its order
    actor = synth.get_actor(TEST_IDENTITY)
    assert actor.names[:len(DEFAULT_ACTIONS)] == DEFAULT_ACTIONS


@pytest.mark.parametrize("ident", [TEST_IDENTITY, TEST_IDENTITY_B])
def test_jaw_drops_inside_the_mouth_region(ident):
    actor = synth.get_actor(ident)
    d = actor.displacements[actor.names.index("jaw_open")]
    moved = set(np.flatnonzero(np.linalg.norm(d, axis=1) > 1e-9).tolist())
    assert moved <= set(SCHEME.regions["mouth"]), sorted(moved - set(SCHEME.regions["mouth"]))
    assert (d[[55, 56, 57, 58, 59, 65, 66, 67], 1] > 12).all()  # the lower lip goes down
    assert (d[6:11, 1] > 12).all() and d[8, 1] == d[:, 1].max()  # the chin most
    assert np.abs(d[[50, 51, 52, 61, 62, 63], 1]).max() < 1.5  # the upper lip stays
    iod = np.linalg.norm(actor.points[45] - actor.points[36])
    gap = lambda p: np.linalg.norm(p[[61, 62, 63]] - p[[67, 66, 65]], axis=1).mean() / iod  # noqa: E731
    opened = actor.shape(weights(actor, jaw_open=1.0))
    assert gap(opened) - gap(actor.points) > 0.2


@pytest.mark.parametrize("action", ["left_eye_blink", "right_eye_blink"])
def test_a_blink_brings_the_upper_lid_to_the_lower(action):
    actor = synth.get_actor(TEST_IDENTITY)
    d = actor.displacements[actor.names.index(action)]
    moved = set(np.flatnonzero(np.linalg.norm(d, axis=1) > 1e-9).tolist())
    assert moved <= set(EYE[action])  # its own eye only
    closed = actor.shape(weights(actor, **{action: 1.0}))
    for up, lo in LIDS[action]:
        open_gap = actor.points[lo, 1] - actor.points[up, 1]
        assert open_gap > 4 and 0 < closed[lo, 1] - closed[up, 1] < 0.1 * open_gap  # nearly shut, not crossed
    cx = actor.points[27, 0]
    side = np.sign(actor.points[EYE[action], 0] - cx)
    assert (side == (1 if action.startswith("left") else -1)).all()  # subject's left = image right


def test_no_triangle_folds_with_the_jaw_and_the_lids():
    for ident in range(6):
        actor = synth.get_actor(ident)
        ref = signed_areas(actor.all_points, actor.triangles)
        combos = [dict(jaw_open=1.0), dict(jaw_open=1.0, smile=1.0), dict(jaw_open=1.0, frown=1.0),
                  dict(jaw_open=1.0, nose_wrinkle=1.0), dict(left_eye_blink=1.0, left_brow_lower=1.0),
                  dict(right_eye_blink=1.0, right_brow_lower=1.0),
                  dict(left_eye_blink=1.0, right_eye_blink=1.0, annoyed_forehead=1.0)]
        for w in combos:
            for pose in (None, (3.0, 2.5, np.log(1.03), np.radians(3)), (-3.0, -2.5, -np.log(1.03), -np.radians(3))):
                dst = actor.mesh_points(weights(actor, **w), pose)
                assert (signed_areas(dst, actor.triangles) / ref).min() > 0.02, (ident, w)


def test_open_mouth_is_dark_with_teeth_and_changes_only_the_lower_face():
    neutral, lm0 = synth.render_expression(TEST_IDENTITY, {})
    img, lm = synth.render_expression(TEST_IDENTITY, {"jaw_open": 1.0})
    inner = np.concatenate([lm[60:65], lm[[65, 66, 67]]])
    mouth = poly_mask(inner, (256, 256))
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)[mouth].astype(float)
    skin = float(np.mean(synth.synth_identity(TEST_IDENTITY).skin_bgr))
    assert mouth.sum() > 150
    assert np.mean(grey < 0.5 * skin) > 0.3  # a dark inner mouth ...
    assert np.mean(grey > 170) > 0.08  # ... and bright teeth
    diff = np.abs(img.astype(float) - neutral.astype(float)).max(axis=2)
    assert diff[: int(lm0[30, 1])].max() == 0  # nothing above the nose tip changes
    half, _ = synth.render_expression(TEST_IDENTITY, {"jaw_open": 0.3})
    mid = np.abs(half.astype(float) - neutral.astype(float)).mean()
    assert 0 < mid < diff.mean()  # opens by degrees


@pytest.mark.parametrize("action", ["left_eye_blink", "right_eye_blink"])
def test_a_closed_eye_shows_lid_not_eye(action):
    idn = synth.synth_identity(TEST_IDENTITY)
    neutral, lm0 = synth.render_expression(TEST_IDENTITY, {})
    img, _ = synth.render_expression(TEST_IDENTITY, {action: 1.0})
    eye = poly_mask(lm0[EYE[action]], (256, 256))
    skin = np.asarray(idn.skin_bgr)
    before = np.linalg.norm(neutral[eye].astype(float) - skin, axis=1).mean()
    after = np.linalg.norm(img[eye].astype(float) - skin, axis=1).mean()
    assert after < 0.5 * before  # the open eye's white and iris are gone
    white = (cv2.cvtColor(neutral, cv2.COLOR_BGR2GRAY) > 190) & eye
    assert white.sum() > 10 and (cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)[white] > 190).mean() < 0.1
    diff = np.abs(img.astype(float) - neutral.astype(float)).max(axis=2)
    cx = int(lm0[27, 0])
    other = np.zeros_like(diff, bool)
    other[:, : cx - 3] = action.startswith("left")  # the subject's left eye is on the image right
    other[:, cx + 3:] = not action.startswith("left")
    assert diff[other].max() == 0


def test_training_take_adds_the_jaw_and_both_eyes_after_the_ten():
    take = synth.make_take(TEST_IDENTITY, "training", extended=True)
    assert take.truth.shape == (synth.takes.EXTENDED_TRAINING_FRAMES, len(DEFAULT_ACTIONS))
    labels = take.labels
    last_ten = max(b for a in ACTIONS for _, b in labels[a])
    col = DEFAULT_ACTIONS.index
    for a in EXTRA:
        assert labels[a] and labels[a][0][0] > last_ten, a
        for s, e in labels[a]:
            assert (take.truth[s:e + 1, col(a)] >= 0.5).all()
    assert labels["left_eye_blink"] == labels["right_eye_blink"]  # both eyes closed together
    jaw = take.truth[:, col("jaw_open")] > 0
    assert take.truth[jaw].astype(bool).sum(axis=1).max() == 1  # the jaw alone
    for s, e in labels["neutral"]:
        assert (take.truth[s:e + 1] == 0).all()
    # the ten keep their schedule: the first expression starts where it always did
    assert labels["surprised_forehead"][0] == labels["smile"][0]


def test_performance_talks_and_blinks():
    fps = 25.0
    take = synth.make_take(TEST_IDENTITY_B, "performance", fps=fps, extended=True)
    col = DEFAULT_ACTIONS.index
    jaw = take.truth[:, col("jaw_open")]
    above = np.diff(np.concatenate([[0], (jaw > 0.1).astype(int), [0]]))
    assert (above == 1).sum() >= 5  # syllables, not one long opening
    assert jaw.max() >= 0.75  # and at least one wide opening
    left, right = take.truth[:, col("left_eye_blink")], take.truth[:, col("right_eye_blink")]
    for eye in (left, right):
        runs = np.diff(np.concatenate([[0], (eye > 0.05).astype(int), [0]]))
        starts, ends = np.flatnonzero(runs == 1), np.flatnonzero(runs == -1)
        assert len(starts) >= 2 and eye.max() >= 0.85
        assert ((ends - starts) <= 8).all() and ((ends - starts) >= 2).all()  # a few frames at 25 fps
    wink = ((left > 0.8) & (right < 0.05)) | ((right > 0.8) & (left < 0.05))
    assert wink.any()  # one eye at a time too, so left and right can be told apart
    np.testing.assert_allclose(take.landmarks[10], take.actor.posed(take.truth[10], take.pose[10]))


def test_extended_truth_is_written_and_read_back(tmp_path):
    take = synth.make_take(TEST_IDENTITY, "performance", n_frames=80, extended=True)
    synth.write_take(take, tmp_path)
    tr = read_trajectories(tmp_path / "truth.csv")
    assert tuple(tr.actions) == DEFAULT_ACTIONS
    np.testing.assert_allclose(tr.values, take.truth, atol=1e-5)
    train = synth.make_take(TEST_IDENTITY, "training", n_frames=400, extended=True)
    synth.write_take(train, tmp_path / "t")
    labels = read_labels(tmp_path / "t" / "labels.json")
    assert all(labels[a] for a in EXTRA)
