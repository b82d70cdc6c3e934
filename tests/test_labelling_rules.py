"""The label proposals' rules (``annotate/rules.py``) on generated landmarks: each action is proposed where its
own points move and not where another region's do, the confusions seen on real faces are not made (a blink's
dropping eye corners, a sneer's or a lip pull's parted lips, a pressed frown), no rule changes its arguments, the
points come from the scheme's roles, and a take with no neutral face is said to have none."""

from __future__ import annotations

import copy
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import frames_of
from label_faces import BROWS, EVENTS, IOD_UNITS, UP, base_face, label_parser, synthetic_take, write_video

from facemap_core.annotate import rules
from facemap_core.annotate.face_roles import face_roles
from facemap_core.annotate.labelling import propose_labels, resolve_opposites
from facemap_core.annotate.measures import geometric_measures
from facemap_core.annotate.neutral import KNIT_BROW_DISTANCE, knit_brows
from facemap_core.annotate.proposals_extended import blink_beyond_squint, companion_blinks, jaw_beyond_wrinkle
from facemap_core.errors import FaceMapError
from facemap_core.io.labels import read_labels
from facemap_core.io.landmark_formats import write_landmarks
from facemap_core.io.landmark_set import LandmarkSet
from facemap_core.model.schemes import load_scheme, scheme_from_json

SMILE = EVENTS[3][3]
LIDS_UP, LIDS_DOWN = (37, 38, 43, 44), (40, 41, 46, 47)
EYE_CORNERS = (36, 39, 42, 45)


def _shift(pts: np.ndarray, frames: range | slice, moves: dict[tuple[int, ...], tuple[float, float]]) -> np.ndarray:
    """``pts`` (no head motion) with each group of points moved by (across, up) inter-ocular distances."""
    out = pts.copy()
    if isinstance(frames, range):
        frames = slice(frames.start, frames.stop)
    for idx, (across, up) in moves.items():
        out[frames, list(idx)] += 60.0 * IOD_UNITS * (across * np.array([1.0, 0.0]) + up * UP)
    return out


def _still(n: int, seed: int = 0) -> np.ndarray:
    return synthetic_take(seed, [], n, pose=False)


def test_a_smile_is_the_corners_out_and_up_and_never_the_brows_alone() -> None:
    """Corners out and up at 30-50 is a smile; both brows raised (80-100), lowered and knitted (130-150) or one
    raised (180-200), with the mouth at rest, are not."""
    pts = _still(230)
    pts = _shift(pts, slice(30, 51), SMILE)
    pts = _shift(pts, slice(80, 101), {BROWS: (0.0, 0.1)})
    pts = _shift(pts, slice(130, 151), {BROWS: (0.0, -0.06), (20, 21): (0.05, 0.0), (22, 23): (-0.05, 0.0)})
    pts = _shift(pts, slice(180, 201), {(22, 23, 24, 25, 26): (0.0, 0.1)})
    lab = propose_labels(pts).labels
    assert set(range(33, 48)) <= frames_of(lab["smile"]) <= set(range(27, 54)), lab["smile"]
    assert set(range(83, 98)) <= frames_of(lab["surprised_forehead"]), lab["surprised_forehead"]
    assert set(range(133, 148)) <= frames_of(lab["annoyed_forehead"]), lab["annoyed_forehead"]
    assert set(range(183, 198)) <= frames_of(lab["left_brow_raise"]), lab["left_brow_raise"]
    for a in ("smile", "frown", "nose_wrinkle", "jaw_open"):
        assert not frames_of(lab[a]) & set(range(60, 230)), (a, lab[a])  # the mouth never moves there


def test_the_smiles_rule_wants_both_corners_out_and_up() -> None:
    """``rules.smile`` on measures: out and up is a smile; out alone (a stretched mouth), up alone, or one corner
    pulled up (a lip pull) is not."""
    zero = np.zeros(5)
    m = {"mouth_corner_spread": np.array([0.08, 0.08, 0.0, 0.08, 0.08]),
         "mouth_corner_height": np.array([0.04, 0.0, 0.04, -0.03, 0.04]),
         "mouth_corner_asymmetry": np.array([0.0, 0.0, 0.0, 0.0, 0.12])}
    s = rules.smile(m)
    assert s[0] > 0.08 and s[1] <= 0 and s[2] <= 0 and s[3] < 0 and s[4] < 0.05
    assert rules.smile({**m, "mouth_corner_asymmetry": zero})[4] > 0.08


def test_a_blink_whose_eye_corners_drop_is_no_brow_raise() -> None:
    """The reference landmarks drop the eye corners as the lids close (0.05 inter-ocular distances in a blink),
    which raises the brows over them; the brows themselves stay. Brief blinks every 30 frames with the brows
    still: blinks, and no brow raise (the raise loses its eye's closing, ``Thresholds.brow_blink``)."""
    pts = _still(200)
    blinks = [range(20 + 30 * k, 25 + 30 * k) for k in range(6)]
    for fr in blinks:
        pts = _shift(pts, fr, {LIDS_UP: (0.0, -0.06), LIDS_DOWN: (0.0, 0.01), EYE_CORNERS: (0.0, -0.05)})
    prop = propose_labels(pts)
    blinked = set().union(*map(set, blinks))
    for a in ("left_eye_blink", "right_eye_blink"):
        assert len(frames_of(prop.labels[a]) & blinked) >= 0.8 * len(blinked), (a, prop.labels[a])
    assert np.nanmax(prop.measures["brow_height"][blinks[0]]) > 0.04  # the brows rise over the dropped corners
    for a in ("surprised_forehead", "left_brow_raise", "right_brow_raise"):
        assert prop.labels[a] == [], (a, prop.labels[a])
    old = propose_labels(pts, thresholds=replace(rules.DEFAULT, brow_blink=0.0))
    assert old.labels["surprised_forehead"], "without the eyes' closing taken off, the blinks raise the brows"


def test_a_sneer_or_a_lip_pull_parts_the_lips_but_opens_no_jaw() -> None:
    """The upper lip drawn up with the nostrils (a sneer, 20-45), and one side of the upper lip pulled up (a lip
    pull, 70-95), part the inner lips by more than a jaw opening's cut with the lower lip nearly still: no
    jaw opening, and the lip pull is no smile. The lower lip and chin dropped (120-145) are one."""
    pts = _still(175)
    upper, lower = (49, 50, 51, 52, 53, 61, 62, 63), (55, 56, 57, 58, 59, 65, 66, 67)
    pts = _shift(pts, slice(20, 46), {upper: (0.0, 0.09), (31, 32, 34, 35): (0.0, 0.04), lower: (0.0, -0.02)})
    pts = _shift(pts, slice(70, 96), {(52, 53, 54, 63, 64): (0.0, 0.1), (51, 62): (0.0, 0.05)})
    pts = _shift(pts, slice(120, 146), {lower + (5, 6, 7, 8, 9, 10, 11): (0.0, -0.15), (48, 54, 60, 64): (0.0, -0.07)})
    prop = propose_labels(pts)
    lab = prop.labels
    assert prop.measures["inner_lip_gap"][30] > prop.thresholds["jaw_open"][0]
    assert prop.measures["inner_lip_gap"][80] > prop.thresholds["jaw_open"][0]
    jaw = frames_of(lab["jaw_open"])
    assert not jaw & set(range(15, 100)), lab["jaw_open"]
    assert set(range(123, 143)) <= jaw, lab["jaw_open"]
    assert set(range(25, 41)) <= frames_of(lab["nose_wrinkle"]), lab["nose_wrinkle"]
    assert not frames_of(lab["smile"]) & set(range(65, 100)), lab["smile"]
    whole_gap = propose_labels(pts, thresholds=replace(rules.DEFAULT, jaw_sneer=0.0)).labels["jaw_open"]
    assert frames_of(whole_gap) & set(range(70, 96)), "the whole inner-lip gap reads the lip pull as a jaw opening"


def test_a_frown_that_presses_the_lips_wider_is_a_frown() -> None:
    """Lips pressed and corners down (0.06 inter-ocular distances) widen the mouth (0.06): a frown, not lost to the
    spread (``rules.frown``, ``Thresholds.frown_spread``)."""
    pts = _still(90)
    pts = _shift(pts, slice(30, 61), {(48,): (-0.03, -0.06), (54,): (0.03, -0.06), (60, 64): (0.0, -0.045)})
    lab = propose_labels(pts).labels
    assert set(range(33, 58)) <= frames_of(lab["frown"]), lab["frown"]
    assert lab["smile"] == []
    assert propose_labels(pts, thresholds=replace(rules.DEFAULT, frown_spread=0.5)).labels["frown"] == []


def test_no_rule_or_step_changes_its_arguments() -> None:
    pts = synthetic_take(9, EVENTS, 380)
    m = geometric_measures(pts, "ibug68", 0)
    before = copy.deepcopy(m)
    scores = rules.action_scores(m)
    for name, rule in rules.RULES.items():
        rule(m, rules.DEFAULT)
        assert all(np.array_equal(m[k], before[k], equal_nan=True) for k in m), name
    cuts = {a: (0.04, 0.02) for a in scores}
    labels = {a: [(10, 30)] for a in scores} | {"frown": [(20, 40)], "smile": [(15, 35)]}
    for step in (lambda: resolve_opposites(labels, scores, cuts), lambda: companion_blinks(labels, scores, cuts,
                                                                                            rules.DEFAULT),
                 lambda: blink_beyond_squint(labels, m, cuts, {}, rules.DEFAULT),
                 lambda: jaw_beyond_wrinkle(labels, m, cuts["jaw_open"], rules.DEFAULT)):
        kept_labels, kept_scores = copy.deepcopy(labels), copy.deepcopy(scores)
        step()
        assert labels == kept_labels
        assert all(np.array_equal(scores[k], kept_scores[k], equal_nan=True) for k in scores)


def _permuted_scheme(perm: np.ndarray) -> dict:
    """``ibug68`` for points stored in the order ``perm`` (stored point k is iBUG point perm[k])."""
    d = load_scheme("ibug68").to_json()
    new = {int(old): k for k, old in enumerate(perm)}
    n = d["n_points"]

    def remap(v):
        return [remap(x) for x in v] if isinstance(v, list) else (new[v] if v < n else v)

    d["name"], d["point_names"] = "permuted", [d["point_names"][i] for i in perm]
    d["inter_ocular"] = remap(d["inter_ocular"])
    d["regions"] = {r: remap(v) for r, v in d["regions"].items()}
    d["roles"] = {r: remap(v) for r, v in d["roles"].items()}
    d["groups"] = {g: remap(v) for g, v in d["groups"].items()}
    d["derived_points"] = {k: remap(v) if k in ("right_eye", "left_eye", "bases") else v
                           for k, v in d["derived_points"].items()}
    return d


def test_a_scheme_of_ones_own_with_the_roles_gives_the_same_proposals() -> None:
    """The same faces stored in another point order, with a scheme whose roles say where each point is: the same
    proposals as ``ibug68``'s; and 77 points (``facemap77``) the same as their first 68."""
    pts = synthetic_take(3)
    perm = np.random.default_rng(0).permutation(68)
    own = scheme_from_json(json.loads(json.dumps(_permuted_scheme(perm))))
    want = propose_labels(pts, "ibug68")
    got = propose_labels(pts[:, perm], own)
    assert got.labels == want.labels and got.neutral_frames == want.neutral_frames
    ext = load_scheme("ibug68").extend(pts)
    assert propose_labels(ext, "facemap77").labels == want.labels
    no_roles = scheme_from_json({k: v for k, v in load_scheme("ibug68").to_json().items() if k != "roles"})
    assert propose_labels(pts, no_roles).labels == want.labels  # read as iBUG 68 order, as the built-in ones


def test_a_scheme_must_name_its_roles_well() -> None:
    d = _permuted_scheme(np.arange(68))
    lacking = scheme_from_json({**d, "roles": {k: v for k, v in d["roles"].items() if k != "mouth_corners"}})
    with pytest.raises(FaceMapError, match="names no 'mouth_corners' landmark role"):
        propose_labels(synthetic_take(3, [], 40), lacking)
    for roles, problem in (({"mouth_corners": [48]}, "role 'mouth_corners'"),
                           ({"mouth_corner": [48, 54]}, "not a landmark role"),
                           ({"inner_lips": [61, 67]}, "pairs"), ({"rigid": [27, 99]}, "stored point")):
        with pytest.raises(FaceMapError, match=problem):
            scheme_from_json({**d, "roles": roles})
    assert face_roles(lacking.name and "ibug68").mouth_corners == load_scheme("ibug68").role("mouth_corners")


#: Parts of a restless face: their points, how far each swings up and down about its rest (inter-ocular
#: distances) and its period (frames): each brow, the inner brows, each mouth corner, the lower lip and jaw
#: (which only drop), the upper lip.
RESTLESS = (((17, 18, 19, 20, 21), 0.08, 11), ((22, 23, 24, 25, 26), 0.08, 13), ((20, 21, 22, 23), 0.05, 17),
            ((48,), 0.08, 19), ((54,), 0.08, 23), ((55, 56, 57, 58, 59, 65, 66, 67), 0.075, 29),
            ((49, 50, 51, 52, 53, 61, 62, 63), 0.06, 31))
JAW = 5


def _restless(n: int, seed: int) -> np.ndarray:
    """A face that never holds one shape (as in crying, or speaking angrily): seven parts of it each swing up and
    down at its own pace (``RESTLESS``, triangle waves), so no few frames share a shape."""
    pts = _still(n, seed)
    f = np.arange(n)
    for k, (idx, amp, period) in enumerate(RESTLESS):
        swing = amp * (2.0 * np.abs(2.0 * ((f / period + 0.37 * period) % 1.0) - 1.0) - 1.0)
        if k == JAW:
            swing = swing - amp  # the jaw drops from shut, and does not rise past it
        pts[:, list(idx)] += (60.0 * IOD_UNITS * swing[:, None, None]) * UP
    return pts


def test_a_take_with_no_neutral_face_is_said_to_have_none() -> None:
    """A face that never rests, and one whose brows stay knitted while the rest of it rests, each get one line
    saying so and what to record; a take with rests between its actions gets none."""
    restless = propose_labels(_restless(300, 1)).no_neutral
    assert "no frame of this take is neutral" in restless and "never rests" in restless
    assert "facemap protocol" in restless and "\n" not in restless
    knit = _shift(synthetic_take(2, [], 200), slice(None), {(20, 21): (0.04, 0.0), (22, 23): (-0.04, 0.0)})
    assert knit_brows(knit, face_roles("ibug68")) < KNIT_BROW_DISTANCE < knit_brows(base_face()[None] * 60,
                                                                                  face_roles("ibug68"))
    assert "brows never relax" in propose_labels(knit).no_neutral
    assert propose_labels(synthetic_take(3)).no_neutral == ""


def test_facemap_label_says_the_take_has_no_neutral_face(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``facemap label`` on the restless face prints the line, naming the recording protocol, and writes it in the
    labels file; where nothing reaches ``--high`` it says it in its error; on a take with rests it
    says nothing of the kind, and proposes what ``propose_labels`` does with ``rules.DEFAULT``."""
    def label(name: str, pts: np.ndarray, *more: str) -> tuple[str, str]:
        video, lm, out = tmp_path / f"{name}.mp4", tmp_path / f"{name}.json", tmp_path / f"{name}.labels.json"
        write_video(video, pts)
        write_landmarks(lm, LandmarkSet(np.arange(len(pts)), pts))
        args = label_parser().parse_args(["label", str(video), "--landmarks", str(lm), "-o", str(out), *more])
        assert args.func(args) == 0
        return capsys.readouterr().out, json.loads(out.read_text()).get("no_neutral", "")

    printed, written = label("restless", _restless(300, 1))
    assert "warning: no frame of this take is neutral" in printed and "facemap protocol" in printed
    assert "facemap protocol" in written
    with pytest.raises(FaceMapError, match=r"no action segments found .*no frame of this take is neutral.*protocol"):
        label("unreached", _restless(120, 1), "--high", "0.5", "--low", "0.3")
    rests = synthetic_take(3, EVENTS[:4], 130)
    printed, written = label("rests", rests)
    assert "is neutral" not in printed and written == ""
    got = read_labels(tmp_path / "rests.labels.json")  # the command's defaults are the rules' thresholds
    args = label_parser().parse_args(["label", "v.mp4", "--landmarks", "l.json", "-o", "o.json"])
    assert (args.high, args.low, args.min_length) == (rules.DEFAULT.high, rules.DEFAULT.low, rules.DEFAULT.min_length)
    assert {a: v for a, v in got.items() if v} == {a: v for a, v in propose_labels(rests).labels.items() if v}


def test_the_notes_table_of_the_rules_is_the_codes() -> None:
    """docs/notes/annotation.md holds ``scripts/rules_table.py``'s tables: each rule's docstring and each threshold
    with its default, as the code has them."""
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root / "scripts"))
    try:
        from rules_table import tables
    finally:
        sys.path.remove(str(root / "scripts"))
    assert tables() in (root / "docs" / "notes" / "annotation.md").read_text(encoding="utf-8"), \
        "run scripts/rules_table.py and put its tables in docs/notes/annotation.md"
