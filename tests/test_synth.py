"""The synthetic actor: determinism, identities, actions in their regions, takes, files."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core import synth
from facemap_core.actions import ACTION_REGION, ACTIONS, EXPRESSIONS
from facemap_core.io.labels import read_labels
from facemap_core.io.landmarks import landmarks_header, read_landmarks_csv
from facemap_core.io.trajectories import read_trajectories
from facemap_core.model.schemes import load_scheme
from facemap_core.model.warp import warp_triangles
from facemap_core.synth.drawing import fast_warp

SCHEME = load_scheme("facemap77")
FOREHEAD_ACTIONS = ("surprised_forehead", "sad_forehead", "annoyed_forehead")


def one_hot(action: str, w: float = 1.0) -> np.ndarray:
    v = np.zeros(len(ACTIONS))
    v[ACTIONS.index(action)] = w
    return v


def hull_mask(points: np.ndarray, size: tuple[int, int], dilate: int = 0) -> np.ndarray:
    w, h = size
    m = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(m, cv2.convexHull(np.round(points).astype(np.int32)), 1)
    if dilate:
        m = cv2.dilate(m, np.ones((2 * dilate + 1, 2 * dilate + 1), np.uint8))
    return m.astype(bool)


def signed_areas(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


# -- determinism -------------------------------------------------------------------------------

def test_same_arguments_give_identical_takes_and_frames():
    a = synth.make_take(4, "performance", n_frames=40)
    b = synth.make_take(4, "performance", n_frames=40)
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    np.testing.assert_array_equal(a.truth, b.truth)
    assert a.seed == b.seed
    for i in (0, 17, 39):
        np.testing.assert_array_equal(a.render_frame(i), b.render_frame(i))
    first = list(itertools.islice(a.frames(), 3))
    again = list(itertools.islice(a.frames(), 3))
    for f, g, i in zip(first, again, range(3)):
        assert f.dtype == np.uint8 and f.shape == (256, 256, 3)
        np.testing.assert_array_equal(f, g)
        np.testing.assert_array_equal(f, a.render_frame(i))


def test_seed_changes_the_performance_but_not_the_person():
    a = synth.make_take(4, "performance", n_frames=60)
    b = synth.make_take(4, "performance", n_frames=60, seed=12345)
    assert not np.allclose(a.truth, b.truth)
    assert synth.make_take(4, "training", n_frames=60).seed != a.seed  # default seed depends on the take
    # same identity: identical neutral geometry
    assert a.actor is b.actor


def test_frames_are_rendered_lazily():
    take = synth.make_take(2, "performance", n_frames=40)
    it = take.frames()
    assert not isinstance(it, (list, tuple))
    assert next(it).shape == (256, 256, 3)
    with pytest.raises(IndexError):
        take.render_frame(40)


# -- identities --------------------------------------------------------------------------------

def test_identities_differ_in_geometry_and_colour():
    ids = [synth.synth_identity(i) for i in range(6)]
    assert len({(i.face_half_width, i.eye_spacing, i.nose_length) for i in ids}) == 6
    assert synth.synth_identity(3) == synth.synth_identity(3)
    shapes, colours = [], []
    for i in range(6):
        img, lm = synth.render_expression(i, {})
        iod = np.linalg.norm(lm[45] - lm[36])
        shapes.append((lm - lm.mean(axis=0)) / iod)
        face = hull_mask(lm[:27], (256, 256))
        colours.append(img[face].mean(axis=0))
    for a, b in itertools.combinations(range(6), 2):
        assert np.abs(shapes[a] - shapes[b]).max() > 0.05, (a, b)  # scale-free geometry differs
        assert np.abs(colours[a] - colours[b]).max() > 4.0, (a, b)  # mean face colour differs


def test_neutral_face_layout_follows_the_scheme():
    lm = synth.get_actor(0).points
    assert lm.shape == (77, 2)
    cx = lm[27, 0]
    # subject's left brow (22-26) and eye (42-47) are on the image's right
    assert (lm[22:27, 0] > cx).all() and (lm[17:22, 0] < cx).all()
    assert (lm[42:48, 0] > cx).all() and (lm[36:42, 0] < cx).all()
    # forehead points run from the subject's right temple (image left) to the left, above the brows
    assert np.all(np.diff(lm[68:77, 0]) > 0)
    assert lm[68:77, 1].max() < lm[17:27, 1].min()
    assert lm[8, 1] == lm[:, 1].max()  # chin lowest
    assert (lm >= 0).all() and (lm < 256).all()


# -- actions -----------------------------------------------------------------------------------

@pytest.mark.parametrize("action", ACTIONS)
def test_action_moves_only_its_region_landmarks(action):
    actor = synth.get_actor(1)
    d = actor.displacements[ACTIONS.index(action)]
    moved = set(np.nonzero(np.linalg.norm(d, axis=1) > 1e-9)[0].tolist())
    region = set(SCHEME.regions[ACTION_REGION[action]])
    assert moved and moved <= region, sorted(moved - region)
    assert np.linalg.norm(d, axis=1).max() >= 5.0  # clearly visible at 256 x 256


def test_action_directions():
    actor = synth.get_actor(0)
    d = {a: actor.displacements[ACTIONS.index(a)] for a in ACTIONS}
    assert (d["surprised_forehead"][17:27, 1] < -7).all()  # both brows up
    assert (d["surprised_forehead"][68:77, 1] < 0).all()  # forehead up slightly
    assert d["smile"][48, 0] < -5 and d["smile"][54, 0] > 5  # corners out ...
    assert d["smile"][48, 1] < -5 and d["smile"][54, 1] < -5  # ... and up
    assert d["sad_forehead"][21, 1] < d["sad_forehead"][17, 1] - 5  # inner brow ends up
    assert d["frown"][48, 1] > 4 and d["frown"][54, 1] > 4  # corners down
    assert d["annoyed_forehead"][21, 1] > 4 and d["annoyed_forehead"][21, 0] > 2  # down and together
    assert d["annoyed_forehead"][22, 0] < -2
    assert d["nose_wrinkle"][31, 1] < -3 and d["nose_wrinkle"][51, 1] < -3  # nose sides and upper lip up
    assert (d["left_brow_raise"][22:27, 1] < -7).all() and not d["left_brow_raise"][17:22].any()
    assert (d["left_brow_lower"][22:27, 1] > 3).all()
    assert (d["right_brow_raise"][17:22, 1] < -7).all() and not d["right_brow_raise"][22:27].any()
    assert (d["right_brow_lower"][17:22, 1] > 3).all()


@pytest.mark.parametrize("action", ACTIONS)
def test_action_texture_change_is_visible_and_in_its_region(action):
    actor = synth.get_actor(2)
    base = actor.base
    delta = np.abs(actor.texture(one_hot(action)) - base).mean(axis=2)
    assert delta.max() >= 20.0  # clearly visible texture change
    region = hull_mask(actor.points[SCHEME.regions[ACTION_REGION[action]]], actor.size, dilate=6)
    outside = delta[~region]
    assert outside.max() < 3.0
    assert delta[region].sum() > 0.98 * delta.sum()


def test_rendered_change_stays_in_place():
    """Neutral vs action at intensity 1 in the rendered image (clean, no nuisances)."""
    ident = 3
    neutral, lm = synth.render_expression(ident, {})
    neutral = neutral.astype(np.float32)
    size = (256, 256)
    cx = lm[27, 0]
    forehead = np.zeros((256, 256), bool)
    forehead[: int(lm[17:27, 1].min()) - 2] = True
    mouth = hull_mask(lm[48:60], size, dilate=4)
    forehead_region = hull_mask(lm[SCHEME.regions["forehead"]], size)
    lower = np.zeros((256, 256), bool)
    lower[int(lm[30, 1]):] = True
    image_left = np.zeros((256, 256), bool)
    image_left[:, : int(cx) - 3] = True
    image_right = np.zeros((256, 256), bool)
    image_right[:, int(cx) + 3:] = True

    def diff(action: str) -> np.ndarray:
        img, _ = synth.render_expression(ident, {action: 1.0})
        return np.abs(img.astype(np.float32) - neutral).mean(axis=2)

    for a in ("smile", "frown", "nose_wrinkle"):
        d = diff(a)
        assert d[forehead].max() == 0, a
        assert d[mouth].mean() > 8, a
    for a in FOREHEAD_ACTIONS:
        d = diff(a)
        assert d[lower].max() == 0, a
        assert d[forehead_region].mean() > 3, a
    for a, other_side in (("left_brow_raise", image_left), ("left_brow_lower", image_left),
                          ("right_brow_raise", image_right), ("right_brow_lower", image_right)):
        d = diff(a)
        assert d[other_side].max() == 0, a  # the subject's left brow is on the image right
        assert d[lower].max() == 0, a
        assert d[~other_side].max() > 20, a


def test_no_triangle_folds_at_full_intensity():
    for ident in range(6):
        actor = synth.get_actor(ident)
        ref = signed_areas(actor.all_points, actor.triangles)
        combos = [one_hot(a) for a in ACTIONS]
        combos += [one_hot(f) + one_hot(g) for f, g in EXPRESSIONS.values()]
        combos.append(one_hot("left_brow_raise") + one_hot("right_brow_lower") + one_hot("smile"))
        for v in combos:
            for pose in (None, (3.0, 2.5, np.log(1.03), np.radians(3)), (-3.0, -2.5, -np.log(1.03), -np.radians(3))):
                dst = actor.mesh_points(v, pose)
                assert (signed_areas(dst, actor.triangles) / ref).min() > 0.1


def test_fast_warp_matches_warp_triangles():
    actor = synth.get_actor(0)
    v = one_hot("smile", 0.8) + one_hot("surprised_forehead", 0.6)
    pose = (2.0, -1.5, 0.02, 0.03)
    tex = actor.texture(v)
    dst = actor.mesh_points(v, pose)
    ours = fast_warp(tex, actor.all_points, dst, actor.triangles, actor.size, actor._grid)
    ref, mask = warp_triangles(tex, actor.all_points, dst, actor.triangles, actor.size)
    assert mask.all()
    assert np.abs(ours - ref).max() < 2.0 and np.abs(ours - ref).mean() < 0.05


def test_landmarks_are_the_posed_points():
    take = synth.make_take(5, "performance", n_frames=40)
    actor = take.actor
    for i in (0, 20, 39):
        np.testing.assert_allclose(take.landmarks[i], actor.posed(take.truth[i], take.pose[i]))
    # head motion and lighting drift are present but small
    assert 0.5 < np.abs(take.pose[:, :2]).max() <= 3.0
    assert np.abs(take.pose[:, 2]).max() <= np.log(1.03) + 1e-9
    assert np.abs(take.pose[:, 3]).max() <= np.radians(3) + 1e-9


def test_sensor_noise_level():
    actor = synth.get_actor(0)
    v = np.zeros(10)
    clean, _ = actor.render(v)
    noisy, _ = actor.render(v, noise_seed=(1, 2, 3))
    d = noisy.astype(float) - clean.astype(float)
    assert 1.5 < d.std() < 2.5


# -- takes -------------------------------------------------------------------------------------

def test_default_lengths():
    assert 400 <= synth.TRAINING_FRAMES <= 500
    assert synth.make_take(0, "training").truth.shape == (synth.TRAINING_FRAMES, 10)
    assert synth.make_take(0, "performance").truth.shape == (300, 10)
    for n in (200, 1000, 4000):
        t = synth.make_take(0, "training", n_frames=n)
        assert t.truth.shape == (n, 10) and t.landmarks.shape == (n, 77, 2)
    with pytest.raises(ValueError):
        synth.make_take(0, "rehearsal")
    for take in ("training", "performance"):  # tiny takes work (other tests want a few plausible faces)
        for n in (1, 3):
            t = synth.make_take(5, take, n_frames=n)
            assert t.landmarks.shape == (n, 77, 2) and np.isfinite(t.truth).all()
            assert t.render_frame(n - 1).shape == (256, 256, 3)


@pytest.mark.parametrize("n", [None, 200, 1000])
def test_training_labels_cover_all_actions_and_pair_as_table_1(n):
    take = synth.make_take(7, "training", n_frames=n)
    labels = take.labels
    assert set(labels) == set(ACTIONS) | {"neutral"}
    assert all(labels[a] for a in ACTIONS) and labels["neutral"]
    truth = take.truth
    assert truth.min() >= 0 and truth.max() <= 1
    for a in ACTIONS:
        for s, e in labels[a]:
            assert (truth[s:e + 1, ACTIONS.index(a)] >= 0.5).all()
    for s, e in labels["neutral"]:
        assert (truth[s:e + 1] == 0).all()
    # each expression's two actions are performed together, and nothing else is
    for fore, low in EXPRESSIONS.values():
        assert labels[fore] == labels[low]
        np.testing.assert_allclose(truth[:, ACTIONS.index(fore)] > 0, truth[:, ACTIONS.index(low)] > 0)
    active = truth > 0
    for a in ("left_brow_raise", "left_brow_lower", "right_brow_raise", "right_brow_lower"):
        j = ACTIONS.index(a)
        assert active[active[:, j]].sum(axis=1).max() == 1  # the eyebrow actions one at a time
    # order of §2: happiness, sadness, disgust, then the four eyebrow actions
    starts = [labels[a][0][0] for a in ("surprised_forehead", "sad_forehead", "annoyed_forehead",
                                        "left_brow_raise", "left_brow_lower", "right_brow_raise", "right_brow_lower")]
    assert starts == sorted(starts)


def test_longer_training_repeats_with_varied_peaks():
    take = synth.make_take(7, "training", n_frames=1000)
    assert all(len(take.labels[a]) == 2 for a in ACTIONS)
    peaks = []
    for a in ACTIONS:
        col = take.truth[:, ACTIONS.index(a)]
        (s1, e1), (s2, e2) = take.labels[a]
        peaks.append((col[s1:e1 + 1].max(), col[s2:e2 + 1].max()))
    assert all(p1 == pytest.approx(1.0) for p1, _ in peaks)
    assert all(0.6 <= p2 <= 1.0 for _, p2 in peaks) and len({round(p2, 6) for _, p2 in peaks}) >= 4


def count_peaks(x: np.ndarray, height: float = 0.6) -> int:
    """Number of separate runs above ``height``."""
    above = np.concatenate([[False], x >= height, [False]])
    return int(np.sum(np.diff(above.astype(int)) == 1))


@pytest.mark.parametrize("ident,seed", [(0, None), (1, None), (2, 5), (3, 99), (9, 1234)])
def test_performance_trajectories(ident, seed):
    take = synth.make_take(ident, "performance", seed=seed)
    assert take.labels is None
    t = take.truth
    assert t.shape == (300, 10) and t.min() >= 0 and t.max() <= 1
    c = {a: t[:, ACTIONS.index(a)] for a in ACTIONS}
    assert ((np.stack([c[a] for a in FOREHEAD_ACTIONS]) > 0).sum(axis=0) <= 1).all()
    assert not ((c["left_brow_raise"] > 0) & (c["left_brow_lower"] > 0)).any()
    assert not ((c["right_brow_raise"] > 0) & (c["right_brow_lower"] > 0)).any()
    for a in ACTIONS:
        assert count_peaks(c[a]) >= 2, a
    assert np.abs(np.diff(t, axis=0)).max() < 0.35  # smooth
    lower = np.stack([c["smile"], c["frown"], c["nose_wrinkle"]]) > 0.05
    assert lower.sum(axis=0).max() <= 2  # lower-face actions overlap a little at most


# -- files -------------------------------------------------------------------------------------

def test_write_take_training(tmp_path: Path):
    take = synth.make_take(6, "training", n_frames=60, size=(128, 128))
    paths = synth.write_take(take, tmp_path / "take")
    assert set(paths) == {"video", "landmarks", "truth", "labels"}
    assert sorted(p.name for p in (tmp_path / "take").iterdir()) == ["labels.json", "landmarks.csv", "truth.csv",
                                                                     "video.mp4"]
    header = paths["landmarks"].read_text().splitlines()[0].split(",")
    assert header == landmarks_header(77)
    frames, pts = read_landmarks_csv(paths["landmarks"])
    np.testing.assert_array_equal(frames, np.arange(60))
    np.testing.assert_allclose(pts, take.landmarks, atol=1e-3)
    assert paths["truth"].read_text().splitlines()[0] == ",".join(["frame", "time_s", *ACTIONS, "head_roll"])
    traj = read_trajectories(paths["truth"], require_all=True)
    np.testing.assert_allclose(traj.values, take.truth, atol=1e-5)
    assert traj.fps == pytest.approx(25.0)
    assert read_labels(paths["labels"]) == {k: sorted(v) for k, v in take.labels.items()}
    assert json.loads(paths["labels"].read_text())["format"] == "facemap-labels"
    cap = cv2.VideoCapture(str(paths["video"]))
    n, first = 0, None
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        if first is None:
            first = frame
        n += 1
    cap.release()
    assert n == len(frames) == 60
    assert first.shape == (128, 128, 3)
    assert np.abs(first.astype(float) - take.render_frame(0).astype(float)).mean() < 6  # lossy codec


def test_write_take_performance_has_no_labels(tmp_path: Path):
    take = synth.make_take(6, "performance", n_frames=40, size=(128, 96))
    paths = synth.write_take(take, tmp_path)
    assert "labels" not in paths and not (tmp_path / "labels.json").exists()
    cap = cv2.VideoCapture(str(paths["video"]))
    assert int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == 128 and int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == 96
    cap.release()


def test_write_take_failure_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    take = synth.make_take(6, "training", n_frames=60, size=(96, 96))

    def broken(i: int) -> np.ndarray:
        if i == 30:
            raise RuntimeError("disk on fire")
        return np.zeros((96, 96, 3), np.uint8)

    monkeypatch.setattr(take, "render_frame", broken)
    with pytest.raises(RuntimeError):
        synth.write_take(take, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_contact_sheet():
    take = synth.make_take(1, "training", n_frames=60, size=(96, 96))
    sheet = synth.contact_sheet(take, [0, 10, 20, 30, 40], cols=3)
    assert sheet.shape == (192, 288, 3) and sheet.dtype == np.uint8
    assert np.abs(sheet[96:, 192:].astype(int) - 255).max() == 0  # the unused tile stays blank


def test_render_noise_is_seeded_sensor_noise():
    """A frame is a function of its arguments; the seed picks zero-mean noise of the given sigma, which never
    moves the landmarks. (Render speed is measured by scripts/bench_synth.py, not here.)"""
    actor = synth.get_actor(0)
    v = np.full(10, 0.3)
    pose, light = (1, 1, 0.01, 0.01), (1.0, 2.0, 0.02, 0.02)
    clean, lm = actor.render(v, pose, light)
    frames = [actor.render(v, pose, light, (0, i, 7), noise_sigma=4.0) for i in range(3)]
    again, lm_again = actor.render(v, pose, light, (0, 0, 7), noise_sigma=4.0)
    np.testing.assert_array_equal(again, frames[0][0])
    np.testing.assert_array_equal(lm_again, lm)
    for _, pts in frames:
        np.testing.assert_array_equal(pts, lm)
    assert not np.array_equal(frames[0][0], frames[1][0])
    inside = (clean > 20) & (clean < 235)  # where the noise is not clipped
    assert inside.mean() > 0.5
    for img, _ in frames:
        d = img.astype(np.float64) - clean
        assert abs(d[inside].mean()) < 0.05
        assert d[inside].std() == pytest.approx(np.sqrt(4.0**2 + 1 / 6), rel=0.05)  # plus two roundings
    np.testing.assert_array_equal(actor.render(v, pose, light, (0, 1, 7), noise_sigma=0.0)[0], clean)
