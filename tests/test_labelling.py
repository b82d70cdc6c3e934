"""Action labelling: geometric measures, proposed segments, contact sheets, labels-file errors, ``facemap label``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.annotate.labelling import hysteresis_segments, propose_labels
from facemap_core.annotate.measures import MEASURES, geometric_measures, pick_neutral_frame, similarity_align
from facemap_core.annotate.sheets import contact_sheet_png, write_contact_sheets
from facemap_core.cli import landmarks as cli_landmarks
from facemap_core.errors import FaceMapError
from facemap_core.io.labels import read_labels, validate_labels, write_labels
from facemap_core.io.landmark_formats import read_landmarks, write_landmarks
from facemap_core.io.landmark_set import LandmarkSet
from facemap_core.model.schemes import load_scheme

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
needs_data = pytest.mark.skipif(not (DATA / "person_c_take1.landmarks68.csv").exists(),
                                reason=f"real data folder {DATA} is absent")

IOD_UNITS = 1.14  # inter-ocular distance (36 to 45) of base_face, in its own units
UP = np.array([0.0, -1.0])  # face "up" in base_face's units (image y grows downwards)


def base_face() -> np.ndarray:
    """A plausible iBUG 68-point neutral face in face units (x to the image right, y down)."""
    p = np.zeros((68, 2))
    t = np.linspace(np.pi, 0, 17)
    p[0:17] = np.stack([0.95 * np.cos(t), -0.3 + 1.1 * np.sin(t)], axis=1)
    p[17:22] = np.stack([np.linspace(-0.78, -0.15, 5), -0.62 - 0.08 * np.sin(np.linspace(0.3, 2.8, 5))], axis=1)
    ang = np.radians([180, 120, 60, 0, -60, -120])
    p[36:42] = np.stack([-0.42 + 0.15 * np.cos(ang), -0.3 - 0.06 * np.sin(ang)], axis=1)
    mirror = {22: 21, 23: 20, 24: 19, 25: 18, 26: 17, 42: 39, 43: 38, 44: 37, 45: 36, 46: 41, 47: 40}
    for a, b in mirror.items():
        p[a] = (-p[b, 0], p[b, 1])
    p[27:31] = np.stack([np.zeros(4), np.linspace(-0.35, 0.1, 4)], axis=1)
    p[31:36] = np.stack([np.linspace(-0.17, 0.17, 5), [0.2, 0.23, 0.25, 0.23, 0.2]], axis=1)
    ang = np.linspace(np.pi, -np.pi, 13)[:-1]
    p[48:60] = np.stack([0.33 * np.cos(ang), 0.5 - 0.1 * np.sin(ang)], axis=1)
    ang = np.radians([180, 120, 90, 60, 0, -60, -90, -120])
    p[60:68] = np.stack([0.25 * np.cos(ang), 0.5 - 0.03 * np.sin(ang)], axis=1)
    return p


#: (action, first frame, last frame, {points: displacement in IODs as (across, up)})
EVENTS: list[tuple[str, int, int, dict[tuple[int, ...], tuple[float, float]]]] = [
    ("left_brow_raise", 10, 30, {(22, 23, 24, 25, 26): (0.0, 0.1)}),
    ("right_brow_raise", 50, 70, {(17, 18, 19, 20, 21): (0.0, 0.1)}),
    ("surprised_forehead", 90, 110, {tuple(range(17, 27)): (0.0, 0.1)}),
    ("smile", 130, 150, {(48,): (-0.08, 0.04), (54,): (0.08, 0.04), (49, 59, 60): (-0.04, 0.02),
                         (53, 55, 64): (0.04, 0.02)}),
    ("left_brow_lower", 170, 190, {(22, 23, 24, 25, 26): (0.0, -0.08)}),
    ("sad_forehead", 210, 230, {(20, 23): (0.0, 0.06), (21, 22): (0.0, 0.1)}),
    ("frown", 250, 270, {(48, 54): (0.0, -0.07), (49, 53, 59, 55, 60, 64): (0.0, -0.03)}),
    ("nose_wrinkle", 290, 310, {(49, 50, 51, 52, 53, 61, 62, 63): (0.0, 0.08), (31, 32, 33, 34, 35): (0.0, 0.03)}),
    ("annoyed_forehead", 330, 350, {(20, 21): (0.06, -0.02), (22, 23): (-0.06, -0.02)}),
]
N_FRAMES = 380


def synthetic_take(seed: int = 0, events: list = EVENTS, n_frames: int = N_FRAMES, jitter_px: float = 0.4,
                   pose: bool = True) -> np.ndarray:
    """(F, 68, 2) pixel landmarks: a neutral face with the EVENTS' points moved during their frames,
    under slow rigid head motion (rotation, scale, translation) and landmark jitter."""
    rng = np.random.default_rng(seed)
    face = base_face()
    out = np.empty((n_frames, 68, 2))
    for f in range(n_frames):
        p = face.copy()
        for _, a, b, moves in events:
            if a <= f <= b:
                for idx, (across, up) in moves.items():
                    p[list(idx)] += IOD_UNITS * (across * np.array([1.0, 0.0]) + up * UP)
        if pose:
            ang = 0.12 * np.sin(f / 37.0)
            s = 60.0 * (1 + 0.08 * np.sin(f / 53.0))
            t = np.array([200 + 25 * np.sin(f / 41.0), 150 + 15 * np.cos(f / 29.0)])
        else:
            ang, s, t = 0.0, 60.0, np.array([200.0, 150.0])
        r = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        out[f] = s * p @ r.T + t + rng.normal(0, jitter_px, size=(68, 2))
    return out


def overlaps(ranges: list[tuple[int, int]], a: int, b: int, slack: int = 3) -> bool:
    """One proposed range covers [a, b] to within ``slack`` frames at each end."""
    return any(abs(x - a) <= slack and abs(y - b) <= slack for x, y in ranges)


# ------------------------------------------------------------------------------------------- measures


def test_measures_zero_at_neutral_and_signs() -> None:
    pts = synthetic_take()
    m = geometric_measures(pts, "ibug68", 0)
    assert set(m) == set(MEASURES)
    for k, v in m.items():
        assert v.shape == (N_FRAMES,) and abs(v[0]) < 1e-9, k
    # brow_height: positive = raised, about 0.1 IOD when both brows go up by 0.1 IOD
    assert np.median(m["brow_height"][90:111]) == pytest.approx(0.1, abs=0.015)
    assert np.median(m["left_brow_height"][10:31]) == pytest.approx(0.1, abs=0.015)
    assert abs(np.median(m["right_brow_height"][10:31])) < 0.015
    assert np.median(m["brow_height"][170:191]) < -0.03  # lowering is negative
    # mouth_corner_spread: positive = wider (corners 0.08 IOD out on each side)
    assert np.median(m["mouth_corner_spread"][130:151]) == pytest.approx(0.16, abs=0.02)
    assert np.median(m["mouth_corner_height"][130:151]) > 0.02
    assert np.median(m["mouth_corner_height"][250:271]) < -0.03
    assert np.median(m["nose_lip_distance"][290:311]) < -0.03  # lip up 0.08, nose bottom up 0.03
    assert np.median(m["brow_distance"][330:351]) < -0.08
    assert np.median(m["brow_obliqueness"][210:231]) > 0.03


def test_measures_ignore_rigid_head_motion() -> None:
    still = geometric_measures(synthetic_take(pose=False, jitter_px=0.0), None, 0)
    moving = geometric_measures(synthetic_take(pose=True, jitter_px=0.0), None, 0)
    for k in MEASURES:
        np.testing.assert_allclose(moving[k], still[k], atol=1e-6, err_msg=k)


def test_77_points_and_neutral_shape_give_the_same_measures() -> None:
    pts = synthetic_take()
    scheme = load_scheme("ibug68")
    ext = scheme.extend(pts)
    assert ext.shape[1] == 77
    m68 = geometric_measures(pts, scheme, 5)
    m77 = geometric_measures(ext, "facemap77", 5)
    m_shape = geometric_measures(pts, None, pts[5])
    for k in MEASURES:
        np.testing.assert_allclose(m77[k], m68[k], atol=1e-9)
        np.testing.assert_allclose(m_shape[k], m68[k], atol=1e-9)


def test_missing_frames_have_nan_measures_and_no_segments() -> None:
    pts = synthetic_take()
    pts[15:20] = np.nan
    prop = propose_labels(pts)
    assert np.isnan(prop.measures["brow_height"][15:20]).all()
    assert np.isfinite(prop.measures["brow_height"][:15]).all()
    for name, ranges in prop.labels.items():
        for a, b in ranges:
            assert not (a <= 17 <= b), (name, a, b)
    with pytest.raises(FaceMapError, match="neutral frame has no landmarks"):
        geometric_measures(pts, None, 16)


def test_similarity_align_recovers_a_transformed_shape() -> None:
    face = base_face() * 50 + 100
    ang = 0.3
    r = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    moved = 1.3 * face @ r.T + np.array([17.0, -9.0])
    np.testing.assert_allclose(similarity_align(moved[None], face)[0], face, atol=1e-9)


# ------------------------------------------------------------------------------------------- proposals


def test_synthetic_actions_are_found_where_they_happen() -> None:
    pts = synthetic_take()
    prop = propose_labels(pts)
    assert not any(a <= prop.neutral_frame <= b for _, a, b, _ in EVENTS)  # the median shape is neutral
    for action, a, b, _ in EVENTS:
        assert overlaps(prop.labels[action], a, b), (action, prop.labels[action])
    # nothing else is proposed as a brow raise: the both-brows event is surprise, not one brow
    assert len(prop.labels["left_brow_raise"]) == 1 and len(prop.labels["right_brow_raise"]) == 1
    # every proposed segment lies inside an event of its own action: no cross-talk between actions
    for action in ACTIONS:
        for x, y in prop.labels[action]:
            assert any(name == action and a - 3 <= x and y <= b + 3 for name, a, b, _ in EVENTS), (action, x, y)
    # neutral segments avoid every event
    assert prop.labels["neutral"]
    for x, y in prop.labels["neutral"]:
        assert not any(x <= b and a <= y for _, a, b, _ in EVENTS), (x, y)
    # the proposals make a valid labels file
    out = validate_labels({"format": "facemap-labels", "version": 1,
                           "actions": {k: [list(r) for r in v] for k, v in prop.labels.items()}})
    assert out["smile"] == prop.labels["smile"]
    assert prop.peaks["smile"][0] in range(130, 151)
    assert "left_brow_raise" in prop.summary()
    labels, measures = prop
    assert labels is prop.labels and measures is prop.measures


def test_given_neutral_frame_is_used() -> None:
    pts = synthetic_take()
    prop = propose_labels(pts, neutral_frame=200)
    assert prop.neutral_frame == 200
    assert abs(prop.measures["brow_height"][200]) < 1e-12


def test_hysteresis_segments() -> None:
    s = np.zeros(40)
    s[5:15] = 0.03
    s[8] = 0.06  # reaches high
    s[20:24] = 0.1  # too short
    s[28:33] = 0.05
    s[33] = 0.0  # a one-frame dip is bridged
    s[34:38] = 0.05
    assert hysteresis_segments(s, 0.05, 0.02, min_length=5, max_gap=2) == [(5, 14), (28, 37)]
    s[33] = np.nan  # but never across a missing frame
    assert hysteresis_segments(s, 0.05, 0.02, min_length=5, max_gap=2) == [(5, 14), (28, 32)]
    assert hysteresis_segments(np.full(10, np.nan), 0.05, 0.02) == []


def test_pick_neutral_frame_skips_missing_frames() -> None:
    pts = synthetic_take(jitter_px=0.0, pose=False)
    pts[200:230] = np.nan
    f = pick_neutral_frame(pts)
    assert np.isfinite(pts[f]).all()
    assert not any(a <= f <= b for _, a, b, _ in EVENTS)


# ------------------------------------------------------------------------------------------- video, sheets, CLI


def _write_video(path: Path, pts: np.ndarray, size: tuple[int, int] = (400, 300)) -> None:
    from facemap_core.io.video import VideoWriter

    with VideoWriter(path, 25, size) as w:
        for p in pts:
            img = np.full((size[1], size[0], 3), 90, np.uint8)
            if np.isfinite(p).all():
                cv2.fillConvexPoly(img, cv2.convexHull(p.astype(np.int32)), (150, 170, 200))
                for x, y in p:
                    cv2.circle(img, (int(x), int(y)), 2, (40, 40, 40), -1)
            w.write(img)


def test_contact_sheet_png(tmp_path: Path) -> None:
    pts = synthetic_take(n_frames=40, events=[("smile", 10, 30, EVENTS[3][3])])
    video = tmp_path / "take.mp4"
    _write_video(video, pts)
    out = contact_sheet_png(video, pts, [(10, 30)], tmp_path / "smile.png", action="smile", neutral_frame=0)
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 150 and img.shape[1] >= 6 * 200
    out2 = contact_sheet_png(video, pts, {"smile": [(10, 20), (21, 30)]}, tmp_path / "two.png")
    assert cv2.imread(str(out2)).shape[0] > cv2.imread(str(out)).shape[0]  # one row per segment
    sheets = write_contact_sheets(video, pts, {"smile": [(10, 30)], "neutral": [(0, 8), (32, 39)]},
                                  tmp_path / "sheets", neutral_frame=0)
    assert sorted(p.name for p in sheets) == ["neutral.png", "smile_000010-000030.png"]
    with pytest.raises(FaceMapError, match="no segments"):
        contact_sheet_png(video, pts, [], tmp_path / "none.png")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="facemap")
    sub = ap.add_subparsers(dest="command", required=True)
    cli_landmarks.register(sub)
    return ap


def test_cli_label_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pts = synthetic_take(n_frames=120, events=EVENTS[:2])
    pts[75:78] = np.nan  # frames without a face
    video = tmp_path / "take.mp4"
    _write_video(video, pts)
    lm = tmp_path / "take.json"
    write_landmarks(lm, LandmarkSet(np.arange(len(pts)), pts))
    args = _parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(tmp_path / "labels.json"),
                                 "--sheets", str(tmp_path / "sheets"), "--measures", str(tmp_path / "m.csv")])
    assert args.func(args) == 0
    labels = read_labels(tmp_path / "labels.json")
    assert overlaps(labels["left_brow_raise"], 10, 30) and overlaps(labels["right_brow_raise"], 50, 70)
    d = json.loads((tmp_path / "labels.json").read_text())
    assert d["proposed_by"] == "facemap label" and isinstance(d["neutral_frame"], int)
    names = sorted(p.name for p in (tmp_path / "sheets").iterdir())
    assert any(n.startswith("left_brow_raise_") for n in names) and "neutral.png" in names
    header = (tmp_path / "m.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["frame", "left_brow_height"] and "score_smile" in header
    out = capsys.readouterr().out
    assert "left_brow_raise" in out and "3 frame(s) have no landmarks" in out
    # an explicit neutral frame
    args = _parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(tmp_path / "l2.json"),
                                 "--neutral", "100"])
    assert args.func(args) == 0
    assert json.loads((tmp_path / "l2.json").read_text())["neutral_frame"] == 100
    args = _parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(tmp_path / "l3.json"),
                                 "--neutral", "76"])
    with pytest.raises(FaceMapError, match="--neutral 76: that frame has no landmarks"):
        args.func(args)


def test_cli_label_user_errors(tmp_path: Path) -> None:
    pts = synthetic_take(n_frames=40, events=[])
    video = tmp_path / "take.mp4"
    _write_video(video, pts)
    bad = pts.copy()
    bad[12, 30] = (1000.0, 20.0)
    lm = tmp_path / "bad.csv"
    write_landmarks(lm, LandmarkSet(np.arange(40), bad))
    args = _parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(tmp_path / "o.json")])
    with pytest.raises(FaceMapError, match=r"bad\.csv:14: landmarks outside the image in frame 12"):
        args.func(args)
    write_landmarks(lm, LandmarkSet(np.arange(40), pts))
    with pytest.raises(FaceMapError, match="no action segments found"):
        args.func(args)  # a take with no expressions
    long = np.concatenate([pts, pts[:5]])
    write_landmarks(lm, LandmarkSet(np.arange(45), long))
    with pytest.raises(FaceMapError, match=r"bad\.csv:42: landmarks given for frame 40, but the video has only 40"):
        args.func(args)


# ------------------------------------------------------------------------------------------- labels file errors


def test_labels_errors_name_file_and_line(tmp_path: Path) -> None:
    p = tmp_path / "labels.json"
    write_labels(p, {"smile": [(1, 5), (10, 20)], "frown": [(30, 40)]})
    text = p.read_text()
    p.write_text(text.replace('"frown"', '"frowning"'))
    line = 1 + p.read_text()[:p.read_text().index('"frowning"')].count("\n")
    with pytest.raises(FaceMapError, match=rf"labels\.json:{line}: unknown action\(s\) \['frowning'\]"):
        read_labels(p)
    d = json.loads(text)
    d["actions"]["smile"].append([15, 30])
    p.write_text(json.dumps(d, indent=1))
    lines = p.read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if '"smile"' in ln)
    want = next(i for i in range(start, len(lines)) if lines[i].strip() == "15,") - 1  # the '[' before 15
    with pytest.raises(FaceMapError, match=rf"labels\.json:{want + 1}: smile: ranges \[10, 20\] and \[15, 30\] overlap"):
        read_labels(p)
    p.write_text('{"format": "facemap-labels", "version": 1,\n "actions": {\n  "smile": [[5, 2]]}}')
    with pytest.raises(FaceMapError, match=r"labels\.json:3: smile: range \[5, 2\] runs backwards"):
        read_labels(p)
    p.write_text('{"format": "facemap-labels", "version": 1, "actions": {"smile": [[1, 2]],\n')
    with pytest.raises(FaceMapError, match=r"labels\.json:\d+: invalid JSON"):
        read_labels(p)
    # validate_labels without text keeps working as before
    with pytest.raises(FaceMapError, match="unknown action"):
        validate_labels({"format": "facemap-labels", "version": 1, "actions": {"grin": [[1, 2]]}}, "x")


# ------------------------------------------------------------------------------------------- real data


@pytest.mark.realdata
@needs_data
def test_real_take_proposes_segments_and_measures_behave() -> None:
    ls = read_landmarks(DATA / "person_c_take1.landmarks68.csv", n_points=68).reindex()
    prop = propose_labels(ls.points, "ibug68")
    m = prop.measures
    assert np.nanstd(m["brow_height"]) > 0.01 and np.nanstd(m["mouth_corner_spread"]) > 0.01
    assert np.nanmax(m["brow_height"]) > 0.05  # he raises his brows (frames ~30-95 and ~640-690)
    n_action_segments = sum(len(prop.labels[a]) for a in ACTIONS)
    assert n_action_segments >= 2
    assert any(a <= 690 and b >= 640 for a, b in prop.labels["surprised_forehead"])
    assert prop.labels["neutral"]
    validate_labels({"format": "facemap-labels", "version": 1,
                     "actions": {k: [list(r) for r in v] for k, v in prop.labels.items()}})
    # brow height goes with the inner and outer brow heights, and is independent of mouth spread
    assert np.corrcoef(m["brow_height"], m["outer_brow_height"])[0, 1] > 0.7
    assert abs(np.corrcoef(m["brow_height"], m["mouth_corner_spread"])[0, 1]) < 0.6
