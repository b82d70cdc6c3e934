"""Action labelling on generated landmarks: geometric measures, proposed segments, contact sheets, labels-file
errors, ``facemap label`` (the real clips, through their hand labels: tests/test_labelling_people.py)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import frames_of
from label_faces import (
    BROWS,
    EVENTS,
    IOD_UNITS,
    N_FRAMES,
    UP,
    base_face,
    label_parser,
    moved,
    overlaps,
    synthetic_take,
    write_video,
)

from facemap_core.actions import ACTIONS
from facemap_core.annotate import rules
from facemap_core.annotate.labelling import (
    OPPOSITES,
    hysteresis_segments,
    labels_for_clip,
    propose_labels,
    resolve_opposites,
)
from facemap_core.annotate.measures import (
    MEASURES,
    geometric_measures,
    median_shape_frame,
    neutral_problems,
    pick_neutral_frame,
    similarity_align,
)
from facemap_core.annotate.sheets import contact_sheet_png, write_contact_sheets
from facemap_core.errors import FaceMapError
from facemap_core.io.labels import read_labels, validate_labels, write_labels
from facemap_core.io.landmark_formats import write_landmarks
from facemap_core.io.landmark_set import LandmarkSet
from facemap_core.model.schemes import load_scheme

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
    np.testing.assert_allclose(similarity_align(moved[None], face, load_scheme("ibug68").role("rigid"))[0], face,
                               atol=1e-9)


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


def test_contact_sheet_png(tmp_path: Path) -> None:
    pts = synthetic_take(n_frames=40, events=[("smile", 10, 30, EVENTS[3][3])])
    video = tmp_path / "take.mp4"
    write_video(video, pts)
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


def test_cli_label_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pts = synthetic_take(n_frames=120, events=EVENTS[:2])
    pts[75:78] = np.nan  # frames without a face
    video = tmp_path / "take.mp4"
    write_video(video, pts)
    lm = tmp_path / "take.json"
    write_landmarks(lm, LandmarkSet(np.arange(len(pts)), pts))
    args = label_parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(tmp_path / "labels.json"),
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
    args = label_parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(tmp_path / "l2.json"),
                                 "--neutral", "100"])
    assert args.func(args) == 0
    assert json.loads((tmp_path / "l2.json").read_text())["neutral_frame"] == 100
    args = label_parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(tmp_path / "l3.json"),
                                 "--neutral", "76"])
    with pytest.raises(FaceMapError, match="--neutral 76: that frame has no landmarks"):
        args.func(args)


def test_cli_label_user_errors(tmp_path: Path) -> None:
    pts = synthetic_take(n_frames=40, events=[])
    video = tmp_path / "take.mp4"
    write_video(video, pts)
    bad = pts.copy()
    bad[12, 30] = (1000.0, 20.0)
    lm = tmp_path / "bad.csv"
    write_landmarks(lm, LandmarkSet(np.arange(40), bad))
    args = label_parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(tmp_path / "o.json")])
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


# ------------------------------------------------------------------------------------------- local neutral


def two_clips(jump: bool) -> tuple[np.ndarray, int]:
    """Two still clips of 120 frames joined: A smiles at 30-50; B was recorded with its brows resting 0.07
    IOD lower (a different clip's rest level) and raises them by 0.09 from there at 50-75, which is only
    +0.02 over A's rest. ``jump``: B's face is elsewhere in the image (as when two recordings are joined)."""
    a = synthetic_take(1, [("smile", 30, 50, EVENTS[3][3])], 120, pose=False)
    b = synthetic_take(2, [], 120, pose=False)
    b = moved(b, slice(None), BROWS, -0.07)
    b = moved(b, slice(50, 76), BROWS, 0.09)
    if jump:
        b = 1.15 * (b - 150.0) + np.array([230.0, 160.0])
    return np.concatenate([a, b]), 120


def test_each_clip_gets_its_own_neutral() -> None:
    pts, n = two_clips(jump=False)
    prop = propose_labels(pts, clips=[n])
    assert prop.pieces == [(0, n - 1), (n, 2 * n - 1)]
    assert len(prop.neutral_frames) == 2 and prop.neutral_frames[1] >= n
    assert overlaps(prop.labels["smile"], 30, 50)
    assert overlaps(prop.labels["surprised_forehead"], n + 50, n + 75)  # B's raise, from B's own rest
    for action in ("annoyed_forehead", "left_brow_lower", "right_brow_lower", "sad_forehead", "frown"):
        assert prop.labels[action] == [], (action, prop.labels[action])  # B's rest is not an action
    assert any(a <= n + 10 and b >= n + 40 for a, b in prop.labels["neutral"])  # B's rest is neutral
    # one neutral frame for the whole take (the old behaviour) hides B's raise and calls B's rest annoyed
    single = propose_labels(pts, neutral_frame=5, local=False, cuts=False)
    assert not overlaps(single.labels["surprised_forehead"], n + 50, n + 75)
    assert any(a < n + 50 and b >= n for a, b in single.labels["annoyed_forehead"])


def test_a_take_is_split_where_the_face_jumps() -> None:
    pts, n = two_clips(jump=True)
    prop = propose_labels(pts)
    assert prop.pieces == [(0, n - 1), (n, 2 * n - 1)]
    assert overlaps(prop.labels["surprised_forehead"], n + 50, n + 75)
    assert prop.labels["annoyed_forehead"] == []
    assert propose_labels(pts, cuts=False).pieces == [(0, 2 * n - 1)]


def test_local_baseline_follows_a_drifting_rest_level() -> None:
    """The brows' rest level creeps up by 0.035 IOD over the take (say the head slowly pitches), then at
    280-310 both brows are lowered by 0.05 from there: only 0.015 below the neutral frame's level, so from
    the neutral frame alone the lowering is lost; from the local rest level it is found."""
    pts = synthetic_take(3, [], 360, pose=False)
    for f in range(360):
        pts[f, list(BROWS)] += 60.0 * IOD_UNITS * 0.035 * f / 359 * UP
    pts = moved(pts, slice(280, 311), BROWS, -0.05)
    prop = propose_labels(pts, neutral_frame=20, local=True)
    assert overlaps(prop.labels["annoyed_forehead"], 280, 310), prop.labels["annoyed_forehead"]
    assert prop.labels["surprised_forehead"] == []  # nor is the drifted rest a raise
    assert np.nanmax(prop.baseline["brow_height"]) > 0.025  # the baseline followed the drift
    assert prop.rest[-1][0] > 310 and prop.rest[-1][1] >= 350  # rest found after the lowering, at its level
    assert not any(a <= 295 <= b for a, b in prop.rest)  # and not in it
    plain = propose_labels(pts, neutral_frame=20, local=False)
    assert plain.labels["annoyed_forehead"] == [], plain.labels["annoyed_forehead"]


def test_opposing_actions_are_flagged_not_both_labelled() -> None:
    """Brows raised and drawn together at once (both surprised and annoyed forehead by their scores)."""
    pts = synthetic_take(4, [], 120, pose=False)
    pts = moved(pts, slice(40, 71), BROWS, 0.1)
    pts = moved(pts, slice(40, 71), (20, 21), 0.0, 0.07)
    pts = moved(pts, slice(40, 71), (22, 23), 0.0, -0.07)
    prop = propose_labels(pts, neutral_frame=5)
    assert prop.flags, prop.labels
    flag = prop.flags[0]
    assert flag["actions"] == ["surprised_forehead", "annoyed_forehead"] and flag["kept"] in flag["actions"]
    a, b = flag["frames"]
    assert a <= 45 and b >= 65
    dropped = [x for x in flag["actions"] if x != flag["kept"]][0]
    assert overlaps(prop.labels[flag["kept"]], 40, 70)
    for x, y in prop.labels[dropped]:
        assert y < a or x > b, (dropped, x, y)  # never both on a frame


def test_resolve_opposites_keeps_the_stronger_action() -> None:
    scores = {"smile": np.zeros(80), "frown": np.zeros(80)}
    scores["smile"][10:41] = 0.08
    scores["frown"][30:61] = 0.05
    thresholds = {"smile": (0.04, 0.02), "frown": (0.04, 0.02)}
    labels = {"smile": [(10, 40)], "frown": [(30, 60)], "neutral": [(65, 79)]}
    resolved, flags = resolve_opposites(labels, scores, thresholds, min_length=3)
    assert flags == [{"frames": [30, 40], "actions": ["smile", "frown"], "kept": "smile"}]
    assert resolved["smile"] == [(10, 40)] and resolved["frown"] == [(41, 60)]
    assert labels["frown"] == [(30, 60)]  # its argument is unchanged
    assert OPPOSITES and all(a in ACTIONS and b in ACTIONS for a, b in OPPOSITES)


def test_a_neutral_frame_that_is_not_neutral_is_warned_about() -> None:
    pts = synthetic_take(5, [("open", 60, 80, {(57, 58, 59, 65, 66, 67): (0.0, -0.15)}),
                             ("raise", 100, 120, {BROWS: (0.0, 0.08)})], 160, pose=False)
    assert propose_labels(pts).warnings == []  # the picked neutral frame is neutral
    assert neutral_problems(pts, 10) == []
    open_mouth = propose_labels(pts, neutral_frame=70).warnings
    assert len(open_mouth) == 1 and "neutral frame 70" in open_mouth[0] and "mouth open" in open_mouth[0]
    brows = propose_labels(pts, neutral_frame=110).warnings
    assert any("neutral frame 110" in w and "left brow raised by 0.08" in w for w in brows), brows
    assert any("right brow raised" in w for w in brows)


def test_pick_neutral_frame_is_the_rest_the_face_returns_to() -> None:
    """A take that smiles for most of its frames: the median shape smiles, the neutral frame does not."""
    smile = EVENTS[3][3]
    events = [("smile", a, b, smile) for a, b in ((10, 60), (75, 125), (140, 190))]
    pts = synthetic_take(6, events, 200)
    f = pick_neutral_frame(pts)
    assert not any(a - 2 <= f <= b + 2 for _, a, b, _ in events), f
    assert median_shape_frame(pts) in range(10, 191)  # what the old choice would be (inside a smile)


def test_labels_for_clip() -> None:
    smile = EVENTS[3][3]
    pts = synthetic_take(7, [("smile", 20, 60, smile), ("smile", 80, 120, smile)], 140)
    labels = labels_for_clip(pts, "smile")
    assert set(labels) == {"smile", "neutral"}
    assert overlaps(labels["smile"], 20, 60) and overlaps(labels["smile"], 80, 120)
    for a, b in labels["neutral"]:
        assert b < 20 or 60 < a < 80 or a > 120, (a, b)
    assert labels["neutral"]
    validate_labels({"format": "facemap-labels", "version": 1, "actions": {k: [list(r) for r in v]
                                                                             for k, v in labels.items()}})
    with pytest.raises(FaceMapError, match="the clip does not show smile"):
        labels_for_clip(synthetic_take(7, [], 140), "smile")
    with pytest.raises(FaceMapError, match="unknown action"):
        labels_for_clip(pts, "grin")


def test_labels_for_clip_apex_and_a_clip_mostly_in_the_action() -> None:
    """A raise that builds up to an apex and holds it for most of the clip: the apex frames are the top of
    it, and the neutral frame is found in the short rest (not in the raise, where the median shape is)."""
    pts = synthetic_take(8, [], 100, pose=False)
    raise_ = np.array([min(0.1, 0.1 * (f - 14) / 20) if 15 <= f < 90 else 0.0 for f in range(100)])
    pts[:, list(BROWS)] += 60.0 * IOD_UNITS * raise_[:, None, None] * UP
    labels = labels_for_clip(pts, "surprised_forehead")
    (a, b), = labels["surprised_forehead"]
    assert 22 <= a <= 30 and 86 <= b <= 92, (a, b)  # half the peak from halfway up the ramp
    # the neutral frames are the rest and the ramp's foot, below what counts as a raise (``high``)
    neutral = frames_of(labels["neutral"])
    assert neutral & set(range(15)) and all(raise_[f] < rules.DEFAULT.high for f in neutral), labels["neutral"]


def test_cli_label_several_clips(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pts, n = two_clips(jump=False)
    files = []
    for k, part in enumerate((pts[:n], pts[n:])):
        video, lm = tmp_path / f"clip{k}.mp4", tmp_path / f"clip{k}.json"
        write_video(video, part)
        write_landmarks(lm, LandmarkSet(np.arange(len(part)), part))
        files.append((video, lm))
    out = tmp_path / "labels.json"
    args = label_parser().parse_args(["label", str(files[0][0]), str(files[1][0]), "--landmarks", str(files[0][1]),
                                 str(files[1][1]), "-o", str(out), "--sheets", str(tmp_path / "sheets")])
    assert args.func(args) == 0
    d = json.loads(out.read_text())
    assert [c["first_frame"] for c in d["clips"]] == [0, n] and [c["frames"] for c in d["clips"]] == [n, n]
    assert d["clips"][1]["neutral_frame"] >= n
    labels = read_labels(out)
    assert overlaps(labels["smile"], 30, 50) and overlaps(labels["surprised_forehead"], n + 50, n + 75)
    names = sorted(p.name for p in (tmp_path / "sheets").iterdir())
    assert "clip1_neutral.png" in names and "clip2_neutral.png" in names
    assert any(x.startswith("clip2_surprised_forehead_") for x in names)
    assert "neutral frames" in capsys.readouterr().out
    # --neutral takes one frame per clip, in the clip's own numbering
    args = label_parser().parse_args(["label", str(files[0][0]), str(files[1][0]), "--landmarks", str(files[0][1]),
                                 str(files[1][1]), "-o", str(tmp_path / "l2.json"), "--neutral", "3", "7"])
    assert args.func(args) == 0
    assert [c["neutral_frame"] for c in json.loads((tmp_path / "l2.json").read_text())["clips"]] == [3, n + 7]
    args = label_parser().parse_args(["label", str(files[0][0]), str(files[1][0]), "--landmarks", str(files[0][1]),
                                 "-o", str(tmp_path / "l3.json")])
    with pytest.raises(FaceMapError, match="2 video\\(s\\) but 1 landmarks file"):
        args.func(args)


def test_cli_label_flags_and_warnings(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pts = synthetic_take(4, [], 160, pose=False)
    pts = moved(pts, slice(40, 71), BROWS, 0.1)
    pts = moved(pts, slice(40, 71), (20, 21), 0.0, 0.07)
    pts = moved(pts, slice(40, 71), (22, 23), 0.0, -0.07)
    pts = moved(pts, slice(100, 131), (57, 58, 59, 65, 66, 67), -0.15)  # the jaw dropped
    video, lm = tmp_path / "take.mp4", tmp_path / "take.json"
    write_video(video, pts)
    write_landmarks(lm, LandmarkSet(np.arange(len(pts)), pts))
    args = label_parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(tmp_path / "l.json")])
    assert args.func(args) == 0
    d = json.loads((tmp_path / "l.json").read_text())
    (flag,) = d["flags"]
    a, b = flag["frames"]
    out = capsys.readouterr().out
    assert f"frames {a}-{b} were proposed for both surprised_forehead and annoyed_forehead" in out
    assert "warnings" not in d and "does not look neutral" not in out
    read_labels(tmp_path / "l.json")  # the extra keys keep it a valid labels file
    args = label_parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(tmp_path / "l2.json"),
                                 "--neutral", "115"])
    assert args.func(args) == 0
    d = json.loads((tmp_path / "l2.json").read_text())
    assert d["neutral_frame"] == 115 and any("mouth open" in w for w in d["warnings"])
    assert "warning: neutral frame 115 does not look neutral: mouth open" in capsys.readouterr().out
