"""facemap_core.targets.mapping (numpy only): sign modes, gain/offset/clamp, calibration, retiming, auto-matching,
presets, Eq. 1; and facemap_core.targets.head."""

from __future__ import annotations

import ast
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.errors import FaceMapError
from facemap_core.io.trajectories import Trajectories, read_trajectories, write_trajectories
from facemap_core.targets import head as core_head
from facemap_core.targets import mapping as M

ROOT = Path(__file__).resolve().parent.parent


def _traj(values: np.ndarray, actions: tuple[str, ...] = ACTIONS, fps: float = 25.0,
          first: int = 0) -> Trajectories:
    n = values.shape[0]
    frames = np.arange(first, first + n)
    return Trajectories(frames, (frames - first) / fps, np.asarray(values, dtype=float), actions, fps)


def _ramp(n: int = 11) -> Trajectories:
    v = np.linspace(-1.0, 1.0, n)
    return _traj(np.tile(v[:, None], (1, 10)))


def test_numpy_only_imports() -> None:
    for name in ("targets/mapping", "targets/head"):
        tree = ast.parse((ROOT / "facemap_core" / f"{name}.py").read_text())
        mods = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                mods.add((node.module or "").split(".")[0])
        assert mods <= set(sys.stdlib_module_names) | {"numpy", "__future__"}, (name, mods)


# --------------------------------------------------------------------------- sign modes, gain, offset, clamp


def test_positive_mode_is_abs() -> None:
    m = M.Mapping([M.MappingEntry("smile", "S")], "positive", M.Timing(retime=False))
    frames, w = M.compute_weights(_ramp(), m)
    np.testing.assert_allclose(w["S"], np.abs(np.linspace(-1, 1, 11)))
    np.testing.assert_allclose(frames, np.arange(1, 12))


def test_positive_mode_ignores_negative_side_rows() -> None:
    m = M.Mapping([M.MappingEntry("smile", "S"), M.MappingEntry("smile", "F", side="negative")], "positive")
    _, w = M.compute_weights(_ramp(), m)
    assert set(w) == {"S"}


def test_signed_mode_splits_a_paired_action_into_two_keys() -> None:
    m = M.Mapping([M.MappingEntry("left_brow_raise", "up"), M.MappingEntry("left_brow_raise", "down", side="negative")],
                  "signed")
    _, w = M.compute_weights(_ramp(), m)
    v = np.linspace(-1, 1, 11)
    np.testing.assert_allclose(w["up"], np.maximum(v, 0))
    np.testing.assert_allclose(w["down"], np.maximum(-v, 0))
    assert np.all((w["up"] == 0) | (w["down"] == 0))


def test_gain_offset_clamp() -> None:
    e = M.MappingEntry("smile", "S", gain=2.0, offset=0.1, clamp_min=0.2, clamp_max=0.9)
    x = np.array([-1.0, 0.0, 0.03, 0.2, 0.5])
    w = M.entry_weights(x, e, "positive")
    np.testing.assert_allclose(w, np.clip(2 * np.abs(x) + 0.1, 0.2, 0.9))
    e2 = M.MappingEntry("smile", "S", gain=-1.5, offset=0.0, clamp_min=-2.0, clamp_max=2.0)
    np.testing.assert_allclose(M.entry_weights(x, e2, "signed"), -1.5 * np.maximum(x, 0))


def test_entries_sharing_a_key_add_up() -> None:
    m = M.Mapping([M.MappingEntry("smile", "K", gain=0.5), M.MappingEntry("frown", "K", gain=0.25)], "positive")
    vals = np.zeros((3, 10))
    vals[:, 1] = [0.2, 0.4, 1.0]
    vals[:, 3] = [1.0, 0.0, 1.0]
    _, w = M.compute_weights(_traj(vals), m)
    np.testing.assert_allclose(w["K"], [0.35, 0.2, 0.75])
    m.entries[1].gain = 1.0  # the sum is clipped to the rows' widest clamp range
    _, w = M.compute_weights(_traj(vals), m)
    np.testing.assert_allclose(w["K"], [1.0, 0.2, 1.0])


# --------------------------------------------------------------------------- timing


def test_neutral_frame_and_range() -> None:
    vals = np.zeros((6, 10))
    vals[:, 1] = [0.3, 0.3, 0.5, 0.8, 0.3, 0.1]
    t = _traj(vals, first=10)
    m = M.Mapping([M.MappingEntry("smile", "S")], "signed", M.Timing(neutral="frame", neutral_frame=11, retime=False))
    _, w = M.compute_weights(t, m)
    np.testing.assert_allclose(w["S"], np.maximum(vals[:, 1] - 0.3, 0))
    rng = M.Timing(neutral="range", neutral_range=(12, 13), retime=False)
    _, w = M.compute_weights(t, m, timing=rng)
    np.testing.assert_allclose(w["S"], np.maximum(vals[:, 1] - 0.65, 0))
    with pytest.raises(FaceMapError, match="neutral frame 99"):
        M.compute_weights(t, m, timing=M.Timing(neutral="frame", neutral_frame=99))
    with pytest.raises(FaceMapError, match="neutral range"):
        M.compute_weights(t, m, timing=M.Timing(neutral="range", neutral_range=(50, 60)))


def test_start_frame_offset_and_gaps_without_retime() -> None:
    t = Trajectories(np.array([5, 6, 8]), np.array([0.2, 0.24, 0.32]), np.full((3, 10), 0.5), ACTIONS, 25.0)
    m = M.Mapping([M.MappingEntry("smile", "S")], timing=M.Timing(start_frame=101, retime=True))
    frames, _ = M.compute_weights(t, m, scene_fps=25.0)  # same fps: no resampling
    np.testing.assert_allclose(frames, [101, 102, 104])


def test_retime_linear_interpolation_keeps_real_time() -> None:
    n = 51  # 2 s at 25 fps
    time_s = np.arange(n) / 25.0
    vals = np.zeros((n, 10))
    vals[:, 1] = time_s / 2.0  # a ramp 0 -> 1 over 2 s
    t = Trajectories(np.arange(n), time_s, vals, ACTIONS, 25.0)
    m = M.Mapping([M.MappingEntry("smile", "S", clamp_max=1.0)], timing=M.Timing(start_frame=1, retime=True))
    frames, w = M.compute_weights(t, m, scene_fps=30.0)
    assert len(frames) == 61  # 2 s at 30 fps, both ends included
    np.testing.assert_allclose(frames, np.arange(1, 62))
    np.testing.assert_allclose(w["S"], (np.arange(61) / 30.0) / 2.0, atol=1e-12)
    # a non-linear curve: the resampled values are linear interpolation of the samples
    vals[:, 1] = np.sin(time_s * 3)
    frames, w = M.compute_weights(t, M.Mapping([M.MappingEntry("smile", "S", clamp_min=-1)], "signed"),
                                  scene_fps=24.0)
    t_out = (frames - 1) / 24.0
    np.testing.assert_allclose(w["S"], np.maximum(np.interp(t_out, time_s, vals[:, 1]), 0))
    # retime off: one key per trajectory frame
    frames, _ = M.compute_weights(t, m, timing=M.Timing(retime=False), scene_fps=30.0)
    assert len(frames) == n


def test_nan_and_missing_actions() -> None:
    vals = np.full((4, 10), 0.2)
    vals[2, 1] = np.nan  # a lost frame: no key there by default, the neighbours' keys remain
    frames, w = M.compute_weights(_traj(vals), M.Mapping([M.MappingEntry("smile", "S")]), M.Timing(start_frame=0))
    assert frames.tolist() == [0.0, 1.0, 3.0] and np.allclose(w["S"], 0.2)
    t = _traj(np.full((4, 2), 0.5), actions=("smile", "frown"))
    m = M.Mapping([M.MappingEntry("smile", "S"), M.MappingEntry("nose_wrinkle", "N")])
    _, w = M.compute_weights(t, m)
    assert set(w) == {"S"} and M.missing_actions(t, m) == ["nose_wrinkle"]
    with pytest.raises(FaceMapError, match="none of the mapped actions"):
        M.compute_weights(t, M.Mapping([M.MappingEntry("nose_wrinkle", "N")]))
    with pytest.raises(FaceMapError, match="empty"):
        M.compute_weights(t, M.Mapping([]))


# --------------------------------------------------------------------------- auto-matching


ARKIT_SPELLINGS = {
    "underscore": ["browInnerUp", "browDown_L", "browDown_R", "browOuterUp_L", "browOuterUp_R", "mouthSmile_L",
                   "mouthSmile_R", "mouthFrown_L", "mouthFrown_R", "noseSneer_L", "noseSneer_R", "jawOpen"],
    "apple": ["browInnerUp", "browDownLeft", "browDownRight", "browOuterUpLeft", "browOuterUpRight",
              "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight", "noseSneerLeft",
              "noseSneerRight", "jawOpen"],
    "pascal": ["BrowInnerUp", "BrowDownLeft", "BrowDownRight", "BrowOuterUpLeft", "BrowOuterUpRight",
               "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft", "MouthFrownRight", "NoseSneerLeft",
               "NoseSneerRight", "JawOpen"],
    "mixed": ["Face:browInnerUp", "brow_down.L", "BROW_DOWN_R", "blendShape1.browOuterUp_l", "browOuterUp_Right",
              "mouth_smile_l", "MouthSmile.R", "mouthFrown_L", "mouthFrownRight", "nosesneerleft", "noseSneer_R",
              "eyeBlink_L"],
}


@pytest.mark.parametrize("spelling", sorted(ARKIT_SPELLINGS))
def test_auto_match_arkit_spellings(spelling: str) -> None:
    names = ARKIT_SPELLINGS[spelling]
    m = M.auto_match(names)
    got = {a: sorted(e.shape_key for e in m.entries if e.action == a and e.side == "positive") for a in ACTIONS}
    n = names
    assert got["smile"] == sorted([n[5], n[6]])
    assert got["frown"] == sorted([n[7], n[8]])
    assert got["nose_wrinkle"] == sorted([n[9], n[10]])
    assert got["left_brow_raise"] == [n[3]] and got["right_brow_raise"] == [n[4]]
    assert got["left_brow_lower"] == [n[1]] and got["right_brow_lower"] == [n[2]]
    assert got["sad_forehead"] == [n[0]]
    assert got["annoyed_forehead"] == sorted([n[1], n[2]])
    assert got["surprised_forehead"] == sorted([n[0], n[3], n[4]])
    extended = "left_eye_blink" if spelling == "mixed" else "jaw_open"  # n[11]: jawOpen, or eyeBlink_L
    assert [e.action for e in m.entries if e.shape_key == n[11]] == [extended]
    assert M.unmatched_actions(m) == []


def test_auto_match_facemap_names_and_priority() -> None:
    names = ["Basis_unused", *ACTIONS, "mouthSmile_L"]
    m = M.auto_match(names)
    assert [(e.action, e.shape_key) for e in m.entries if e.side == "positive"] == [(a, a) for a in ACTIONS]
    m = M.auto_match(["Smile", "LeftBrowRaise", "left-brow-lower"])
    assert {(e.action, e.shape_key, e.side) for e in m.entries} == {
        ("smile", "Smile", "positive"), ("left_brow_raise", "LeftBrowRaise", "positive"),
        ("left_brow_lower", "left-brow-lower", "positive"), ("left_brow_raise", "left-brow-lower", "negative"),
        ("left_brow_lower", "LeftBrowRaise", "negative")}
    assert M.auto_match(["Key 1", "Key 2"]).entries == []


def test_auto_match_signed_pairs_brows() -> None:
    m = M.auto_match(ACTIONS, sign_mode="signed")
    rows = {(e.action, e.shape_key, e.side) for e in m.entries}
    assert ("left_brow_raise", "left_brow_raise", "positive") in rows
    assert ("left_brow_raise", "left_brow_lower", "negative") in rows
    assert ("left_brow_lower", "left_brow_lower", "positive") in rows
    assert ("left_brow_lower", "left_brow_raise", "negative") in rows
    assert M.unmatched_actions(m) == []
    v = np.linspace(-1, 1, 11)
    # the paper's convention: one signed column for the shared mode, the lowering column at zero
    values = np.zeros((11, 10))
    values[:, ACTIONS.index("left_brow_raise")] = v
    _, w = M.compute_weights(_traj(values), m)
    np.testing.assert_allclose(w["left_brow_lower"], np.maximum(-v, 0))
    np.testing.assert_allclose(w["left_brow_raise"], np.maximum(v, 0))
    # FaceMap's convention: raise and lowering as separate non-negative columns
    values[:, ACTIONS.index("left_brow_raise")] = np.maximum(v, 0)
    values[:, ACTIONS.index("left_brow_lower")] = np.maximum(-v, 0)
    _, w = M.compute_weights(_traj(values), m)
    np.testing.assert_allclose(w["left_brow_lower"], np.maximum(-v, 0))
    np.testing.assert_allclose(w["left_brow_raise"], np.maximum(v, 0))


def test_normalize_name() -> None:
    for s in ("browDown_L", "browDownLeft", "BrowDownLeft", "brow_down.l", "BROW_DOWN_L", "head:browDown_L",
              "browdownleft", "Brow Down Left"):
        assert M.normalize_name(s) == ("browdown", "L"), s
    assert M.normalize_name("browInnerUp") == ("browinnerup", "")
    assert M.normalize_name("left_brow_raise") == ("browraise", "L")
    # per-side inner brows (Character Creator style) still match the side-less ARKit name
    m = M.auto_match(["Brow_Raise_Inner_L", "Brow_Raise_Inner_R"])
    assert sorted(e.shape_key for e in m.entries if e.action == "sad_forehead") == ["Brow_Raise_Inner_L",
                                                                                   "Brow_Raise_Inner_R"]


# --------------------------------------------------------------------------- presets


def test_preset_round_trip(tmp_path: Path) -> None:
    m = M.Mapping([M.MappingEntry("smile", "mouthSmile_L", 1.5, -0.1, 0.0, 1.2),
                   M.MappingEntry("left_brow_raise", "browDown_L", side="negative")], "signed",
                  M.Timing(neutral="range", neutral_range=(3, 9), start_frame=10, retime=False))
    p = tmp_path / "preset.json"
    M.save_mapping(p, m)
    assert json.loads(p.read_text())["format"] == "facemap-mapping"
    back = M.load_mapping(p)
    assert back == m


@pytest.mark.parametrize("doc, match", [
    ({"format": "nope", "version": 1, "entries": []}, "not a FaceMap mapping preset"),
    ({"format": "facemap-mapping", "version": 7, "entries": []}, "unsupported mapping preset version 7"),
    ({"format": "facemap-mapping", "version": 1, "entries": [{"action": "grin", "shape_key": "A"}]},
     "unknown action 'grin'"),
    ({"format": "facemap-mapping", "version": 1, "entries": [{"action": "smile", "shape_key": ""}]},
     "'shape_key' must be a non-empty string"),
    ({"format": "facemap-mapping", "version": 1, "entries": [{"action": "smile", "shape_key": "A", "gain": "x"}]},
     "'gain' must be a finite number"),
    ({"format": "facemap-mapping", "version": 1,
      "entries": [{"action": "smile", "shape_key": "A", "clamp_min": 2, "clamp_max": 1}]}, "clamp_min 2.0 is above"),
    ({"format": "facemap-mapping", "version": 1, "entries": [{"action": "smile", "shape_key": "A", "side": "up"}]},
     "side must be one of"),
    ({"format": "facemap-mapping", "version": 1, "entries": [{"action": "smile", "shape_key": "A", "gian": 1}]},
     "unknown field"),
    ({"format": "facemap-mapping", "version": 1, "sign_mode": "abs", "entries": []}, "sign_mode must be one of"),
    ({"format": "facemap-mapping", "version": 1, "entries": {}}, "'entries' must be a list"),
    ({"format": "facemap-mapping", "version": 1, "entries": [], "timing": {"neutral": "median"}},
     "timing.neutral must be one of"),
    ({"format": "facemap-mapping", "version": 1, "entries": [], "timing": {"neutral_range": [1]}},
     "'neutral_range' must be two integers"),
])
def test_bad_presets_name_the_file(tmp_path: Path, doc: dict, match: str) -> None:
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(FaceMapError, match=match) as ei:
        M.load_mapping(p)
    assert str(p) in str(ei.value)


def test_bad_preset_files(tmp_path: Path) -> None:
    p = tmp_path / "broken.json"
    p.write_text('{"format": "facemap-mapping",\n "version": 1,\n "entries": [}')
    with pytest.raises(FaceMapError, match=r"broken.json:3: invalid JSON"):
        M.load_mapping(p)
    (tmp_path / "empty.json").write_text("  \n")
    with pytest.raises(FaceMapError, match="empty"):
        M.load_mapping(tmp_path / "empty.json")
    with pytest.raises(FaceMapError, match="no such mapping preset"):
        M.load_mapping(tmp_path / "missing.json")


def test_check_shape_keys() -> None:
    m = M.Mapping([M.MappingEntry("smile", "A"), M.MappingEntry("frown", "B")])
    M.check_shape_keys(m, ["A", "B", "C"])
    with pytest.raises(FaceMapError, match=r"\['B'\]"):
        M.check_shape_keys(m, ["A"])


# --------------------------------------------------------------------------- Eq. 1


def test_eq1_blend() -> None:
    rng = np.random.default_rng(0)
    n = rng.normal(size=(50, 3))
    m = n[None] + rng.normal(size=(4, 50, 3))
    w = np.array([0.0, 0.3, 1.0, -0.5])
    e = M.eq1_blend(n, m, w)
    np.testing.assert_allclose(e, n + sum(w[i] * (m[i] - n) for i in range(4)))
    np.testing.assert_allclose(M.eq1_blend(n, m, np.zeros(4)), n)  # all weights 0: the neutral face
    np.testing.assert_allclose(M.eq1_blend(n, m, np.eye(4)[2]), m[2])  # one weight 1: that target
    printed = w @ m.reshape(4, -1) - 4 * n.reshape(-1)  # the typo N + Σ(w m − N) is not the neutral at w = 0
    assert not np.allclose(n.reshape(-1) + printed, e.reshape(-1))
    with pytest.raises(ValueError):
        M.eq1_blend(n, m, np.zeros(3))


def test_weights_csv_and_trajectory_file_round_trip(tmp_path: Path) -> None:
    vals = np.clip(np.random.default_rng(1).normal(0, 0.4, (20, 10)), -1, 1)
    p = tmp_path / "t.csv"
    write_trajectories(p, _traj(vals))
    t = read_trajectories(p)
    frames, w = M.compute_weights(t, M.auto_match(ACTIONS, "positive"))
    text = M.weights_csv(frames, w)
    rows = text.strip().splitlines()
    assert rows[0] == "frame," + ",".join(ACTIONS) and len(rows) == 21
    np.testing.assert_allclose([float(x) for x in rows[1].split(",")[1:]], np.abs(np.round(vals[0], 5)), atol=1e-6)


# --------------------------------------------------------------------------- the procedural head


def test_head_targets_are_local() -> None:
    h = core_head.make_head()
    verts, faces, targets = h
    assert 5000 < len(verts) < 15000 and list(targets) == list(ACTIONS) + ["jaw_open", "left_eye_blink",
                                                                          "right_eye_blink"]
    assert all(t.shape == verts.shape for t in targets.values())
    front = verts[:, 1] < -0.3
    forehead = front & (verts[:, 2] > 0.42) & (np.abs(verts[:, 0]) < 0.3)
    mouth = front & (np.abs(verts[:, 2] - core_head.MOUTH_Z) < 0.08) & (np.abs(verts[:, 0]) < 0.3)
    for name in ("smile", "frown", "nose_wrinkle"):
        d = np.linalg.norm(targets[name] - verts, axis=1)
        assert d[forehead].max() == 0.0, name
        assert d.max() > 0.02, name
    for name in ("surprised_forehead", "sad_forehead", "annoyed_forehead", "left_brow_raise", "right_brow_lower",
                 "left_eye_blink", "right_eye_blink"):
        d = np.linalg.norm(targets[name] - verts, axis=1)
        assert d[mouth].max() == 0.0, name
        assert d.max() > 0.02, name
    d = np.linalg.norm(targets["jaw_open"] - verts, axis=1)
    assert d[forehead].max() == 0.0 and d[front & (verts[:, 2] < core_head.MOUTH_Z - 0.1)].min() >= 0.0
    assert (targets["jaw_open"] - verts)[:, 2].min() < -0.1  # the chin drops
    left = np.linalg.norm(targets["left_brow_raise"] - verts, axis=1)
    assert left[verts[:, 0] < -0.06].max() == 0.0  # +x is the character's left
    eyes = slice(h.skin_vertex_count, None)
    assert all(np.array_equal(t[eyes], verts[eyes]) for t in targets.values())
    assert len(h.material_index) == len(faces) and set(np.unique(h.material_index)) == set(range(6))


@pytest.mark.parametrize("dense", [False, True])
def test_head_blinks_close_each_eye_over_its_eyeball(dense: bool) -> None:
    """Each lid-closing target brings the skin over its own eyeball in front of it; the other eye stays open."""
    h = core_head.make_head(dense=dense)
    n = h.skin_vertex_count
    skin = h.verts[:n]
    for side, other in (("left", "right"), ("right", "left")):
        centre = h.landmarks[f"{side}_eye"] + np.array([0.0, core_head.EYE_R, 0.0])
        r2 = core_head.EYE_R ** 2 - (skin[:, 0] - centre[0]) ** 2 - (skin[:, 2] - centre[2]) ** 2
        over = (r2 > 0) & (skin[:, 1] < -0.3)
        ball_front = centre[1] - np.sqrt(np.where(over, r2, 0.0))
        closed = h.targets[f"{side}_eye_blink"][:n]
        assert (skin[over, 1] > ball_front[over]).sum() > 20  # open: the eyeball shows through the lids
        assert (closed[over, 1] < ball_front[over] - 0.002).all()  # closed: skin in front of all of it
        moved = np.linalg.norm(h.targets[f"{other}_eye_blink"][:n] - skin, axis=1)
        assert moved[over].max() == 0.0
    assert np.sign(h.landmarks["left_eye"][0]) == 1.0  # +x is the character's left


def test_head_dense_and_arkit_names() -> None:
    h = core_head.make_head(dense=True, naming="arkit", arkit_spelling="apple")
    assert 22000 < len(h.verts) < 28000
    assert list(h.targets) == core_head.target_names("arkit", "apple")
    m = M.auto_match(list(h.targets))
    extended = {"jaw_open", "left_eye_blink", "right_eye_blink"}
    assert {e.action for e in m.entries} == set(ACTIONS) | extended  # cheekPuff, mouthPucker: no action
    assert {e.shape_key: e.action for e in m.entries if e.action in extended} == {
        "jawOpen": "jaw_open", "eyeBlinkLeft": "left_eye_blink", "eyeBlinkRight": "right_eye_blink"}
    smile = h.targets["mouthSmileLeft"] - h.verts + h.targets["mouthSmileRight"] - h.verts
    fm = core_head.make_head(dense=True)
    np.testing.assert_allclose(smile, fm.targets["smile"] - fm.verts, atol=1e-12)
    np.testing.assert_array_equal(h.targets["eyeBlinkLeft"], fm.targets["left_eye_blink"])  # the face's own left
    with pytest.raises(ValueError):
        core_head.make_head(naming="maya")


def test_default_sign_mode_keeps_an_actions_opposite_off_its_key() -> None:
    """A negative smile (a mouth narrower than neutral) must not smile the mesh: signed is the default."""
    m = M.auto_match(["smile", "frown", "left_brow_raise", "left_brow_lower"])
    assert m.sign_mode == "signed" and M.Mapping().sign_mode == "signed"
    _, w = M.compute_weights(_ramp(), m)
    v = np.linspace(-1, 1, 11)
    np.testing.assert_allclose(w["smile"], np.maximum(v, 0))
    # the paper's all-positive mode would drive the smile key from the negative half too
    _, w_abs = M.compute_weights(_ramp(), M.Mapping(m.entries, "positive", m.timing))
    np.testing.assert_allclose(w_abs["smile"], np.abs(v))


# --------------------------------------------------------------------------- lost frames and absent actions


def _lost_take(n: int = 100, fps: float = 25.0) -> tuple[np.ndarray, np.ndarray]:
    """A smile ramp 0..1 with a short gap (frames 20-24, 0.2 s) and a long one (50-79, 1.2 s)."""
    v = np.full((n, 10), np.nan)
    v[:, ACTIONS.index("smile")] = np.linspace(0, 1, n)
    v[:, ACTIONS.index("frown")] = 0.3
    v[:, ACTIONS.index("nose_wrinkle")] = np.nan  # an action the model lacks: an all-NaN column
    v[:, [ACTIONS.index(a) for a in ACTIONS if a not in ("smile", "frown", "nose_wrinkle")]] = 0.0
    v[20:25] = np.nan
    v[50:80] = np.nan
    return v, np.arange(n) / fps


def test_lost_frames_auto_bridges_short_gaps_and_holds_long_ones() -> None:
    v, _ = _lost_take()
    traj = _traj(v)
    m = M.auto_match(list(ACTIONS))
    plan = M.plan_weights(traj, m, M.Timing(start_frame=0, retime=False))
    f = plan.frames
    assert not np.isin(np.arange(20, 25), f).any(), "no key on a short gap's lost frames"
    assert not np.isin(np.arange(50, 79), f).any() and 79 in f, "a long gap: one hold key at its last frame"
    s = plan.weights["smile"]
    assert s[f.tolist().index(79)] == pytest.approx(s[f.tolist().index(49)]), "the hold repeats the last value"
    assert "nose_wrinkle" not in plan.weights and plan.empty_actions == ["nose_wrinkle"]
    assert plan.lost_frames == 35 and plan.gaps == 2
    notes = " ".join(plan.notes)
    assert "nose_wrinkle" in notes and "35 of 100 frames are lost" in notes


def test_lost_frames_other_policies() -> None:
    v, _ = _lost_take()
    traj = _traj(v)
    m = M.auto_match(list(ACTIONS))
    i_s = ACTIONS.index("smile")
    gap = M.plan_weights(traj, m, M.Timing(start_frame=0, retime=False, lost="gap"))
    assert len(gap.frames) == 65 and not np.isin(np.r_[20:25, 50:80], gap.frames).any()
    hold = M.plan_weights(traj, m, M.Timing(start_frame=0, retime=False, lost="hold"))
    assert len(hold.frames) == 100
    assert np.allclose(hold.weights["smile"][50:80], v[49, i_s]) and np.allclose(hold.weights["smile"][20:25], v[19, i_s])
    neutral = M.plan_weights(traj, m, M.Timing(start_frame=0, retime=False, lost="neutral"))
    assert np.allclose(neutral.weights["smile"][50:80], 0.0) and np.allclose(neutral.weights["frown"][50:80], 0.0)
    with pytest.raises(FaceMapError, match="lost"):
        M.Mapping(m.entries, m.sign_mode, M.Timing(lost="interpolate")).validate()


def test_lost_frames_with_retiming_keep_real_time_and_leave_gaps_unkeyed() -> None:
    v, _ = _lost_take()
    v[:3] = np.nan  # leading lost frames: the first key is at the first tracked frame's time
    traj = _traj(v)
    plan = M.plan_weights(traj, M.auto_match(list(ACTIONS)), M.Timing(start_frame=1), scene_fps=50.0)
    assert plan.retimed == (25.0, 50.0) and "from 25 fps to the scene's 50 fps" in " ".join(plan.notes)
    f = plan.frames - 1
    assert f[0] == pytest.approx(6.0) and f[-1] == pytest.approx(198.0)
    assert not ((f > 38) & (f < 50)).any(), "no key inside the short gap (take frames 19..25 at 50 fps)"
    # on kept frames the smile ramp is reproduced at real time: value = time / 4 s
    s = plan.weights["smile"]
    ok = (f <= 38) | ((f >= 50) & (f < 98))  # outside the gaps, and before the long gap's hold
    assert np.allclose(s[ok], f[ok] / 50.0 * 25.0 / 99.0, atol=1e-9)


def test_entirely_lost_take_is_a_clear_error() -> None:
    with pytest.raises(FaceMapError, match="has values"):  # every value NaN: nothing at all to bake
        M.plan_weights(_traj(np.full((10, 10), np.nan)), M.auto_match(list(ACTIONS)))
    v = np.full((10, 2), np.nan)
    v[3, 0] = 0.1  # a smile on one frame, frown never: frown has no channel, 9 frames are lost
    plan = M.plan_weights(_traj(v, actions=("smile", "frown")),
                          M.Mapping([M.MappingEntry("smile", "S"), M.MappingEntry("frown", "F")]))
    assert set(plan.weights) == {"S"} and plan.lost_frames == 9 and len(plan.frames) == 1
    w = np.zeros((10, 10))
    w[:, 1] = np.nan  # only smile is lost everywhere: it has no channel, the rest bake
    plan = M.plan_weights(_traj(w), M.auto_match(list(ACTIONS)))
    assert "smile" not in plan.weights and len(plan.frames) == 10 and plan.lost_frames == 0
    with pytest.raises(FaceMapError, match="every frame of the take is lost"):
        M.apply_lost_policy(np.arange(4) / 25, np.full((4, 2), np.nan))


def test_a_two_action_take_bakes_only_those_two() -> None:
    t = _traj(np.column_stack([np.linspace(0, 1, 5), np.full(5, np.nan), np.full(5, 0.5)]),
              actions=("smile", "nose_wrinkle", "frown"))
    plan = M.plan_weights(t, M.auto_match(list(ACTIONS)))
    assert set(plan.weights) == {"smile", "frown"}
    assert plan.empty_actions == ["nose_wrinkle"]


def test_lost_policy_round_trips_through_presets(tmp_path: Path) -> None:
    m = M.Mapping([M.MappingEntry("smile", "S")], timing=M.Timing(lost="hold"))
    M.save_mapping(tmp_path / "m.json", m)
    assert M.load_mapping(tmp_path / "m.json").timing.lost == "hold"
    doc = M.mapping_to_json(m)
    del doc["timing"]["lost"]  # presets written before the policy existed load with the default
    assert M.mapping_from_json(doc).timing.lost == "auto"
    doc["timing"]["lost"] = "sometimes"
    with pytest.raises(FaceMapError, match="lost"):
        M.mapping_from_json(doc, "p.json")


def test_actions_that_move_but_map_to_no_shape_key_are_named() -> None:
    """A take with the jaw and a blink baked onto keys of Table 1's ten only: the plan says which moving
    channels are not baked; a channel that never moves is not named."""
    acts = (*ACTIONS, "jaw_open", "left_eye_blink", "right_eye_blink")
    n = 30
    v = np.zeros((n, len(acts)))
    v[:, acts.index("smile")] = np.linspace(0, 1, n)
    v[:, acts.index("jaw_open")] = np.abs(np.sin(np.arange(n) / 3.0))
    v[10:13, acts.index("left_eye_blink")] = 1.0
    plan = M.plan_weights(_traj(v, acts), M.auto_match(list(ACTIONS)), M.Timing(start_frame=0, retime=False))
    assert plan.unmapped == ["jaw_open", "left_eye_blink"]
    notes = " ".join(plan.notes)
    assert "jaw_open, left_eye_blink move but map to no shape key" in notes and "right_eye_blink" not in notes
    full = M.plan_weights(_traj(v, acts), M.auto_match(list(acts)), M.Timing(start_frame=0, retime=False))
    assert full.unmapped == [] and "jaw_open" in full.weights
