"""Semi-automatic annotation (``facemap annotate``) on a synthetic take: fast, no real data needed."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core.annotate.annotation import Annotation, annotate_video
from facemap_core.annotate.keyframes import (
    AUGMENT_PER_KEYFRAME,
    FrameStore,
    augment_shapes,
    field_doubled,
    read_keyframes,
)
from facemap_core.annotate.propagate import KEYFRAME, LOST, TRACKED
from facemap_core.annotate.review import REVIEW_HEADER, THUMB, format_annotation_csv, landmark_error, write_annotation
from facemap_core.cli.main import main
from facemap_core.errors import FaceMapError
from facemap_core.io.landmark_formats import read_landmarks, write_landmarks
from facemap_core.io.landmark_set import LandmarkSet
from facemap_core.io.video import VideoReader, VideoWriter
from facemap_core.model.schemes import load_scheme
from facemap_core.synth import make_take, write_take

IDENTITY = 12
N_FRAMES = 90
#: Keyframes near the peaks and rests of the squeezed training schedule (every ~15 frames).
KEYFRAMES = np.array([7, 22, 37, 52, 67, 82])


@pytest.fixture(scope="module")
def take_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    """A 90-frame training take of identity 12 (facemap77, 256x256) and its true landmarks."""
    take = make_take(IDENTITY, "training", n_frames=N_FRAMES)
    out = tmp_path_factory.mktemp("annotate_take")
    write_take(take, out)
    return out, take.landmarks


@pytest.fixture(scope="module")
def keyframes_csv(take_dir: tuple[Path, np.ndarray]) -> Path:
    d, truth = take_dir
    path = d / "keyframes.csv"
    write_landmarks(path, LandmarkSet(KEYFRAMES, truth[KEYFRAMES]))
    return path


@pytest.fixture(scope="module")
def annotation(take_dir: tuple[Path, np.ndarray], keyframes_csv: Path) -> Annotation:
    d, _ = take_dir
    return annotate_video(d / "video.mp4", keyframes_csv, rounds=2)


def _errors(points: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return landmark_error(points, truth, load_scheme("facemap77"))


def test_propagated_landmarks_are_accurate(annotation: Annotation, take_dir: tuple[Path, np.ndarray]):
    _, truth = take_dir
    assert annotation.points.shape == (N_FRAMES, 77, 2)
    assert annotation.scheme.name == "facemap77"
    assert annotation.n_lost == 0
    err = _errors(annotation.points, truth)
    assert np.median(err) <= 0.01, np.median(err)
    assert np.max(err) <= 0.03, np.max(err)
    assert [s.round for s in annotation.rounds] == [1, 2]
    assert annotation.rounds[0].augmented == AUGMENT_PER_KEYFRAME * len(KEYFRAMES)
    assert annotation.rounds[1].model_frames > len(KEYFRAMES)  # round 2 learnt from the propagated frames


def test_keyframes_are_kept_exactly(annotation: Annotation, keyframes_csv: Path):
    given = read_landmarks(keyframes_csv)
    np.testing.assert_array_equal(annotation.points[given.frames], given.points)
    assert (annotation.status[given.frames] == KEYFRAME).all()
    assert (annotation.quality[given.frames] == 1.0).all()
    # the CSV keeps them to the last digit too
    text = format_annotation_csv(annotation)
    rows = {int(r.split(",", 1)[0]): r for r in text.splitlines()[1:]}
    for f, p in zip(given.frames, given.points):
        vals = np.array([float(v) for v in rows[int(f)].split(",")[1:]])
        np.testing.assert_array_equal(vals, np.concatenate([p[:, 0], p[:, 1]]))


def test_review_order_worst_first(annotation: Annotation):
    order = annotation.review_order()
    assert len(order) == N_FRAMES - len(KEYFRAMES)
    assert not set(order.tolist()) & set(KEYFRAMES.tolist())
    q = annotation.quality[order]
    assert np.all(np.diff(q) >= -1e-12)  # increasing quality = worst first


def test_review_order_puts_lost_first():
    n = 6
    status = np.array([TRACKED, LOST, KEYFRAME, TRACKED, LOST, TRACKED], dtype=np.int8)
    residual = np.array([0.02, 0.3, 0.0, 0.05, np.inf, 0.01])
    pts = np.zeros((n, 68, 2))
    ann = Annotation(np.arange(n), pts, pts, residual, status, np.zeros(n, np.int64), np.array([2]),
                     load_scheme("ibug68"), np.arange(n) / 25.0, 25.0, (64, 64))
    order = ann.review_order().tolist()
    assert order[:2] == [4, 1]  # lost frames first (no fit at all, then the worst residual)
    assert order[2:] == [3, 0, 5]
    assert 2 not in order


def test_one_keyframe_is_enough_to_start(take_dir: tuple[Path, np.ndarray]):
    d, truth = take_dir
    ann = annotate_video(d / "video.mp4", LandmarkSet(np.array([45]), truth[[45]]), rounds=1, augment=0)
    assert ann.rounds[0].augmented == AUGMENT_PER_KEYFRAME  # a lone keyframe is always augmented
    near = np.arange(42, 49)
    assert (ann.status[near] != LOST).all()
    assert np.median(_errors(ann.points[near], truth[near])) <= 0.02


def test_augment_shapes(take_dir: tuple[Path, np.ndarray]):
    _, truth = take_dir
    sch = load_scheme("facemap77")
    shapes = augment_shapes(truth[0], sch, 400, np.random.default_rng(0))
    assert shapes.shape == (400, 77, 2)
    # zero-mean random amounts of each move: the average shape is the keyframe's
    iod = float(np.linalg.norm(truth[0, 45] - truth[0, 36]))
    assert np.abs(shapes.mean(axis=0) - truth[0]).max() < 0.03 * iod
    moved = np.abs(shapes - truth[0]).max(axis=0).max(axis=1)
    assert moved[8] > moved[39]  # the chin moves more than an inner eye corner
    assert np.all(moved[68:] == 0)  # facemap77's forehead points are stored, not derived: left alone
    again = augment_shapes(truth[0], sch, 400, np.random.default_rng(0))
    np.testing.assert_array_equal(shapes, again)
    # ibug68: derived forehead points follow the deformed brows and eyes
    ib = load_scheme("ibug68")
    ext = augment_shapes(truth[0, :68], ib, 3, np.random.default_rng(1))
    assert ext.shape == (3, 77, 2)
    np.testing.assert_allclose(ext, ib.extend(ext[:, :68]))


def test_frame_store_spills_to_disk(take_dir: tuple[Path, np.ndarray]):
    d, _ = take_dir
    mem = FrameStore(d / "video.mp4")
    disk = FrameStore(d / "video.mp4", memory_budget=256 * 256 * 10)
    try:
        assert len(mem) == len(disk) == N_FRAMES
        assert isinstance(disk._frames, np.memmap)
        for i in (0, 9, 10, 89):
            np.testing.assert_array_equal(mem[i], disk[i])
        assert len(disk.timestamps) == N_FRAMES
    finally:
        mem.close()
        disk.close()


def test_frames_without_a_face_are_written_missing(take_dir: tuple[Path, np.ndarray], tmp_path: Path):
    """Blank frames: no face is found, they are lost (missing in the output), and tracking resumes after."""
    d, truth = take_dir
    blank = set(range(40, 48))
    video = tmp_path / "gap.mp4"
    with VideoWriter(video, 25.0, (256, 256)) as vw:
        for i, frame in enumerate(VideoReader(d / "video.mp4")):
            vw.write(np.full_like(frame, 128) if i in blank else frame)
    kf = np.array([7, 22, 37, 67, 82])
    ann = annotate_video(video, LandmarkSet(kf, truth[kf]), rounds=1)
    lost = set(np.nonzero(ann.status == LOST)[0].tolist())
    assert blank <= lost, sorted(lost)
    assert len(lost - blank) <= 2, sorted(lost)
    assert np.isnan(ann.points[sorted(blank)]).all()
    ok = ann.status == TRACKED
    assert np.median(_errors(ann.points[ok], truth[ok])) <= 0.01
    text = format_annotation_csv(ann).splitlines()
    assert text[41] == "40" + "," * (2 * 77)  # header is line 0: frame 40 is an empty row
    assert blank <= set(ann.flagged().tolist())
    write_annotation(tmp_path / "omit.csv", ann, omit_lost=True)
    kept = read_landmarks(tmp_path / "omit.csv", allow_missing=False)
    assert not set(kept.frames.tolist()) & lost and len(kept) == N_FRAMES - len(lost)
    assert ann.review_order()[:len(blank)].tolist() == sorted(lost)[:len(blank)] or blank <= set(
        ann.review_order()[:len(lost)].tolist())


def test_face_partly_out_of_frame(take_dir: tuple[Path, np.ndarray], tmp_path: Path):
    """A face sliding half out of the frame and back: tracked where enough is visible, else lost; never a
    wrong fit kept, and the frames' textures (beyond the border) are not learnt in round 2."""
    d, truth = take_dir
    shifted = truth.copy()
    video = tmp_path / "out.mp4"
    span = range(30, 60)
    with VideoWriter(video, 25.0, (256, 256)) as vw:
        for i, frame in enumerate(VideoReader(d / "video.mp4")):
            dx = 0.0
            if i in span:  # up to the face centre on the left border
                dx = -np.sin(np.pi * (i - 30) / 30) * float(truth[i, :, 0].mean())
            vw.write(cv2.warpAffine(frame, np.float32([[1, 0, dx], [0, 1, 0]]), (256, 256),
                                    borderMode=cv2.BORDER_REPLICATE))
            shifted[i, :, 0] += dx
    ann = annotate_video(video, LandmarkSet(KEYFRAMES, shifted[KEYFRAMES]), rounds=2)
    err = _errors(ann.guess, shifted)
    tracked = ann.status == TRACKED
    assert np.max(err[tracked]) <= 0.05, np.max(err[tracked])
    assert (ann.status[[44, 45]] == LOST).all()  # half the face out: lost
    assert tracked[list(range(60, 90))].sum() >= 28  # back in the frame: tracked again
    assert np.median(err[tracked]) <= 0.01


def test_field_doubled():
    frame = np.zeros((8, 4), np.uint8)
    frame[0::2] = 200  # first field bright, second dark: combing
    out = field_doubled(frame)
    assert out.shape == frame.shape
    assert (out == 200).all()


def test_cli_annotate(take_dir: tuple[Path, np.ndarray], keyframes_csv: Path, tmp_path: Path,
                      capsys: pytest.CaptureFixture):
    d, truth = take_dir
    out, rep = tmp_path / "L.csv", tmp_path / "review"
    rc = main(["--quiet", "annotate", str(d / "video.mp4"), "--keyframes", str(keyframes_csv), "-o", str(out),
               "--rounds", "1", "--report", str(rep), "--sheet-frames", "12"])
    printed = capsys.readouterr().out
    assert rc == 0
    assert "round 1:" in printed and "frames worth checking, worst first:" in printed
    ls = read_landmarks(out)
    assert ls.n_frames == N_FRAMES and ls.n_points == 77
    given = read_landmarks(keyframes_csv)
    np.testing.assert_array_equal(ls.points[given.frames], given.points)
    assert np.median(_errors(ls.points, truth)) <= 0.01
    review = (rep / "review.csv").read_text().splitlines()
    assert review[0].split(",") == REVIEW_HEADER
    assert len(review) == 1 + N_FRAMES - len(KEYFRAMES)
    quality = [float(r.split(",")[4]) for r in review[1:]]
    assert quality == sorted(quality)
    sheet = cv2.imread(str(rep / "review.png"))
    assert sheet is not None and sheet.shape[1] == 6 * (THUMB + 4) and sheet.shape[0] > 2 * THUMB
    assert cv2.imread(str(rep / "quality.png")) is not None
    summary = json.loads((rep / "annotate.json").read_text())
    assert summary["keyframes"] == KEYFRAMES.tolist() and summary["frames"] == N_FRAMES
    assert summary["rounds"][0]["round"] == 1


def test_output_formats_keep_keyframes(annotation: Annotation, tmp_path: Path):
    write_annotation(tmp_path / "L.json", annotation)
    js = read_landmarks(tmp_path / "L.json")
    np.testing.assert_allclose(js.points[KEYFRAMES], annotation.points[KEYFRAMES], atol=1e-6)
    write_annotation(tmp_path / "pts", annotation)
    assert len(list((tmp_path / "pts").glob("*.pts"))) == N_FRAMES


@pytest.mark.parametrize("case", ["beyond", "outside", "rounds", "format", "missing", "points"])
def test_cli_bad_input(case: str, take_dir: tuple[Path, np.ndarray], tmp_path: Path,
                       capsys: pytest.CaptureFixture):
    d, truth = take_dir
    k = tmp_path / "K.csv"
    args = ["annotate", str(d / "video.mp4"), "--keyframes", str(k), "-o", str(tmp_path / "L.csv")]
    expect = [str(k)]
    if case == "beyond":
        write_landmarks(k, LandmarkSet(np.array([10, 200]), truth[[10, 10]]))
        expect += [":3:", "keyframe 200", "last frame (89)"]
    elif case == "outside":
        pts = truth[[10, 20]].copy()
        pts[1] += 900.0
        write_landmarks(k, LandmarkSet(np.array([10, 20]), pts))
        expect += [":3:", "outside the image", "frame 20"]
    elif case == "rounds":
        write_landmarks(k, LandmarkSet(np.array([10]), truth[[10]]))
        args += ["--rounds", "0"]
        expect = ["--rounds must be at least 1"]
    elif case == "format":
        write_landmarks(k, LandmarkSet(np.array([10]), truth[[10]]))
        args[-1] = str(tmp_path / "L.txt")
        expect = ["L.txt", "unknown landmarks format"]
    elif case == "missing":
        expect += ["no such keyframes file"]
    elif case == "points":
        write_landmarks(k, LandmarkSet(np.array([10]), truth[[10], :60]))
        expect += ["60 landmarks"]
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("facemap: error: "), err
    for e in expect:
        assert e in lines[0], (e, lines[0])
    assert not (tmp_path / "L.csv").exists()


def test_read_keyframes_rejects_empty(tmp_path: Path):
    k = tmp_path / "K.csv"
    k.write_text("frame,x_0,y_0\n")
    with pytest.raises(FaceMapError):
        read_keyframes(k, None, (256, 256), 10)
