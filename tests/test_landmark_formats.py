"""Landmark formats: round trips, frame numbering, missing frames, and errors naming file and line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from facemap_core.annotate import autolandmarks
from facemap_core.cli import landmarks as cli_landmarks
from facemap_core.errors import FaceMapError
from facemap_core.io.landmark_csv import format_openface_csv, read_openface_csv
from facemap_core.io.landmark_formats import read_landmarks, write_landmarks
from facemap_core.io.landmark_pts import format_pts, parse_pts, read_pts, write_pts
from facemap_core.io.landmark_set import LandmarkSet, check_in_image

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
needs_data = pytest.mark.skipif(not (DATA / "person_c_take1.landmarks68.csv").exists(),
                                reason=f"real data folder {DATA} is absent")


def make_set(n_frames: int = 12, n_points: int = 68, missing: tuple[int, ...] = (3, 7), seed: int = 0) -> LandmarkSet:
    rng = np.random.default_rng(seed)
    base = rng.uniform(120, 280, size=(n_points, 2))
    pts = base[None] + rng.normal(0, 2.0, size=(n_frames, n_points, 2))
    pts = np.round(pts, 2)
    for f in missing:
        pts[f] = np.nan
    return LandmarkSet(np.arange(n_frames), pts)


def assert_same(a: LandmarkSet, b: LandmarkSet, tol: float = 1e-6) -> None:
    assert np.array_equal(a.frames, b.frames)
    assert np.array_equal(a.missing, b.missing)
    ok = a.present
    np.testing.assert_allclose(a.points[ok], b.points[ok], atol=tol)


def raises_at(path: Path | str, line: int | None, match: str = "") -> pytest.RaisesContext:
    """pytest.raises for a FaceMapError whose text names ``path`` (its file name) and ``:line``."""
    return pytest.raises(FaceMapError, match=(f"{Path(path).name}" + (f":{line}:" if line is not None else "")
                                              + ".*" + match))


# ------------------------------------------------------------------------------------------- round trips


def test_csv_round_trip_keeps_missing_frames(tmp_path: Path) -> None:
    ls = make_set()
    write_landmarks(tmp_path / "l.csv", ls)
    back = read_landmarks(tmp_path / "l.csv", n_points=68)
    assert_same(ls, back, 0.006)
    assert back.missing.tolist() == [f in (3, 7) for f in range(12)]
    assert back.lines[0] == 2 and back.source == str(tmp_path / "l.csv")


def test_json_round_trip_and_documented_layout(tmp_path: Path) -> None:
    ls = make_set()
    write_landmarks(tmp_path / "l.json", ls)
    d = json.loads((tmp_path / "l.json").read_text())
    assert d["format"] == "facemap-landmarks" and d["version"] == 1 and d["n_points"] == 68
    assert d["frames"][3] == {"frame": 3, "points": None}
    assert len(d["frames"][0]["points"]) == 68
    back = read_landmarks(tmp_path / "l.json")
    assert_same(ls, back, 1e-3)
    # one frame per line, and each frame knows its line
    lines = (tmp_path / "l.json").read_text().splitlines()
    assert '"frame": 4,' in lines[back.location(4)[1] - 1]


def test_pts_folder_round_trip_and_frame_numbers(tmp_path: Path) -> None:
    ls = make_set()
    write_landmarks(tmp_path / "pts", ls)
    files = sorted(p.name for p in (tmp_path / "pts").iterdir())
    assert files[0] == "frame_000000.pts" and "frame_000003.pts" not in files and len(files) == 10
    back = read_landmarks(tmp_path / "pts")
    assert back.frames.tolist() == [f for f in range(12) if f not in (3, 7)]
    full = back.reindex(12)
    assert_same(ls, full, 1e-3)
    assert full.location(5) == (str(tmp_path / "pts" / "frame_000005.pts"), 4)


def test_pts_names_any_trailing_digits_and_frame_base(tmp_path: Path) -> None:
    pts = make_set(1, 68, ()).points[0]
    write_pts(tmp_path / "img7.pts", pts)
    write_pts(tmp_path / "shot_0012.pts", pts + 1)
    ls = read_landmarks(tmp_path)
    assert ls.frames.tolist() == [7, 12]
    assert read_landmarks(tmp_path, frame_base=1).frames.tolist() == [6, 11]
    single = tmp_path / "one" / "face.pts"
    single.parent.mkdir()
    write_pts(single, pts)
    assert read_landmarks(single).frames.tolist() == [0]  # no digits in the name: frame 0
    np.testing.assert_allclose(read_pts(single), pts, atol=1e-3)


def test_single_pts_write_needs_one_frame(tmp_path: Path) -> None:
    with raises_at(tmp_path / "x.pts", None, "one frame"):
        write_landmarks(tmp_path / "x.pts", make_set())
    one = make_set(1, 68, ())
    write_landmarks(tmp_path / "x.pts", one)
    assert_same(one, read_landmarks(tmp_path / "x.pts"), 1e-3)


def test_openface_csv_extra_columns_failed_frames_one_based(tmp_path: Path) -> None:
    n = 68
    rng = np.random.default_rng(1)
    cols = ["frame", "face_id", "timestamp", "confidence", "success", "gaze_0_x", "gaze_0_y"]
    cols += [f"eye_lmk_x_{i}" for i in range(3)] + [f"eye_lmk_y_{i}" for i in range(3)]
    cols += [f"x_{i}" for i in range(n)] + [f"y_{i}" for i in range(n)]
    cols += [f"X_{i}" for i in range(n)] + ["p_scale", "p_rx", "AU01_r", "AU12_c"]
    truth = rng.uniform(100, 300, size=(6, n, 2)).round(3)
    lines = [", ".join(cols)]
    for k in range(6):
        ok = k not in (2, 4)
        vals = [str(k + 1), "0", f"{k * 0.04:.3f}", "0.98" if ok else "0.02", "1" if ok else "0", "0.1", "-0.2"]
        vals += ["5"] * 6
        xy = truth[k] if ok else np.zeros((n, 2))
        vals += [f"{v:.3f}" for v in xy[:, 0]] + [f"{v:.3f}" for v in xy[:, 1]]
        vals += ["1.5"] * n + ["1.01", "0.02", "0.3", "1"]
        lines.append(", ".join(vals))
    # a second tracked face, ignored (the lowest face_id is kept)
    lines.append(", ".join(["1", "1"] + lines[1].split(", ")[2:]))
    p = tmp_path / "webcam.csv"
    p.write_text("\n".join(lines) + "\n")
    ls = read_landmarks(p, n_points=68)
    assert ls.frames.tolist() == [0, 1, 2, 3, 4, 5]  # OpenFace's frame 1 is frame 0
    assert ls.missing.tolist() == [False, False, True, False, True, False]
    np.testing.assert_allclose(ls.points[0], truth[0])
    np.testing.assert_allclose(ls.points[5], truth[5])
    assert ls.location(3) == (str(p), 5)
    # confidence threshold
    assert read_openface_csv(p, min_confidence=0.99).missing.all()
    # and our own OpenFace-style writer reads back
    ref = make_set()
    (tmp_path / "of.csv").write_text(format_openface_csv(ref))
    assert_same(ref, read_landmarks(tmp_path / "of.csv"), 1e-3)


def test_content_sniffing_for_other_extensions(tmp_path: Path) -> None:
    ls = make_set()
    write_landmarks(tmp_path / "a.json", ls)
    (tmp_path / "a.txt").write_text((tmp_path / "a.json").read_text())
    assert_same(ls, read_landmarks(tmp_path / "a.txt"), 1e-3)
    write_landmarks(tmp_path / "b.csv", ls)
    (tmp_path / "b.dat").write_text((tmp_path / "b.csv").read_text())
    assert_same(ls, read_landmarks(tmp_path / "b.dat"), 0.006)
    (tmp_path / "c.landmarks").write_text(format_pts(ls.points[0]))
    assert read_landmarks(tmp_path / "c.landmarks").n_frames == 1


# ------------------------------------------------------------------------------------------- frames


def test_reindex_makes_gaps_explicit_missing_frames(tmp_path: Path) -> None:
    pts = make_set(3, 5, ()).points
    ls = LandmarkSet(np.array([2, 5, 6]), pts, source="x.csv", lines=np.array([2, 3, 4]))
    full = ls.reindex(8)
    assert full.frames.tolist() == list(range(8))
    assert full.missing.tolist() == [True, True, False, True, True, False, False, True]
    np.testing.assert_array_equal(full.points[5], pts[1])
    assert full.location(6) == ("x.csv", 4) and full.location(0) == ("x.csv", None)
    assert ls.reindex().n_frames == 7
    with pytest.raises(FaceMapError, match=r"x\.csv:4: .*frame 6.*only 6 frames"):
        ls.reindex(6)
    assert full.present_only().frames.tolist() == [2, 5, 6]
    assert full.index_of(5) == 5 and ls.index_of(5) == 1 and ls.index_of(3) is None


def test_landmarkset_rejects_partial_nan_and_bad_frames() -> None:
    pts = np.zeros((2, 4, 2))
    pts[1, 2] = np.nan
    with pytest.raises(ValueError, match="some points"):
        LandmarkSet(np.array([0, 1]), pts)
    with pytest.raises(ValueError, match="increasing"):
        LandmarkSet(np.array([1, 1]), np.zeros((2, 4, 2)))


# ------------------------------------------------------------------------------------------- errors: .pts


GOOD_PTS = "version: 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n}\n"


@pytest.mark.parametrize(("text", "line", "what"), [
    ("version 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n}\n", 1, "bad header"),
    ("version: 1\nnpoints: 3\n{\n1 2\n3 4\n5 6\n}\n", 2, "bad header"),
    ("version: 1\nn_points: three\n{\n1 2\n3 4\n5 6\n}\n", 2, "whole number"),
    ("version: 1\nn_points: 3\n1 2\n3 4\n5 6\n}\n", 3, r"expected '\{'"),
    ("version: 1\nn_points: 3\n{\n1 2\n3 4\n}\n", 6, "wrong point count.*3 points but there are 2"),
    ("version: 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n7 8\n}\n", 7, "wrong point count"),
    ("version: 1\nn_points: 3\n{\n1 2\n3 x4\n5 6\n}\n", 5, "not a number"),
    ("version: 1\nn_points: 3\n{\n1 2\n3 4 5\n5 6\n}\n", 5, "should be 'x y'"),
    ("version: 1\nn_points: 3\n{\n1 2\nnan 4\n5 6\n}\n", 5, "missing points"),
    ("version: 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n", 6, "no closing"),
    ("version: 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n}\nextra\n", 8, "after the closing"),
])
def test_malformed_pts_names_file_and_line(tmp_path: Path, text: str, line: int, what: str) -> None:
    p = tmp_path / "frame_000004.pts"
    p.write_text(text)
    with raises_at(p, line, what):
        read_landmarks(p)
    # inside a folder the error still names the bad file
    with raises_at(p, line, what):
        read_landmarks(tmp_path)


def test_good_pts_parses() -> None:
    np.testing.assert_array_equal(parse_pts(GOOD_PTS), [[1, 2], [3, 4], [5, 6]])


def test_pts_folder_errors_name_the_file(tmp_path: Path) -> None:
    (tmp_path / "a_1.pts").write_text(GOOD_PTS)
    (tmp_path / "b_01.pts").write_text(GOOD_PTS)
    with pytest.raises(FaceMapError, match=r"b_01\.pts: two \.pts files for frame 1"):
        read_landmarks(tmp_path)
    (tmp_path / "b_01.pts").unlink()
    (tmp_path / "neutral.pts").write_text(GOOD_PTS)
    with pytest.raises(FaceMapError, match=r"neutral\.pts: cannot tell this \.pts file's frame number"):
        read_landmarks(tmp_path)
    (tmp_path / "neutral.pts").unlink()
    (tmp_path / "a_2.pts").write_text(GOOD_PTS.replace("n_points: 3", "n_points: 2").replace("5 6\n", ""))
    with pytest.raises(FaceMapError, match=r"a_2\.pts:2: wrong point count"):
        read_landmarks(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FaceMapError, match=r"empty: this folder has no \.pts files"):
        read_landmarks(empty)


# ------------------------------------------------------------------------------------------- errors: CSV


def _csv(tmp_path: Path, n_frames: int = 5) -> tuple[Path, list[str]]:
    ls = make_set(n_frames, 4, ())
    p = tmp_path / "marks.csv"
    write_landmarks(p, ls)
    return p, p.read_text().splitlines()


def test_csv_missing_columns_names_line_1(tmp_path: Path) -> None:
    p, lines = _csv(tmp_path)
    header = lines[0].split(",")
    header.remove("y_2")
    lines[0] = ",".join(header)
    lines[1:] = [",".join(r.split(",")[:-1]) for r in lines[1:]]
    p.write_text("\n".join(lines) + "\n")
    with raises_at(p, 1, "missing column.*y_2"):
        read_landmarks(p)
    p.write_text("x_0,y_0\n1,2\n")
    with raises_at(p, 1, "frame"):
        read_landmarks(p)


def test_csv_short_row_and_bad_values_name_their_line(tmp_path: Path) -> None:
    p, lines = _csv(tmp_path)
    good = list(lines)
    lines[3] = ",".join(lines[3].split(",")[:-2])
    p.write_text("\n".join(lines) + "\n")
    with raises_at(p, 4, "fields but the header has 9"):
        read_landmarks(p)
    lines = list(good)
    fields = lines[4].split(",")
    fields[3] = "abc"
    lines[4] = ",".join(fields)
    p.write_text("\n".join(lines) + "\n")
    with raises_at(p, 5, "x_2 is not a number"):
        read_landmarks(p)
    lines = list(good)
    fields = lines[2].split(",")
    fields[5] = ""
    lines[2] = ",".join(fields)
    p.write_text("\n".join(lines) + "\n")
    with raises_at(p, 3, "NaN or empty coordinates for point"):
        read_landmarks(p)


def test_missing_frames_rejected_where_not_allowed(tmp_path: Path) -> None:
    p, lines = _csv(tmp_path)
    lines[4] = "3" + "," * 8
    p.write_text("\n".join(lines) + "\n")
    ls = read_landmarks(p)
    assert ls.missing.tolist() == [False, False, False, True, False]
    with raises_at(p, 5, "no landmarks.*not allowed"):
        read_landmarks(p, allow_missing=False)


def test_wrong_point_count_is_reported(tmp_path: Path) -> None:
    p, _ = _csv(tmp_path)
    with raises_at(p, None, "expected 68 landmarks per frame, the file has 4"):
        read_landmarks(p, n_points=68)


def test_json_errors_name_the_frame_line(tmp_path: Path) -> None:
    ls = make_set(4, 3, ())
    p = tmp_path / "l.json"
    write_landmarks(p, ls)
    lines = p.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if '"frame": 2,' in ln)
    lines[k] = '  {"frame": 2, "points": [[1, 2], [3, 4]]},'
    p.write_text("\n".join(lines) + "\n")
    with raises_at(p, k + 1, "frame 2: wrong point count"):
        read_landmarks(p)
    lines[k] = '  {"frame": 2, "points": [[1, 2], [3, 4], [NaN, 1]]},'
    p.write_text("\n".join(lines) + "\n")
    with raises_at(p, k + 1, "NaN"):
        read_landmarks(p)
    lines[k] = '  {"frame": 2, "points": [[1, 2], [3, 4], [5, 1]],'
    p.write_text("\n".join(lines) + "\n")
    with raises_at(p, None, "invalid JSON"):
        read_landmarks(p)
    p.write_text('{"format": "something-else"}')
    with raises_at(p, 1, "not a landmarks JSON"):
        read_landmarks(p)


def test_no_such_file(tmp_path: Path) -> None:
    with raises_at(tmp_path / "nope.csv", None, "no such"):
        read_landmarks(tmp_path / "nope.csv")


# ------------------------------------------------------------------------------------------- in image


def test_check_in_image_rule_and_messages(tmp_path: Path) -> None:
    ls = make_set(6, 68, (2,))
    p = tmp_path / "l.csv"
    write_landmarks(p, ls)
    back = read_landmarks(p)
    check_in_image(back, 400, 300)  # all inside
    # a face partly out of frame: points up to 25% of the width beyond the edge are fine
    shifted = back.points.copy()
    shifted[..., 0] += 400 - np.nanmax(shifted[..., 0]) + 60
    check_in_image(LandmarkSet(back.frames, shifted, str(p), back.lines), 400, 300)
    # one point far outside: names the frame, the file and its line
    bad = back.points.copy()
    bad[4, 10] = (900.0, 100.0)
    write_landmarks(p, LandmarkSet(back.frames, bad))
    with raises_at(p, 6, "outside the image in frame 4: point 10 at \\(900.0, 100.0\\)"):
        check_in_image(read_landmarks(p), 400, 300)
    # every point just outside (e.g. wrong video): fewer than half inside
    off = back.points.copy()
    off[3, :, 1] = -20.0
    with pytest.raises(FaceMapError, match="frame 3: only 0 of 68 points are inside"):
        check_in_image(LandmarkSet(back.frames, off), 400, 300)
    # arrays work too, and missing frames are skipped
    check_in_image(back.points, 400, 300)
    with pytest.raises(FaceMapError, match="margin|allowed"):
        check_in_image(bad, 400, 300, margin=0.0, source="arr")


@needs_data
def test_real_reference_landmarks_read_and_fit_the_video() -> None:
    ls = read_landmarks(DATA / "person_c_take1.landmarks68.csv", n_points=68, allow_missing=False)
    assert ls.n_frames == 765 and ls.frames[0] == 0 and ls.frames[-1] == 764
    check_in_image(ls, 400, 300)


# ------------------------------------------------------------------------------------------- automatic landmarks


def test_missing_extra_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "dlib", None)  # makes `import dlib` fail
    with pytest.raises(FaceMapError) as e:
        autolandmarks.detect_landmarks_video("whatever.mp4")
    msg = str(e.value)
    assert ".venv/bin/pip install '.[landmarks]'" in msg and "research use only" in msg
    assert not autolandmarks.extra_available()


def test_missing_model_package_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "face_recognition_models", None)
    with pytest.raises(FaceMapError, match=r"face-recognition-models is not installed.*pip install '\.\[landmarks\]'"):
        autolandmarks.predictor_model_path()


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="facemap")
    sub = ap.add_subparsers(dest="command", required=True)
    cli_landmarks.register(sub)
    return ap


def test_cli_landmarks_without_extra(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "dlib", None)
    args = _parser().parse_args(["landmarks", "v.mp4", "-o", str(tmp_path / "L.csv")])
    with pytest.raises(FaceMapError, match=r"pip install '\.\[landmarks\]'"):
        args.func(args)
    assert not (tmp_path / "L.csv").exists()


def test_cli_help_texts(capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in ("landmarks", "label"):
        with pytest.raises(SystemExit) as e:
            _parser().parse_args([cmd, "--help"])
        assert e.value.code == 0
    out = capsys.readouterr().out
    assert "research use only" in out and "--neutral FRAME" in out and "--sheets DIR" in out


@pytest.mark.realdata
@needs_data
def test_dlib_extra_matches_reference_and_marks_faceless_frames(tmp_path: Path) -> None:
    pytest.importorskip("dlib")
    if not autolandmarks.extra_available():
        pytest.skip("face-recognition-models (the 'landmarks' extra) is not installed")
    from facemap_core.io.video import VideoReader, VideoWriter

    # 12 real frames, then 3 black ones
    src = VideoReader(DATA / "person_c_take1.mp4")
    video = tmp_path / "clip.mp4"
    with VideoWriter(video, 25, src.size) as w:
        for i, frame in enumerate(src):
            if i == 12:
                break
            w.write(frame)
        for _ in range(3):
            w.write(np.zeros((src.height, src.width, 3), np.uint8))
    src.close()
    ls = autolandmarks.detect_landmarks_video(video, progress=False)
    assert ls.n_frames == 15 and ls.missing.tolist() == [False] * 12 + [True] * 3
    ref = read_landmarks(DATA / "person_c_take1.landmarks68.csv")
    err = np.abs(ls.points[:12] - ref.points[:12])
    assert np.median(err) <= 1.0  # re-encoding the clip changes pixels slightly
    # the CLI writes missing frames as empty rows
    args = _parser().parse_args(["landmarks", str(video), "-o", str(tmp_path / "L.csv")])
    assert args.func(args) == 0
    back = read_landmarks(tmp_path / "L.csv")
    assert back.missing.sum() == 3
    # and on the original file the detector reproduces the reference exactly
    exact = autolandmarks.detect_landmarks_video(DATA / "person_c_take1.mp4", progress=False, max_frames=10)
    np.testing.assert_allclose(exact.points, ref.points[:10], atol=1.0)
