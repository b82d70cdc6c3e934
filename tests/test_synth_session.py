"""A later session of the synthetic actor: the same person and performance, seen with glasses, another light and
in another room; a few frames' landmarks written for annotating it."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core import synth
from facemap_core.cli.main import main
from facemap_core.io.labels import read_labels
from facemap_core.io.landmarks import read_landmarks_csv
from facemap_core.synth.session import WARM_SIDE_LIGHT, Session

IDENT = 4
GLASSES = Session(glasses=True)
LIGHT = Session(light=WARM_SIDE_LIGHT)
ROOM = Session(backdrop="room")


def hull_mask(points: np.ndarray, size: tuple[int, int], grow: int = 0) -> np.ndarray:
    m = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillConvexPoly(m, cv2.convexHull(np.round(points).astype(np.int32)), 1)
    if grow > 0:
        m = cv2.dilate(m, np.ones((2 * grow + 1, 2 * grow + 1), np.uint8))
    elif grow < 0:
        m = cv2.erode(m, np.ones((-2 * grow + 1, -2 * grow + 1), np.uint8))
    return m.astype(bool)


def render(session: Session | int, pose=None, **w: float) -> tuple[np.ndarray, np.ndarray]:
    actor = synth.get_actor(IDENT)
    v = np.zeros(len(actor.names))
    for a, x in w.items():
        v[actor.names.index(a)] = x
    return actor.render(v, pose, session=synth.session.session_look(session))


def test_the_second_session_is_the_same_performance_seen_differently():
    first = synth.make_take(IDENT, "performance", n_frames=40)
    second = synth.make_take(IDENT, "performance", n_frames=40, session=2)
    assert second.session == synth.SESSIONS[2] and first.session.is_first
    for name in ("landmarks", "truth", "pose", "lighting"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    assert first.actor is second.actor  # the same person: geometry, skin, the actions' motion and texture
    for i in (0, 20, 39):
        a, b = first.render_frame(i).astype(float), second.render_frame(i).astype(float)
        assert np.abs(a - b).mean() > 15.0
        np.testing.assert_array_equal(second.render_frame(i), second.render_frame(i))


def test_the_first_session_renders_as_without_a_session():
    take = synth.make_take(IDENT, "performance", n_frames=6)
    same = synth.make_take(IDENT, "performance", n_frames=6, session=synth.Session())
    actor = take.actor
    for i in range(6):
        plain, _ = actor.render(take.truth[i], take.pose[i], take.lighting[i], (take.seed, i, 7))
        np.testing.assert_array_equal(take.render_frame(i), plain)
        np.testing.assert_array_equal(same.render_frame(i), plain)


def test_glasses_darken_the_eye_region_and_leave_the_rest_and_the_landmarks():
    plain, lm = render(1)
    worn, lm_worn = render(GLASSES)
    np.testing.assert_array_equal(lm, lm_worn)
    size = synth.get_actor(IDENT).size
    for eye in (range(36, 42), range(42, 48)):
        m = hull_mask(lm[list(eye)], size, grow=3)
        assert worn[m].mean() < 0.9 * plain[m].mean()  # the tint, through the faint reflection
    below_nose = int(lm[33, 1]) + 3
    np.testing.assert_array_equal(worn[below_nose:], plain[below_nose:])


def test_the_glasses_move_with_the_head_not_with_the_lids():
    def change(pose, **w: float) -> np.ndarray:
        return np.abs(render(GLASSES, pose, **w)[0].astype(float) - render(1, pose, **w)[0]).sum(axis=2)

    def centroid(d: np.ndarray) -> np.ndarray:
        ys, xs = np.mgrid[0:d.shape[0], 0:d.shape[1]]
        return np.array([(xs * d).sum(), (ys * d).sum()]) / d.sum()

    still = centroid(change(None))
    moved = centroid(change((6.0, -4.0, 0.0, 0.0)))
    np.testing.assert_allclose(moved - still, (6.0, -4.0), atol=0.4)
    closed = change(None, left_eye_blink=1.0, right_eye_blink=1.0)
    frame = change(None) > 60  # the dark frame, where it covers skin or eye alike
    assert np.mean(closed[frame] > 60) > 0.9


def test_the_other_light_comes_from_the_image_right_and_is_warm():
    plain, lm = render(1)
    lit, _ = render(LIGHT)
    size = synth.get_actor(IDENT).size
    face = hull_mask(np.concatenate([lm[:17], lm[68:77]]), size, grow=-4)
    cx = int(round(lm[27, 0]))
    right, left = face.copy(), face.copy()
    right[:, :cx + 4] = False
    left[:, cx - 4:] = False

    def side_ratio(img: np.ndarray) -> float:
        grey = img.astype(float).mean(axis=2)
        return grey[right].mean() / grey[left].mean()

    assert side_ratio(lit) > side_ratio(plain) * 1.15
    warmth = [img[face][:, 2].astype(float).mean() / img[face][:, 0].astype(float).mean() for img in (plain, lit)]
    assert warmth[1] > warmth[0] * 1.15


def test_another_room_behind_the_same_face_stays_put_as_the_head_moves():
    plain, lm = render(1)
    room, _ = render(ROOM)
    size = synth.get_actor(IDENT).size
    face = hull_mask(np.concatenate([lm[:17], lm[68:77]]), size, grow=-3)
    assert np.abs(room[face].astype(int) - plain[face]).max() <= 1
    corner = np.zeros(face.shape, bool)
    corner[:40, :40] = corner[:40, -40:] = True
    assert np.abs(room[corner].astype(float) - plain[corner]).mean() > 20.0
    moved, _ = render(ROOM, (8.0, 3.0, 0.03, 0.04))
    np.testing.assert_array_equal(moved[corner], room[corner])


def test_a_session_2_training_take_records_its_session_and_a_few_keyframes(tmp_path: Path):
    take = synth.make_take(IDENT, "training", n_frames=60, size=(96, 96), session=2)
    paths = synth.write_take(take, tmp_path, keyframes=5)
    frames, pts = read_landmarks_csv(paths["keyframes"])
    np.testing.assert_array_equal(frames, synth.keyframe_indices(60, 5))
    assert len(frames) == 5 and frames[0] > 0 and frames[-1] < 59 and np.all(np.diff(frames) >= 10)
    np.testing.assert_allclose(pts, take.landmarks[frames], atol=6e-4)
    assert json.loads(paths["labels"].read_text())["session"] == 2
    read_labels(paths["labels"])
    with pytest.raises(ValueError, match="keyframes"):
        synth.write_take(take, tmp_path / "none", keyframes=[70])
    assert not (tmp_path / "none").exists()


def test_synth_session_2_on_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    args = ["synth", "--identity", str(IDENT), "--take", "performance", "--frames", "12", "--size", "96x96"]
    assert main([*args, "-o", str(tmp_path / "one")]) == 0
    assert main([*args, "--session", "2", "--keyframes", "3", "-o", str(tmp_path / "two")]) == 0
    assert "session 2" in capsys.readouterr().out
    for name in ("landmarks.csv", "truth.csv"):
        assert (tmp_path / "one" / name).read_text() == (tmp_path / "two" / name).read_text()
    frames, _ = read_landmarks_csv(tmp_path / "two" / "keyframes.csv")
    assert list(frames) == [2, 6, 10]
    assert not (tmp_path / "one" / "keyframes.csv").exists()
    assert main([*args, "--keyframes", "0", "-o", str(tmp_path / "bad")]) == 2
    assert "--keyframes" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_unknown_sessions_are_refused():
    with pytest.raises(ValueError, match="session must be one of"):
        synth.make_take(IDENT, "performance", n_frames=5, session=3)
    with pytest.raises(ValueError, match="backdrop"):
        Session(backdrop="beach")
