"""Head pose (``fit.headpose``): the generic 3-D face, roll/yaw/pitch of known poses, the fit's head columns
against the synthetic actor's true roll, real footage against landmark proxies, and Live Link Face's head angles."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import PERSON_C_HALF, PERSON_C_REFERENCE, needs_real_data

from facemap_core.actions import ACTIONS
from facemap_core.cli.main import main as cli_main
from facemap_core.fit.headpose import PNP_POINTS, HeadPose, generic_landmarks_3d
from facemap_core.fit.track import FrameFit, TrackWriter
from facemap_core.io.livelinkface import head_pose_columns, read_livelinkface_take
from facemap_core.io.trajectories import HEAD_COLUMNS, Trajectories, read_trajectories
from facemap_core.targets.arkit import write_take_livelinkface

SIZE = (320, 240)


def _r(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def projected(yaw: float = 0.0, pitch: float = 0.0, f: float = 320.0, at: tuple[float, float, float] = (0, 0, 12)
              ) -> np.ndarray:
    """The generic face's 68 points seen by a pinhole camera, turned by yaw/pitch (degrees, FaceMap's signs),
    its centre ``at`` (camera axes, head units)."""
    obj = generic_landmarks_3d()
    # FaceMap's yaw turns about the head's up axis (-y in OpenCV object axes), its pitch about -x
    rvec = cv2.Rodrigues(cv2.Rodrigues(np.array([0.0, -np.radians(yaw), 0.0]))[0]
                         @ cv2.Rodrigues(np.array([-np.radians(pitch), 0.0, 0.0]))[0])[0]
    cam = np.array([[f, 0, SIZE[0] / 2], [0, f, SIZE[1] / 2], [0, 0, 1.0]])
    tvec = np.asarray(at, dtype=np.float64) - cv2.Rodrigues(rvec)[0] @ obj.mean(axis=0)
    pts, _ = cv2.projectPoints(obj, rvec, tvec, cam, None)
    return pts.reshape(-1, 2)


def test_generic_face_is_derived_from_facemaps_own_geometry() -> None:
    p = generic_landmarks_3d()
    assert p.shape == (68, 3) and np.isfinite(p).all()
    assert int(np.argmin(p[:, 2])) in (30, 33, 29)  # the nose tip is nearest the camera
    right, left = p[36:42].mean(axis=0), p[42:48].mean(axis=0)
    assert right[0] < 0 < left[0] and abs(right[0] + left[0]) < 1e-6  # subject's right eye on the image left
    assert p[8, 1] > p[30, 1] > p[27, 1] > p[19, 1]  # chin below the nose below its bridge below the brows (y down)


@pytest.mark.parametrize("yaw,pitch", [(10.0, 0.0), (-12.0, 0.0), (0.0, 8.0), (0.0, -6.0), (7.0, -5.0)])
def test_known_yaw_and_pitch_are_recovered(yaw: float, pitch: float) -> None:
    hp = HeadPose(projected(), (36, 45), SIZE)
    roll, y, p, x0, y0, scale = hp(projected(yaw, pitch))
    assert y == pytest.approx(yaw, abs=0.6) and p == pytest.approx(pitch, abs=0.6)
    assert abs(roll) < 0.6 and scale > 10
    assert np.all(np.isfinite([x0, y0]))


def test_batch_pnp_equals_opencvs_iterative_solve_pnp() -> None:
    """fit.pnp.solve_pnp minimises the reprojection error as cv2.solvePnP(SOLVEPNP_ITERATIVE) does, for a
    stack of noisy, turned, moved faces at once; a frame solved alone gives the same as in the stack."""
    from facemap_core.fit.pnp import solve_pnp

    rng = np.random.default_rng(3)
    obj = generic_landmarks_3d()[list(PNP_POINTS)]
    cam = np.array([[320.0, 0, SIZE[0] / 2], [0, 320.0, SIZE[1] / 2], [0, 0, 1.0]])
    poses = [(rng.uniform(-35, 35), rng.uniform(-20, 20), (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(9, 16)))
             for _ in range(40)]
    img = np.stack([projected(y, p, at=at)[list(PNP_POINTS)] for y, p, at in poses])
    img += rng.normal(0, 0.8, img.shape)  # pixel noise: the minimum is no longer an exact fit
    rot, trans = solve_pnp(obj, img, cam)
    size = np.linalg.norm(obj - obj.mean(axis=0))
    for i, pts in enumerate(img):  # OpenCV from the same start (its own start may land behind the camera)
        c = pts.mean(axis=0)
        tz = 320.0 * size / np.linalg.norm(pts - c)
        t0 = np.array([(c[0] - SIZE[0] / 2) * tz / 320.0, (c[1] - SIZE[1] / 2) * tz / 320.0, tz]).reshape(3, 1)
        ok, rvec, tvec = cv2.solvePnP(obj, pts.reshape(-1, 1, 2), cam, None, rvec=np.zeros((3, 1)), tvec=t0,
                                      useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        assert ok
        np.testing.assert_allclose(rot[i], cv2.Rodrigues(rvec)[0], atol=1e-6)
        np.testing.assert_allclose(trans[i], tvec.ravel(), rtol=1e-5)
    alone, _ = solve_pnp(obj, img[7:8], cam)
    np.testing.assert_allclose(alone[0], rot[7], atol=1e-8)


def test_roll_translation_scale_from_the_similarity_and_nan_when_lost() -> None:
    rest = projected()
    hp = HeadPose(rest, (36, 45), SIZE)
    a = np.radians(7.0)  # clockwise in the image (y down): towards the subject's left shoulder
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    c = rest.mean(axis=0)
    moved = (rest - c) @ rot.T * 1.5 + c + np.array([11.0, -4.0])
    roll, yaw, pitch, x, y, scale = hp(moved)
    assert roll == pytest.approx(7.0, abs=1e-6)
    assert (x, y) == pytest.approx((c[0] + 11.0, c[1] - 4.0), abs=1e-6)
    assert scale == pytest.approx(1.5 * np.linalg.norm(rest[36] - rest[45]), rel=1e-6)
    lost = moved.copy()
    lost[PNP_POINTS[0]] = np.nan
    assert np.isnan(hp(lost)).all()


def test_angles_are_against_the_line_of_sight_wherever_the_face_is() -> None:
    hp = HeadPose(projected(), (36, 45), SIZE)
    for x, y, z in ((3.0, 0.0, 12.0), (-2.0, 2.0, 9.0), (0.0, -2.5, 15.0)):
        facing = (-np.degrees(np.arctan2(x, z)), np.degrees(np.arctan2(y, z)))  # turned to face the camera
        roll, yaw, pitch = hp(projected(*facing, at=(x, y, z)))[:3]
        assert abs(yaw) < 1.0 and abs(pitch) < 1.0 and abs(roll) < 1.5, (x, y, z)  # up to the 2-D placement
        turned = hp(projected(facing[0] + 10.0, facing[1] - 5.0, at=(x, y, z)))
        assert turned[1] == pytest.approx(10.0, abs=1.2) and turned[2] == pytest.approx(-5.0, abs=1.2)


def test_track_writer_writes_head_columns_nan_on_lost_frames(tmp_path: Path) -> None:
    rest = projected()
    w = TrackWriter(tmp_path / "t.csv", 68, 3, head=HeadPose(rest, (36, 45), SIZE))
    for i, lost in enumerate((False, True, False)):
        pts = np.full((68, 2), np.nan) if lost else projected(yaw=5.0 * i)
        w(FrameFit(i, i / 25, pts, np.zeros(3), np.zeros(len(ACTIONS)), 0.0 if lost else 0.9, 0.1, lost, False, 1))
    w.close()
    t = read_trajectories(tmp_path / "t.csv")
    assert all(k in t.extra for k in HEAD_COLUMNS)
    assert np.isnan(t.extra["head_yaw"][1]) and t.extra["head_yaw"][2] == pytest.approx(10.0, abs=0.6)


def test_track_writer_keeps_the_trajectories_it_wrote(tmp_path: Path) -> None:
    """``keep=True``: after close, ``trajectories()`` is the file as ``read_trajectories`` reads it, number for
    number (the rounding of every column, the head pose of every batch, NaN on lost frames, the frame rate)."""
    from facemap_core.fit.track import HEAD_BATCH

    rng = np.random.default_rng(3)
    hp = HeadPose(projected(), (36, 45), SIZE)
    actions = ("jaw_open", "smile", "left_eye_blink")
    w = TrackWriter(tmp_path / "t.csv", 68, 3, head=hp, actions=actions, keep=True)
    n = HEAD_BATCH + 11
    for i in range(n):
        lost = i % 40 == 7
        pts = np.full((68, 2), np.nan) if lost else projected(yaw=rng.uniform(-15, 15), pitch=rng.uniform(-8, 8))
        values = np.full(3, np.nan) if lost else rng.uniform(-1, 1, 3)
        w(FrameFit(i + 4, (i + 4) / 30, pts, np.zeros(3), values, rng.uniform(), 0.1, lost, False, 1))
    with pytest.raises(RuntimeError):
        w.trajectories()  # not before the file is complete
    w.close()
    kept, read = w.trajectories(), read_trajectories(tmp_path / "t.csv")
    assert kept.actions == read.actions == actions and kept.fps == read.fps == pytest.approx(30.0)
    np.testing.assert_array_equal(kept.frames, read.frames)
    np.testing.assert_array_equal(kept.time_s, read.time_s)
    np.testing.assert_array_equal(kept.values, read.values)  # NaN where lost, equal elsewhere
    assert list(kept.extra) == list(read.extra) == ["quality", "lost", *HEAD_COLUMNS]
    for k in read.extra:
        np.testing.assert_array_equal(kept.extra[k], read.extra[k], err_msg=k)
    assert np.isnan(kept.values[7]).all() and np.isnan(kept.extra["head_yaw"][7]) and kept.extra["lost"][7] == 1
    plain = TrackWriter(tmp_path / "u.csv", 68, 3, head=hp)
    plain.close()
    with pytest.raises(RuntimeError):
        plain.trajectories()  # only a writer made with keep=True keeps its rows


def test_track_writer_batches_head_pose_over_many_frames(tmp_path: Path) -> None:
    """Rows wait for their batch of head poses (``HEAD_BATCH``), and are written in order with each frame's own
    pose, the same as one frame at a time; an aborted writer leaves no file."""
    from facemap_core.fit.track import HEAD_BATCH

    hp = HeadPose(projected(), (36, 45), SIZE)
    n = HEAD_BATCH + 37
    yaws = 12.0 * np.sin(np.arange(n) / 9.0)
    w = TrackWriter(tmp_path / "t.csv", 68, 3, head=hp)
    for i in range(n):
        lost = i % 50 == 3
        pts = np.full((68, 2), np.nan) if lost else projected(yaw=yaws[i])
        w(FrameFit(i, i / 25, pts, np.zeros(3), np.zeros(len(ACTIONS)), 0.9, 0.1, lost, False, 1))
    w.close()
    t = read_trajectories(tmp_path / "t.csv")
    assert len(t.frames) == n and list(t.frames) == list(range(n))
    lost = np.arange(n) % 50 == 3
    assert np.isnan(t.extra["head_yaw"][lost]).all()
    np.testing.assert_allclose(t.extra["head_yaw"][~lost], yaws[~lost], atol=0.6)
    one = np.array([hp(projected(yaw=y))[1] for y in yaws[:5]])
    np.testing.assert_allclose(t.extra["head_yaw"][:5][~lost[:5]], one[~lost[:5]], atol=1e-4)
    w = TrackWriter(tmp_path / "u.csv", 68, 3, head=hp)
    w(FrameFit(0, 0.0, projected(), np.zeros(3), np.zeros(len(ACTIONS)), 0.9, 0.1, False, False, 1))
    w.abort()
    assert not (tmp_path / "u.csv").exists()


def test_fitted_roll_tracks_the_synthetic_actors_true_roll(action_model_path: Path, synth_performance: Path,
                                                            tmp_path: Path) -> None:
    out = tmp_path / "fit.csv"
    assert cli_main(["fit", str(action_model_path), str(synth_performance / "video.mp4"), "-o", str(out)]) == 0
    fit = read_trajectories(out)
    truth = read_trajectories(synth_performance / "truth.csv")
    assert "head_roll" in truth.extra and np.ptp(truth.extra["head_roll"]) > 2.0
    r = _r(fit.extra["head_roll"], truth.extra["head_roll"])
    print(f"\nsynthetic head_roll r = {r:.3f}")
    assert r >= 0.9
    # the actor never turns out of the image plane: yaw and pitch stay near their rest
    assert np.nanmax(np.abs(fit.extra["head_yaw"])) < 3.0


def test_live_link_face_export_then_import_reproduces_the_head(tmp_path: Path) -> None:
    n = 50
    frames = np.arange(n)
    t = frames / 30.0
    vals = np.clip(np.stack([0.5 + 0.4 * np.sin(t + i) for i in range(len(ACTIONS))], axis=1), 0, 1)
    head = {"head_roll": 6 * np.sin(2 * t), "head_yaw": 25 * np.sin(t + 1), "head_pitch": -9 * np.cos(3 * t),
            "head_x": np.zeros(n), "head_y": np.zeros(n), "head_scale": np.ones(n)}
    traj = Trajectories(frames, t, vals, ACTIONS, 30.0, head)
    curves = write_take_livelinkface(tmp_path / "a.csv", traj)
    back = read_livelinkface_take(tmp_path / "a.csv")
    got = head_pose_columns(back)
    for k in ("head_roll", "head_yaw", "head_pitch"):
        np.testing.assert_allclose(got[k], head[k], atol=1e-4)
    for k, v in curves.weights.items():
        np.testing.assert_allclose(back.shapes[k], v, atol=1e-4)
    # the app's unit is degrees / 180
    assert np.abs(back.head["HeadYaw"]).max() == pytest.approx(np.abs(head["head_yaw"]).max() / 180, abs=1e-6)
    assert np.all(back.head["LeftEyeYaw"] == 0)
    # without head columns the angles are 0
    write_take_livelinkface(tmp_path / "b.csv", Trajectories(frames, t, vals, ACTIONS, 30.0))
    assert not any(np.any(v != 0) for v in read_livelinkface_take(tmp_path / "b.csv").head.values())


# --------------------------------------------------------------------------------------------- real footage

@pytest.mark.realdata
@pytest.mark.slow
@needs_real_data
def test_real_yaw_and_roll_against_the_reference_landmarks(person_c_second_half: tuple) -> None:
    """A first-half model of person_c_take1 tracks the second half from detection alone; its head_yaw
    follows the nose tip's offset from the face's centre line (jaw points 0-16) in the reference
    landmarks, over the face's width, and its head_roll their eye line's angle. The model (proposed labels,
    every 2nd frame) and its track are conftest's ``person_c_second_half``."""
    from facemap_core.model.build import read_any_landmarks

    frames, points = read_any_landmarks(PERSON_C_REFERENCE)
    cut = len(frames) // 2
    assert cut == PERSON_C_HALF
    model, track = person_c_second_half
    pose = track.to_trajectories(head=HeadPose.from_model(model, (400, 300))).extra
    ref = points[cut:cut + len(track)]
    jaw = ref[:, 16] - ref[:, 0]
    width = np.linalg.norm(jaw, axis=1)
    nose = np.einsum("fd,fd->f", ref[:, 30] - 0.5 * (ref[:, 0] + ref[:, 16]), jaw / width[:, None]) / width
    eyes = ref[:, 42:48].mean(axis=1) - ref[:, 36:42].mean(axis=1)
    eye_line = np.degrees(np.arctan2(eyes[:, 1], eyes[:, 0]))
    r_yaw, r_roll = _r(pose["head_yaw"], nose), _r(pose["head_roll"], eye_line)
    print(f"\nperson_c_take1 second half: head_yaw ~ nose offset r = {r_yaw:.3f}, head_roll ~ eye line r = "
          f"{r_roll:.3f}, {track.n_lost} of {len(track)} frames lost")
    assert np.isnan(pose["head_yaw"][track.lost]).all()
    assert r_yaw >= 0.8
    assert r_roll >= 0.7


def test_shipped_generic_face_is_the_derivation() -> None:
    """data/generic_face_3d.json is what targets.generic_face derives (scripts/make_generic_face.py writes it)."""
    from facemap_core.targets.generic_face import derive_generic_face

    np.testing.assert_allclose(generic_landmarks_3d(), derive_generic_face(), rtol=0, atol=1e-6)
