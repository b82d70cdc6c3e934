"""Actions as data: the default set (Table 1's ten + jaw and blinks), a user's actions file, and a user action
(a one-sided mouth-corner pull, not one of R1-R4) through build -> fit -> report -> keyframe, by name."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facemap_core import actions as A
from facemap_core.errors import FaceMapError
from facemap_core.io.labels import read_labels
from facemap_core.io.trajectories import Trajectories, read_trajectories, write_trajectories
from facemap_core.model.regions import resolve_action_regions
from facemap_core.model.schemes import load_scheme

ROOT = Path(__file__).resolve().parents[1]
FACEMAP = [sys.executable, "-m", "facemap_core.cli"]
USER = "left_mouth_corner_pull"
#: The subject's own left mouth corner (iBUG 54) and its neighbours on the outer and inner lips.
LEFT_CORNER = [52, 53, 54, 55, 56, 63, 64, 65]


def run(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True, cwd=ROOT, timeout=900)


def actions_doc(*entries: dict) -> dict:
    return {"format": "facemap-actions", "version": 1, "actions": list(entries)}


# --------------------------------------------------------------------------- the default set


def test_default_set_keeps_table1_and_adds_jaw_and_blinks() -> None:
    d = json.loads((ROOT / "facemap_core" / "data" / "actions.json").read_text())
    assert d["format"] == "facemap-actions" and d["version"] == 1
    assert A.ACTIONS == A.PAPER_ACTIONS == (
        "surprised_forehead", "smile", "sad_forehead", "frown", "annoyed_forehead", "nose_wrinkle",
        "left_brow_raise", "left_brow_lower", "right_brow_raise", "right_brow_lower")
    assert A.REGIONS == ("forehead", "lower_face", "left_brow", "right_brow")
    assert [A.action_region(a) for a in A.ACTIONS] == ["forehead", "lower_face"] * 3 + ["left_brow"] * 2 + [
        "right_brow"] * 2
    assert A.EXPRESSIONS == {"happiness": ("surprised_forehead", "smile"), "sadness": ("sad_forehead", "frown"),
                             "disgust": ("annoyed_forehead", "nose_wrinkle")}
    assert A.OPPOSITE_ACTION == {"left_brow_raise": "left_brow_lower", "left_brow_lower": "left_brow_raise",
                                 "right_brow_raise": "right_brow_lower", "right_brow_lower": "right_brow_raise"}
    assert A.EXTENDED_ACTIONS == ("jaw_open", "left_eye_blink", "right_eye_blink")
    assert A.DEFAULT_ACTIONS == A.ACTIONS + A.EXTENDED_ACTIONS


@pytest.mark.parametrize("scheme", ["facemap77", "ibug68"])
def test_schemes_define_the_extended_regions(scheme: str) -> None:
    s = load_scheme(scheme)
    g = s.groups
    assert set(s.regions["left_eye"]) == set(g["left_eye"]) and set(s.regions["right_eye"]) == set(g["right_eye"])
    brows = set(g["left_brow"]) | set(g["right_brow"])
    assert not (set(s.regions["left_eye"]) | set(s.regions["right_eye"])) & brows
    assert set(g["outer_lip"]) | set(g["inner_lip"]) <= set(s.regions["mouth"])
    regions = resolve_action_regions(A.DEFAULT_SET, s)  # every default action's region exists in the scheme
    assert set(regions) == set(A.REGIONS) | set(A.EXTENDED_REGIONS)


# --------------------------------------------------------------------------- a user's actions file


def test_actions_file_loads_and_adds_to_the_defaults(tmp_path: Path) -> None:
    p = tmp_path / "mine.json"
    p.write_text(json.dumps(actions_doc({"name": USER, "region": LEFT_CORNER, "expression": "smirk"},
                                        {"name": "lower_lip_pout", "region": "mouth"})))
    user = A.read_actions_file(p)
    assert user.names == (USER, "lower_lip_pout")
    full = A.DEFAULT_SET.plus(user)
    assert full.names == A.DEFAULT_ACTIONS + user.names
    assert A.expressions(full)["smirk"] == (USER,)
    regions = resolve_action_regions(full, load_scheme("facemap77"))
    assert regions[f"{USER}_points"] == LEFT_CORNER and regions["mouth"] == load_scheme("facemap77").regions["mouth"]


@pytest.mark.parametrize("entry, needle", [
    ({"name": USER, "region": [52, 53, 99]}, "landmark(s) [99] are outside scheme facemap77 (points 0..76)"),
    ({"name": USER, "region": "left_cheek"}, "unknown region 'left_cheek'"),
])
def test_actions_file_region_errors_name_the_file(tmp_path: Path, entry: dict, needle: str) -> None:
    p = tmp_path / "bad_actions.json"
    p.write_text(json.dumps(actions_doc(entry)))
    with pytest.raises(FaceMapError) as e:
        resolve_action_regions(A.DEFAULT_SET.plus(A.read_actions_file(p)), load_scheme("facemap77"))
    msg = str(e.value)
    assert msg.startswith(str(p)) and needle in msg and "\n" not in msg


@pytest.mark.parametrize("doc, needle", [
    ({"format": "facemap-labels", "version": 1}, "not a FaceMap actions file"),
    ({"format": "facemap-actions", "version": 2, "actions": []}, "unsupported actions file version 2"),
    (actions_doc({"name": "Smirk!", "region": "mouth"}), "must be a lower-case identifier"),
    (actions_doc({"name": "head_nod", "region": "mouth"}), "reserved"),
    (actions_doc({"name": "a", "region": [1, 2]}), "at least 3 integers"),
    (actions_doc({"name": "a", "region": "mouth"}, {"name": "a", "region": "mouth"}), "defined twice"),
    (actions_doc({"name": "smile", "region": "mouth"}), "already defined"),
    (actions_doc({"name": "a", "region": "mouth", "colour": 1}), "unknown key(s) ['colour']"),
])
def test_actions_file_validation(tmp_path: Path, doc: dict, needle: str) -> None:
    p = tmp_path / "acts.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(FaceMapError, match="acts.json") as e:
        A.DEFAULT_SET.plus(A.read_actions_file(p))
    assert needle in str(e.value)


def test_labels_accept_an_action_of_an_actions_file(tmp_path: Path) -> None:
    p = tmp_path / "labels.json"
    p.write_text(json.dumps({"format": "facemap-labels", "version": 1,
                             "actions": {"smile": [[0, 3]], "my_own_wink": [[5, 9]], "jaw_open": [[12, 14]]}}))
    with pytest.raises(FaceMapError, match=r"labels.json:\d+: unknown action\(s\) \['my_own_wink'\]"):
        read_labels(p)
    assert read_labels(p, known=["my_own_wink"])["my_own_wink"] == [(5, 9)]


@pytest.mark.parametrize("suffix", [".csv", ".json"])
def test_trajectories_declare_their_user_actions(tmp_path: Path, suffix: str) -> None:
    names = (*A.ACTIONS, "jaw_open", "my_side_smile")
    vals = np.random.default_rng(1).uniform(0, 1, (6, len(names)))
    p = tmp_path / f"t{suffix}"
    write_trajectories(p, Trajectories(np.arange(6), np.arange(6) / 25, vals, names, 25.0))
    back = read_trajectories(p)
    assert back.actions == names
    np.testing.assert_allclose(back.values, vals, atol=1e-5)
    if suffix == ".csv":  # undeclared, an unknown column is still an error (a typo, say)
        lines = p.read_text().splitlines()
        assert lines[0] == "# user actions: my_side_smile"
        p.write_text("\n".join(lines[1:]).replace("my_side_smile", "my_side_smiel") + "\n")
        with pytest.raises(FaceMapError, match=r"t.csv:1: unknown column\(s\) \['my_side_smiel'\]"):
            read_trajectories(p)


# --------------------------------------------------------------------------- a user action built, fitted, read


@pytest.fixture(scope="module")
def user_build(synth_training: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """``facemap build --actions`` with a one-sided mouth-corner pull labelled on the take's smile segments.

    The smile itself is left unlabelled, so the pull alone explains the mouth in those frames; a second user
    action, never labelled, must be reported and left out.
    """
    out = tmp_path_factory.mktemp("user_action")
    acts = out / "actions.json"
    acts.write_text(json.dumps(actions_doc(
        {"name": USER, "region": LEFT_CORNER, "expression": "smirk"},
        {"name": "right_mouth_corner_pull", "region": [48, 49, 50, 58, 59, 60, 61, 67]})))
    lab = json.loads((synth_training / "labels.json").read_text())
    lab["actions"][USER] = lab["actions"].pop("smile")
    labels = out / "labels.json"
    labels.write_text(json.dumps(lab))
    model = out / "model.npz"
    extended = [a for a in A.EXTENDED_ACTIONS if lab["actions"].get(a)]  # built where the take labels them
    proc = run("build", "--video", synth_training / "video.mp4", "--landmarks", synth_training / "landmarks.csv",
               "--labels", labels, "--actions", acts, "--every", "2", "-o", model)
    assert proc.returncode == 0, proc.stderr
    return {"dir": out, "model": model, "stdout": proc.stdout, "stderr": proc.stderr, "labels": labels,
            "columns": (*A.ACTIONS, *extended, USER)}


def test_build_reports_and_stores_the_user_actions(user_build: dict) -> None:
    from facemap_core.model.storage import load_model

    assert "right_mouth_corner_pull not labelled: left out" in user_build["stdout"]
    assert "no labelled frames for right_mouth_corner_pull" in user_build["stderr"]
    m = load_model(user_build["model"])
    cols = m.action_names
    assert cols == user_build["columns"]  # unlabelled extended and user actions have no column
    d = m.actions.definitions[-1]
    assert d.name == USER and d.points == tuple(LEFT_CORNER) and d.expression == "smirk"
    mask = m.region_masks[d.region]  # its own texture mask: the left corner, not the right one
    px = m.frame.pixel_cols
    mid = m.frame.size[0] / 2
    assert mask[px > mid].sum() > 5 * mask[px < mid].sum() > 0
    assert m.actions.modes[USER].mode >= 0 and "smile" in m.actions.missing


def test_a_model_with_regions_beyond_r1_r4_keeps_more_of_the_variance(user_build: dict, action_model_path: Path,
                                                                       synth_training: Path) -> None:
    """A user's region (like the mouth and the eyes) is built at EXTENDED_VARIANCE, a model of Table 1's
    regions at the paper's DEFAULT_VARIANCE, and a --variance given is kept."""
    from facemap_core.model.pca import DEFAULT_VARIANCE, EXTENDED_VARIANCE
    from facemap_core.model.storage import load_model

    assert load_model(user_build["model"]).info["variance"] == EXTENDED_VARIANCE > DEFAULT_VARIANCE
    assert load_model(action_model_path).info["variance"] == DEFAULT_VARIANCE
    given = user_build["dir"] / "given.npz"
    proc = run("build", "--video", synth_training / "video.mp4", "--landmarks", synth_training / "landmarks.csv",
               "--labels", user_build["labels"], "--actions", user_build["dir"] / "actions.json", "--every", "4",
               "--variance", "0.9", "--no-tracker", "-o", given)
    assert proc.returncode == 0, proc.stderr
    assert load_model(given).info["variance"] == 0.9


def test_user_action_through_fit_and_report(user_build: dict, synth_training: Path, synth_performance: Path) -> None:
    """The pull's column, by name: it rises on the smile frames (each moves the left corner) and stays flat
    where no lower-face action is on."""
    traj_path = user_build["dir"] / "traj.csv"
    proc = run("fit", user_build["model"], synth_performance / "video.mp4", "-o", traj_path)
    assert proc.returncode == 0, proc.stderr
    traj = read_trajectories(traj_path)
    truth = read_trajectories(synth_performance / "truth.csv")
    assert traj.actions == user_build["columns"]
    v = traj.column(USER)
    smile = truth.column("smile")
    lower = np.max([truth.column(a) for a in ("smile", "frown", "nose_wrinkle")], axis=0)
    assert smile.max() > 0.7 and (lower < 0.05).sum() > 20
    assert np.nanmean(v[smile > 0.7]) > 0.6
    assert np.nanmean(np.abs(v[lower < 0.05])) < 0.1
    ok = np.isfinite(v)
    assert ok.mean() > 0.9 and np.corrcoef(v[ok], smile[ok])[0, 1] > 0.9

    from facemap_core.evaluate import report as rp
    from facemap_core.evaluate.metrics import mean_off_diagonal
    from facemap_core.model.build import load_training_data
    from facemap_core.model.storage import load_model

    model = load_model(user_build["model"])
    d = user_build["dir"]
    data = load_training_data(synth_training / "video.mp4", synth_training / "landmarks.csv", every=4)
    labels = read_labels(user_build["labels"], known=[USER])
    ortho = rp.orthogonality_for(model, data.shapes, data.textures, data.frames, labels)
    n = len(user_build["columns"])
    assert ortho.names == user_build["columns"] and ortho.shape == (n, n)  # Eq. 2 over all actions
    i = ortho.names.index(USER)
    assert np.isfinite(ortho[i, :i]).sum() >= 8 and np.isnan(ortho[1, 1])  # the smile is unlabelled: blank
    assert 0 <= mean_off_diagonal(ortho) < 0.3
    shares = rp.plot_isolation(model, d / "fig10.png")  # Fig. 10 per action, the pull included
    assert USER in shares and 0 < shares[USER] <= 1 and (d / "fig10.png").stat().st_size > 1000


def test_user_action_keyframed_by_name(user_build: dict, synth_performance: Path, tmp_path: Path) -> None:
    """fit -> keyframe: a shape key named after the user action is auto-mapped and keyed with its values."""
    pytest.importorskip("bpy")
    from facemap_core.targets import mapping as M

    traj_path = user_build["dir"] / "traj_kf.csv"
    if not traj_path.exists():
        assert run("fit", user_build["model"], synth_performance / "video.mp4", "-o", traj_path).returncode == 0
    traj = read_trajectories(traj_path)
    m = M.auto_match(["smile", USER])
    assert (USER, USER) in [(e.action, e.shape_key) for e in m.entries]
    blend = tmp_path / "with_pull.blend"
    make = ("import sys, bpy\nsys.path.insert(0, sys.argv[1])\nfrom blender_addon import headless as fm\n"
            "obj = fm.make_default_head()\nobj.shape_key_add(name=sys.argv[3], from_mix=False)\n"
            "bpy.context.scene.render.fps = 25\n"  # the take's rate: no retiming
            "bpy.ops.wm.save_as_mainfile(filepath=sys.argv[2])\n")
    subprocess.run([sys.executable, "-c", make, str(ROOT), str(blend), USER], check=True, capture_output=True,
                   timeout=300)
    out = tmp_path / "keyed.blend"
    proc = run("keyframe", traj_path, "--blend", blend, "-o", out)
    assert proc.returncode == 0, proc.stderr
    read = ("import sys, json, bpy\nfrom bpy_extras import anim_utils\n"
            "bpy.ops.wm.open_mainfile(filepath=sys.argv[1])\n"
            "obj = next(o for o in bpy.data.objects if o.data and getattr(o.data, 'shape_keys', None))\n"
            "ad = obj.data.shape_keys.animation_data\n"
            "bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)\n"
            "fc = bag.fcurves.find('key_blocks[\"%s\"].value' % sys.argv[2])\n"
            "print(json.dumps([list(k.co) for k in fc.keyframe_points]))\n")
    res = subprocess.run([sys.executable, "-c", read, str(out), USER], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    keys = np.array(json.loads(res.stdout.strip().splitlines()[-1]))
    v = np.clip(traj.column(USER), 0.0, 1.0)
    ok = np.isfinite(v)  # lost frames get no key (the default lost policy)
    keyed = dict(zip(np.round(keys[:, 0]).astype(int), keys[:, 1], strict=True))
    frames = traj.frames - traj.frames[0] + 1  # the take starts at scene frame 1
    common = [i for i in np.nonzero(ok)[0] if frames[i] in keyed]
    assert len(common) > 0.85 * len(v)
    np.testing.assert_allclose([keyed[frames[i]] for i in common], v[common], atol=1e-4)
    assert v[common].max() > 0.6  # the pull is keyed where it happens


def test_cli_bad_actions_file_is_one_line(tmp_path: Path, synth_training: Path) -> None:
    acts = tmp_path / "oops.json"
    acts.write_text(json.dumps(actions_doc({"name": USER, "region": [54, 55, 200]})))
    proc = run("build", "--video", synth_training / "video.mp4", "--landmarks", synth_training / "landmarks.csv",
               "--labels", synth_training / "labels.json", "--actions", acts, "--every", "8",
               "-o", tmp_path / "m.npz")
    assert proc.returncode != 0 and not (tmp_path / "m.npz").exists()
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "oops.json" in lines[0] and "[200]" in lines[0], proc.stderr


def test_a_model_from_before_actions_files_still_reads_its_ten(tmp_path: Path, user_build: dict) -> None:
    """A version-1 file written before actions became data (no columns, definitions, region_points, left_out;
    Table 1's ten and R1-R4's masks only) loads and reads Table 1's ten, in order, on R1-R4."""
    from conftest import write_v1_model

    from facemap_core.model.action_modes import action_values
    from facemap_core.model.storage import load_model

    def before_actions_files(t: dict) -> dict:
        later = ("columns", "definitions", "region_points", "left_out", "separated", "lids")
        t = {k: v for k, v in t.items() if k not in later}
        for k in ("directions", "direction_max", "direction_max_tracking", "frames", "actions"):
            t[k] = {a: v for a, v in t.get(k, {}).items() if a in A.ACTIONS}
        t["missing"] = [a for a in A.ACTIONS if a not in t["actions"]]
        return t

    old = write_v1_model(user_build["model"], tmp_path / "old.npz", before_actions_files, list(A.REGIONS))
    back = load_model(old)
    assert back.action_names == A.ACTIONS and list(back.region_masks) == list(A.REGIONS)
    assert dict(back.actions.action_regions) == {a: A.ACTION_REGION[a] for a in A.ACTIONS}
    assert back.actions.opposites == {a: b for a, b in A.OPPOSITE_ACTION.items() if a in A.ACTIONS}
    vals = action_values(back, np.zeros((2, back.n_modes)))
    assert vals.shape == (2, 10)


def test_the_documented_example_loads() -> None:
    ex = A.read_actions_file(ROOT / "docs" / "examples" / "left_mouth_corner_pull.actions.json")
    assert ex.names[0] == USER and ex.get(USER).region == tuple(LEFT_CORNER)
    for scheme in ("facemap77", "ibug68"):
        assert resolve_action_regions(A.DEFAULT_SET.plus(ex), load_scheme(scheme))[f"{USER}_points"] == LEFT_CORNER
