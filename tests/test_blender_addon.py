"""The Blender add-on with the bpy module, headless: register, bake, Eq. 1 through the depsgraph, bad input,
the production-style ARKit head, Workbench renders, and the `facemap keyframe` / `facemap export` commands."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import struct
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # the repository's blender_addon package, whatever the venv's install says
    sys.path.insert(0, str(ROOT))

from bpy_scene import addon, fresh  # noqa: E402, F401

from blender_addon import bake as fm_bake  # noqa: E402
from blender_addon import headless as fm  # noqa: E402
from facemap_core.actions import ACTIONS, OPPOSITE_ACTION  # noqa: E402
from facemap_core.cli.main import main as cli_main  # noqa: E402
from facemap_core.errors import FaceMapError  # noqa: E402
from facemap_core.io.trajectories import Trajectories, write_trajectories  # noqa: E402
from facemap_core.targets import head as core_head  # noqa: E402
from facemap_core.targets import mapping as M  # noqa: E402

pytestmark = pytest.mark.blender


# --------------------------------------------------------------------------- fixtures and helpers


def smooth_values(n: int, seed: int = 0) -> np.ndarray:
    """Smooth curves in [-1, 1] for the 10 actions."""
    t = np.arange(n) / 25.0
    rng = np.random.default_rng(seed)
    cols = []
    for i in range(10):
        f1, f2 = rng.uniform(0.1, 0.6, 2)
        cols.append(0.7 * np.sin(2 * np.pi * f1 * t + i) + 0.3 * np.sin(2 * np.pi * f2 * t + 2 * i))
    return np.clip(np.stack(cols, axis=1), -1, 1)


def write_take(path: Path, n: int = 60, seed: int = 0, fps: float = 25.0, values: np.ndarray | None = None) -> Path:
    vals = smooth_values(n, seed) if values is None else values
    frames = np.arange(len(vals))
    write_trajectories(path, Trajectories(frames, frames / fps, vals, ACTIONS, fps))
    return path


def fcurves_of(key: bpy.types.Key) -> list:
    ad = key.animation_data
    from bpy_extras import anim_utils

    bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
    return list(bag.fcurves)


def state() -> dict:
    """Everything a bake could touch, to check that bad input leaves it alone."""
    sc = bpy.context.scene
    out: dict = {"actions": sorted((a.name, a.use_fake_user, a.users) for a in bpy.data.actions),
                 "objects": sorted(o.name for o in bpy.data.objects), "range": (sc.frame_start, sc.frame_end)}
    for o in bpy.data.objects:
        if o.type == "MESH" and o.data.shape_keys is not None:
            k = o.data.shape_keys
            ad = k.animation_data
            out[o.name] = ([(kb.name, round(kb.value, 7), kb.slider_min, kb.slider_max) for kb in k.key_blocks],
                           ad.action.name if ad and ad.action else None,
                           [(t.name, [s.name for s in t.strips]) for t in ad.nla_tracks] if ad else [])
        if o.type == "MESH":
            s = o.facemap
            out[o.name + ".facemap"] = (s.filepath, s.status, len(s.mapping), s.traj_info)
    return out


def eq1_check(obj: bpy.types.Object, frames: list[float]) -> float:
    """Largest |evaluated - Eq. 1| over ``frames``, with weights read from the baked F-curves."""
    basis, targets = fm.key_block_coords(obj)
    names = list(targets)
    fcs = {fc.data_path: fc for fc in fcurves_of(obj.data.shape_keys)}
    worst = 0.0
    for f in frames:
        w = np.array([fcs[f'key_blocks["{n}"].value'].evaluate(f) if f'key_blocks["{n}"].value' in fcs else
                      obj.data.shape_keys.key_blocks[n].value for n in names])
        expected = M.eq1_blend(basis, np.stack([targets[n] for n in names]), w)
        got = fm.evaluated_vertices(obj, f)
        worst = max(worst, float(np.abs(got - expected).max()))
    return worst


def file_hash(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


# --------------------------------------------------------------------------- registration and the panel


def test_register_adds_operators_properties_and_panel() -> None:
    for op in ("load_trajectories", "auto_map", "mapping_add", "mapping_remove", "load_preset", "save_preset",
               "bake", "clear"):
        assert hasattr(bpy.ops.facemap, op), op
    assert hasattr(bpy.types.Object, "facemap")
    assert bpy.types.VIEW3D_PT_facemap.bl_category == "FaceMap"
    assert bpy.types.VIEW3D_PT_facemap.bl_region_type == "UI"
    from blender_addon import operators

    for cls in operators.CLASSES:
        if cls.bl_idname != "facemap.save_preset":
            assert {"REGISTER", "UNDO"} <= cls.bl_options, cls.bl_idname


class _FakeLayout:
    """Records panel drawing and checks that every drawn property exists."""

    def __init__(self, log: list) -> None:
        self.log = log
        self.scale_y = 1.0
        self.active = True

    def _child(self, *a: object, **k: object) -> _FakeLayout:
        return _FakeLayout(self.log)

    row = column = box = split = _child

    def prop(self, data: object, name: str, **k: object) -> None:
        assert name in data.bl_rna.properties, name
        self.log.append(("prop", name))

    def prop_search(self, data: object, name: str, sdata: object, sname: str, **k: object) -> None:
        assert name in data.bl_rna.properties and sname in sdata.bl_rna.properties
        self.log.append(("prop_search", name))

    def operator(self, idname: str, **k: object) -> None:
        mod, op = idname.split(".")
        assert hasattr(getattr(bpy.ops, mod), op), idname
        self.log.append(("operator", idname))

    def label(self, text: str = "", **k: object) -> None:
        self.log.append(("label", text))

    def template_list(self, *a: object, **k: object) -> None:
        self.log.append(("template_list", a[0]))


def test_panel_draws_for_the_active_mesh(tmp_path: Path) -> None:
    obj = fm.make_default_head()
    fm.bake_trajectories(obj, write_take(tmp_path / "t.csv", 30))
    obj.facemap.mapping.add().shape_key = "smile"
    log: list = []
    ctx = SimpleNamespace(object=obj, scene=bpy.context.scene, region=None)
    bpy.types.VIEW3D_PT_facemap.draw(SimpleNamespace(layout=_FakeLayout(log)), ctx)
    from blender_addon.panel import FACEMAP_UL_mapping

    FACEMAP_UL_mapping.draw_item(None, ctx, _FakeLayout(log), obj.facemap, obj.facemap.mapping[0], 0, None, "", 0)
    ops = {x[1] for x in log if x[0] == "operator"}
    assert {"facemap.bake", "facemap.clear", "facemap.auto_map", "facemap.load_preset", "facemap.save_preset",
            "facemap.load_trajectories"} <= ops
    props = {x[1] for x in log if x[0] in ("prop", "prop_search")}
    assert {"filepath", "sign_mode", "neutral", "start_frame", "retime", "gain", "offset", "clamp_min", "clamp_max",
            "shape_key", "side"} <= props
    assert any(x[0] == "label" and "Baked: FaceMap_t" in x[1] for x in log)


# --------------------------------------------------------------------------- baking


def test_bake_writes_one_action_on_the_key_datablock(tmp_path: Path) -> None:
    obj = fm.make_default_head()
    traj_path = write_take(tmp_path / "take1.csv", 80)
    bpy.context.scene.render.fps = 25
    result = fm.bake_trajectories(obj, traj_path)
    key = obj.data.shape_keys
    act = key.animation_data.action
    assert act.name == "FaceMap_take1" == result.action_name
    assert obj.animation_data is None  # nothing on the object itself
    assert key.animation_data.action_slot.target_id_type == "KEY"
    fcs = fcurves_of(key)
    assert sorted(fc.data_path for fc in fcs) == sorted(f'key_blocks["{a}"].value' for a in ACTIONS)
    frames, weights = M.compute_weights(fm.load_trajectories(traj_path), M.auto_match(ACTIONS), scene_fps=25.0)
    for fc in fcs:
        name = fc.data_path.split('"')[1]
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        np.testing.assert_array_equal(co[0::2], frames.astype(np.float32))
        np.testing.assert_array_equal(co[1::2], weights[name].astype(np.float32))
        assert fc.keyframe_points[3].interpolation == "LINEAR"
    assert (bpy.context.scene.frame_start, bpy.context.scene.frame_end) == (1, 80)
    # read back through the API used for the export CSV
    f2, w2 = fm.read_baked_weights(obj)
    np.testing.assert_allclose(w2["smile"], weights["smile"], atol=1e-7)


def test_retime_and_start_frame_in_blender(tmp_path: Path) -> None:
    obj = fm.make_default_head()
    bpy.context.scene.render.fps = 30
    p = write_take(tmp_path / "t.csv", 51)  # 2 s at 25 fps
    res = fm.bake_trajectories(obj, p, timing=M.Timing(start_frame=101, retime=True))
    assert res.n_frames == 61 and res.frame_range == (101.0, 161.0)
    res = fm.bake_trajectories(obj, p, timing=M.Timing(start_frame=1, retime=False), take_name="raw")
    assert res.n_frames == 51


def test_rebake_keeps_previous_animation_and_clear_restores_it(tmp_path: Path) -> None:
    obj = fm.make_default_head()
    key = obj.data.shape_keys
    kb = key.key_blocks["smile"]
    kb.value = 0.25
    kb.keyframe_insert("value", frame=1)
    user_action = key.animation_data.action
    p = write_take(tmp_path / "take.csv", 40)

    r1 = fm.bake_trajectories(obj, p)
    assert "stashed on the muted NLA track '[Action Stash]'" in r1.message and user_action.name in r1.message
    assert user_action.use_fake_user and key.animation_data.action.name == "FaceMap_take"
    track = key.animation_data.nla_tracks["[Action Stash]"]
    assert track.mute and track.strips[0].action == user_action

    r2 = fm.bake_trajectories(obj, p)  # the same take again: the first bake is renamed, not overwritten
    assert "kept as 'FaceMap_take.prev'" in r2.message
    assert bpy.data.actions["FaceMap_take.prev"].use_fake_user
    assert key.animation_data.action.name == "FaceMap_take"
    assert {a.name for a in bpy.data.actions} == {user_action.name, "FaceMap_take", "FaceMap_take.prev"}

    msg = fm.clear_bake(obj)
    assert "Restored the previous action 'FaceMap_take'" in msg
    assert key.animation_data.action.name == "FaceMap_take" and "FaceMap_take.prev" not in bpy.data.actions
    msg = fm.clear_bake(obj)
    assert f"Restored the previous action '{user_action.name}'" in msg
    assert key.animation_data.action == user_action and len(key.animation_data.nla_tracks) == 0
    bpy.context.scene.frame_set(1)
    assert abs(key.key_blocks["smile"].value - 0.25) < 1e-6
    with pytest.raises(FaceMapError, match="no FaceMap bake"):
        fm.clear_bake(obj)


def test_operators_end_to_end(tmp_path: Path) -> None:
    obj = fm.make_default_head(arkit=True)
    p = write_take(tmp_path / "perf.csv", 30)
    preset = tmp_path / "preset.json"
    with bpy.context.temp_override(object=obj, active_object=obj):
        assert bpy.ops.facemap.load_trajectories(filepath=str(p)) == {"FINISHED"}
        s = obj.facemap
        assert s.traj_info.startswith("30 frames") and len(s.mapping) > 0  # auto-mapped on load
        s.mapping.clear()
        assert bpy.ops.facemap.auto_map() == {"FINISHED"}
        smile_rows = [it for it in s.mapping if it.action == "smile"]
        assert sorted(it.shape_key for it in smile_rows) == ["mouthSmile_L", "mouthSmile_R"]
        smile_rows[0].gain = 1.5
        smile_rows[0].clamp_max = 1.2
        s.start_frame = 5
        assert bpy.ops.facemap.save_preset(filepath=str(preset)) == {"FINISHED"}
        s.mapping.clear()
        assert bpy.ops.facemap.load_preset(filepath=str(preset)) == {"FINISHED"}
        assert len(s.mapping) > 0 and s.start_frame == 5
        assert bpy.ops.facemap.bake() == {"FINISHED"}
        assert "Baked" in s.status and s.status.endswith(".")
        kb = obj.data.shape_keys.key_blocks[smile_rows[0].shape_key]
        # gain 1.5 takes this take's smile (0.77-0.9) past 1, up to the row's clamp of 1.2; the key's slider is
        # opened so that Blender does not cut the weights back to 1
        baked = fm.read_baked_weights(obj)[1][kb.name]
        assert baked.min() > 1.0 and baked.max() == pytest.approx(1.2, abs=1e-6)
        assert kb.slider_max >= baked.max() - 1e-6
        bpy.context.scene.frame_set(10)
        assert kb.value > 1.0  # the evaluated weight, too
        assert bpy.context.scene.frame_start == 5
        assert bpy.ops.facemap.clear() == {"FINISHED"}
        assert obj.data.shape_keys.animation_data.action is None


def test_progress_callback_and_bulk_bake() -> None:
    """10 keys x 100k frames, baked in bulk with progress per key, read back as given (speed: bench_keyframe.py)."""
    me = bpy.data.meshes.new("bench")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("bench", me)
    bpy.context.scene.collection.objects.link(obj)
    obj.shape_key_add(name="Basis")
    names = [f"k{i}" for i in range(10)]
    for n in names:
        obj.shape_key_add(name=n, from_mix=False)
    n = 100_000
    frames = np.arange(1, n + 1, dtype=np.float64)
    weights = {k: 0.5 + 0.5 * np.sin(frames / (10 + i)) for i, k in enumerate(names)}
    calls: list = []
    for rep in range(2):  # the second bake replaces the first as the key's action
        fm_bake.bake_weights(obj, frames, weights, f"bench{rep}", progress=lambda i, t: calls.append((i, t)))
    assert calls == [(i, 10) for i in range(1, 11)] * 2
    got_frames, got = fm.read_baked_weights(obj)
    assert obj.data.shape_keys.animation_data.action.name.endswith("bench1")
    np.testing.assert_array_equal(got_frames, frames)
    assert sorted(got) == sorted(names)
    for k in names:
        np.testing.assert_allclose(got[k], weights[k], rtol=0, atol=1e-6, err_msg=k)


def test_a_weight_on_a_hundredth_is_baked_whole_and_not_called_clipped() -> None:
    """The slider range opens to the weights' hundredths: a key there (1.03, -0.35) is not clipped, and the bake
    says nothing of clipping (the keys and the slider range are both float32)."""
    me = bpy.data.meshes.new("tri")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("tri", me)
    bpy.context.scene.collection.objects.link(obj)
    obj.shape_key_add(name="Basis")
    obj.shape_key_add(name="k", from_mix=False)
    weights = np.array([0.0, 1.03, -0.35])
    res = fm_bake.bake_weights(obj, np.array([1.0, 2.0, 3.0]), {"k": weights}, "hundredths")
    assert not any("clip" in n for n in res.notes) and "clip" not in res.message, res.message
    kb = obj.data.shape_keys.key_blocks["k"]
    for frame, w in zip((1, 2, 3), weights):
        bpy.context.scene.frame_set(frame)
        assert kb.value == pytest.approx(float(np.float32(w)), abs=0), frame  # the key's own value, whole


def _head_take(path: Path, n: int = 40) -> Path:
    """A take with the head pose columns (as `facemap fit` writes them) and a lost stretch."""
    vals = smooth_values(n, seed=4)
    vals[12:16] = np.nan
    t = np.arange(n) / 25.0
    extra = {"head_roll": 4 * np.sin(t), "head_yaw": 9 * np.sin(2 * t), "head_pitch": -3 * np.cos(t)}
    extra["head_roll"][12:16] = np.nan
    write_trajectories(path, Trajectories(np.arange(n), t, vals, ACTIONS, 25.0, extra))
    return path


def _curves(obj: bpy.types.Object) -> dict[str, list]:
    """Every baked key of ``obj``: its shape keys' and its head rotation's, by data path."""
    out = {}
    for owner in (obj.data.shape_keys, obj):
        for fc in fm_bake._action_fcurves(owner) if owner.animation_data and owner.animation_data.action else ():
            out[f"{fc.data_path}[{fc.array_index}]"] = [tuple(k.co) for k in fc.keyframe_points]
    return out


def test_bake_take_with_options_bakes_what_the_command_line_bakes(tmp_path: Path) -> None:
    """``bake_take`` with ``BakeOptions`` is the command line's bake: a preset's timing, overridden by the options
    (``--start-frame``, ``--lost``, ``--neutral-range``, ``--sign-mode``), then the head rotation."""
    from blender_addon.scene import open_scene

    take = _head_take(tmp_path / "take.csv")
    preset = tmp_path / "preset.json"
    m = M.auto_match(core_head.target_names(), "signed")
    m.entries[0] = M.MappingEntry(m.entries[0].action, m.entries[0].shape_key, gain=1.4, offset=0.05)
    m.timing = M.Timing(neutral="frame", neutral_frame=3, start_frame=20, retime=False, lost="neutral")
    M.save_mapping(preset, m)
    r = _run_cli(["keyframe", str(take), "-o", str(tmp_path / "cli.blend"), "--map", str(preset), "--start-frame",
                  "7", "--lost", "hold", "--neutral-range", "2:5", "--sign-mode", "positive", "--take", "opts"],
                 tmp_path)
    assert r.returncode == 0, r.stderr
    open_scene(None, fps=25.0)  # the scene facemap keyframe bakes into
    obj = bpy.data.objects[fm.DEFAULT_HEAD_NAME]
    options = fm.BakeOptions(mapping=str(preset), sign_mode="positive", start_frame=7, lost="hold",
                             neutral_range=(2, 5), take_name="opts")
    assert options.timing(m.timing) == M.Timing("range", 3, (2, 5), 7, False, "hold")
    result = fm.bake_take(obj, take, options)
    assert result.action_name == "FaceMap_opts" and result.frame_range[0] == 7.0
    assert result.mapping.sign_mode == "positive" and result.mapping.entries[0].gain == pytest.approx(1.4)
    assert "Keyed head rotation" in result.notes[-1]
    mine = _curves(obj)
    with fm.quiet_blender():
        bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "cli.blend"))
    cli = _curves(bpy.data.objects[fm.DEFAULT_HEAD_NAME])
    assert sorted(mine) == sorted(cli) and any(k.startswith("rotation_euler") for k in cli)
    for k in cli:
        assert mine[k] == cli[k], k


# --------------------------------------------------------------------------- Eq. 1 through the depsgraph


def test_evaluated_mesh_matches_eq1(tmp_path: Path) -> None:
    obj = fm.make_default_head()
    p = write_take(tmp_path / "t.csv", 50)
    m = M.auto_match(fm.shape_key_names(obj), "signed")
    # widen one key beyond [0, 1]: negative and >1 weights need slider_min/max opened up
    m.entries[0] = M.MappingEntry(m.entries[0].action, m.entries[0].shape_key, gain=1.8, offset=-0.4,
                                  clamp_min=-1.0, clamp_max=1.6)
    fm.bake_trajectories(obj, p, m)
    kb = obj.data.shape_keys.key_blocks[m.entries[0].shape_key]
    w = fm.read_baked_weights(obj)[1][kb.name]
    assert w.min() < 0 or w.max() > 1
    assert kb.slider_min <= w.min() and kb.slider_max >= w.max()
    assert eq1_check(obj, [1, 7, 13.5, 29, 48]) < 1e-5


# --------------------------------------------------------------------------- bad input


def _bad_cases(tmp_path: Path) -> dict[str, tuple[Path, object, str]]:
    good = write_take(tmp_path / "good.csv", 20)
    text = write_take(tmp_path / "text.csv", 20)  # a lost frame (NaN) bakes; text in a number field does not
    lines = text.read_text().splitlines()
    lines[8] = ",".join(c if i != 5 else "high" for i, c in enumerate(lines[8].split(",")))
    text.write_text("\n".join(lines) + "\n")
    wrong = tmp_path / "wrong.csv"
    wrong.write_text("frame,time_s,grin,smirk\n0,0.0,0.1,0.2\n1,0.04,0.2,0.3\n")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    bad_map = tmp_path / "bad_map.json"
    M.save_mapping(bad_map, M.Mapping([M.MappingEntry("smile", "smile"), M.MappingEntry("frown", "mouthFrown_X")]))
    return {
        "missing shape key": (good, bad_map, r"shape key\(s\) \['mouthFrown_X'\]"),
        "text in a number field": (text, None, r"text\.csv:9: not a number"),
        "wrong columns": (wrong, None, r"unknown column\(s\) \['grin', 'smirk'\]"),
        "empty file": (empty, None, "empty"),
    }


def _scene_with_bad_objects() -> bpy.types.Object:
    obj = fm.make_default_head()
    kb = obj.data.shape_keys.key_blocks["frown"]
    kb.value = 0.4
    kb.keyframe_insert("value", frame=3)
    me = bpy.data.meshes.new("Plain")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Plain", me))
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Empty", None))
    return obj


def test_bad_input_is_reported_and_changes_nothing(tmp_path: Path) -> None:
    obj = _scene_with_bad_objects()
    cases = _bad_cases(tmp_path)
    for label, (traj, mapping, match) in cases.items():
        before = state()
        with pytest.raises(FaceMapError, match=match):
            fm.bake_trajectories(obj, traj, mapping)
        assert state() == before, label
        # the same through the operator: self.report({'ERROR'}) raises RuntimeError in bpy.ops
        s = obj.facemap
        s.filepath = str(traj)
        if mapping is not None:
            from blender_addon.properties import settings_from_mapping

            settings_from_mapping(s, M.load_mapping(mapping))
        else:
            from blender_addon.properties import settings_from_mapping

            settings_from_mapping(s, M.auto_match(fm.shape_key_names(obj)))
        before = state()
        with bpy.context.temp_override(object=obj, active_object=obj), pytest.raises(RuntimeError, match=match):
            bpy.ops.facemap.bake()
        assert state() == before, label
        with bpy.context.temp_override(object=obj, active_object=obj), pytest.raises(RuntimeError):
            bpy.ops.facemap.load_trajectories(filepath=str(traj)) if mapping is None else bpy.ops.facemap.bake()
        assert state() == before, label
    good = cases["missing shape key"][0]
    for name, match in (("Plain", "has no shape keys"), ("Empty", "is not a mesh")):
        other = bpy.data.objects[name]
        before = state()
        with pytest.raises(FaceMapError, match=match):
            fm.bake_trajectories(other, good)
        assert state() == before, name
        with bpy.context.temp_override(object=other, active_object=other), pytest.raises(RuntimeError):
            bpy.ops.facemap.bake()  # "has no shape keys" report, or poll() fails for a non-mesh
        assert state() == before, name


def test_bad_input_on_the_command_line(tmp_path: Path, capfd: pytest.CaptureFixture) -> None:
    _scene_with_bad_objects()
    in_blend = tmp_path / "in.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(in_blend), copy=True)
    h0 = file_hash(in_blend)
    cases = {k: (t, m, rx, None) for k, (t, m, rx) in _bad_cases(tmp_path).items()}
    good = cases["missing shape key"][0]
    cases["no shape keys"] = (good, None, "has no shape keys", "Plain")
    cases["not a mesh"] = (good, None, "is not a mesh", "Empty")
    import re

    for label, (traj, mapping, match, obj_name) in cases.items():
        out = tmp_path / f"out_{label.replace(' ', '_')}.blend"
        argv = ["keyframe", str(traj), "--blend", str(in_blend), "--object", obj_name or "FaceMapHead", "-o", str(out)]
        if mapping is not None:
            argv += ["--map", str(mapping)]
        capfd.readouterr()
        rc = cli_main(argv)
        err = capfd.readouterr().err.strip().splitlines()
        assert rc == 2, label
        assert len(err) == 1 and err[0].startswith("facemap: error: ") and re.search(match, err[0]), (label, err)
        assert not out.exists(), label
        assert file_hash(in_blend) == h0, label
    # never overwrite without --force
    out = tmp_path / "exists.blend"
    out.write_bytes(b"precious")
    rc = cli_main(["keyframe", str(good), "-o", str(out)])
    assert rc == 2 and "pass --force" in capfd.readouterr().err and out.read_bytes() == b"precious"


# --------------------------------------------------------------------------- the production-style head


def test_dense_arkit_head_auto_maps_bakes_renders_and_matches_eq1(tmp_path: Path) -> None:
    obj = fm.make_default_head("ProdHead", arkit=True, dense=True, arkit_spelling="apple")
    assert 22_000 < len(obj.data.vertices) < 28_000
    m = fm.resolve_mapping(obj)  # auto-match by name, in the default signed mode
    assert m.sign_mode == "signed"
    got = {a: sorted(e.shape_key for e in m.entries if e.action == a and e.side == "positive") for a in ACTIONS}
    negative = {a: sorted(e.shape_key for e in m.entries if e.action == a and e.side == "negative")
                for a in ACTIONS}
    # a brow action's negative part drives its opposite's key; no other action has a negative-side row
    assert negative["left_brow_raise"] == ["browDownLeft"] and negative["right_brow_lower"] == ["browOuterUpRight"]
    assert all(not negative[a] for a in ACTIONS if a not in OPPOSITE_ACTION)
    assert got["smile"] == ["mouthSmileLeft", "mouthSmileRight"]
    assert got["frown"] == ["mouthFrownLeft", "mouthFrownRight"]
    assert got["nose_wrinkle"] == ["noseSneerLeft", "noseSneerRight"]
    assert got["left_brow_raise"] == ["browOuterUpLeft"] and got["right_brow_lower"] == ["browDownRight"]
    assert got["sad_forehead"] == ["browInnerUp"]
    assert not any(e.shape_key in ("cheekPuff", "mouthPucker") for e in m.entries)  # no FaceMap action
    assert [e.action for e in m.entries if e.shape_key == "jawOpen"] == ["jaw_open"]
    res = fm.bake_trajectories(obj, write_take(tmp_path / "prod.csv", 40, seed=3))
    assert res.n_frames > 0
    assert eq1_check(obj, [2, 17.25, 33]) < 1e-5
    paths = fm.render_frames(tmp_path / "frames", [10], obj=obj, resolution=(128, 128))
    assert paths[0].stat().st_size > 1000
    assert bpy.context.scene.camera is None  # the helper camera is gone again


def _pixels(path: Path) -> np.ndarray:
    img = bpy.data.images.load(str(path))
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    return px.reshape(h, w, 4)[::-1, :, :3]  # top row first


def test_workbench_render_changes_at_the_mouth_not_the_forehead(tmp_path: Path) -> None:
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    from facemap_core.targets import head as core_head

    obj = fm.make_default_head()
    vals = np.zeros((2, 10))
    vals[1, ACTIONS.index("smile")] = 1.0  # frame 1: neutral, frame 2: full smile
    bpy.context.scene.render.fps = 25
    fm.bake_trajectories(obj, write_take(tmp_path / "smile.csv", values=vals))
    scene = bpy.context.scene
    cam = fm.front_camera(obj, scene)
    scene.camera = cam
    size = 160
    a, b = fm.render_frames(tmp_path / "r", [1, 2], obj=obj, engine="WORKBENCH", resolution=(size, size))
    diff = np.abs(_pixels(a) - _pixels(b)).max(axis=2)

    lm = core_head.make_head().landmarks
    scene.render.resolution_x = scene.render.resolution_y = size  # as rendered (render_frames restores it)

    def box(points: list[np.ndarray], pad: int = 2) -> tuple[slice, slice]:
        uv = np.array([world_to_camera_view(scene, cam, obj.matrix_world @ Vector(p))[:2]
                       for p in points])
        cols = uv[:, 0] * size
        rows = (1 - uv[:, 1]) * size
        return (slice(int(rows.min()) - pad, int(np.ceil(rows.max())) + pad),
                slice(int(cols.min()) - pad, int(np.ceil(cols.max())) + pad))

    mouth = box([lm["mouth_left"], lm["mouth_right"], lm["mouth"] + [0, 0, 0.08], lm["mouth"] - [0, 0, 0.08]])
    fore = box([lm["forehead"] + [-0.25, 0, 0.12], lm["forehead"] + [0.25, 0, -0.08]], pad=0)
    assert diff[mouth].size > 200 and diff[fore].size > 200
    print(f"mouth box {mouth}: mean |diff| {diff[mouth].mean():.4f}; forehead box {fore}: max {diff[fore].max():.4f}")
    assert diff[mouth].mean() > 0.01 and diff[mouth].max() > 0.1
    assert diff[fore].max() < 1e-3
    bpy.data.objects.remove(cam)


def test_cycles_render_is_small_and_cleans_up(tmp_path: Path) -> None:
    obj = fm.make_default_head()
    n_objects, n_lights = len(bpy.data.objects), len(bpy.data.lights)
    engine = bpy.context.scene.render.engine
    (p,) = fm.render_frames(tmp_path, [1], obj=obj, engine="CYCLES", resolution=(48, 48), samples=1)
    px = _pixels(p)
    assert px.shape == (48, 48, 3) and px[20:30, 20:30].mean() > 0.05  # the lit face, not black
    assert len(bpy.data.objects) == n_objects and len(bpy.data.lights) == n_lights
    assert bpy.context.scene.render.engine == engine
    with pytest.raises(FaceMapError, match="unknown render engine"):
        fm.render_frames(tmp_path, [1], obj=obj, engine="POVRAY")


# --------------------------------------------------------------------------- the commands, end to end


def _run_cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), FACEMAP_PROGRESS="0")
    code = f"import sys; from facemap_core.cli.main import main; sys.exit(main({args!r}))"
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_cli_keyframe_end_to_end(tmp_path: Path) -> None:
    fm.make_default_head("Actor", arkit=True)
    in_blend = tmp_path / "in.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(in_blend), copy=True)
    h0 = file_hash(in_blend)
    traj = write_take(tmp_path / "perf.csv", 30)
    out = tmp_path / "out.blend"
    r = _run_cli(["keyframe", str(traj), "--blend", str(in_blend), "--object", "Actor", "-o", str(out),
                  "--render", str(tmp_path / "frames"), "--frames", "2:3", "--resolution", "96x96"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Baked" in r.stdout and "auto-matched" in r.stdout and "rendered 2 frame(s)" in r.stdout
    assert file_hash(in_blend) == h0
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == ["frame_0002.png", "frame_0003.png",
                                                                        "render.json"]
    info = json.loads((tmp_path / "frames" / "render.json").read_text())
    assert info["frames"] == [2, 3] and info["fps"] > 0 and info["frame_start"] >= 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp files left
    with fm.quiet_blender():
        bpy.ops.wm.open_mainfile(filepath=str(out))
    key = bpy.data.objects["Actor"].data.shape_keys
    assert key.animation_data.action.name == "FaceMap_perf"
    assert len(fcurves_of(key)) == 11
    r = _run_cli(["keyframe", str(traj), "--blend", str(in_blend), "--object", "Actor", "-o", str(out)], tmp_path)
    assert r.returncode == 2 and r.stderr.strip().startswith("facemap: error:") and "--force" in r.stderr
    r = _run_cli(["keyframe", str(traj), "-o", str(out), "--force", "--map", str(tmp_path / "none.json")], tmp_path)
    assert r.returncode == 2 and "no such mapping preset" in r.stderr


def _glb_json(path: Path) -> dict:
    data = path.read_bytes()
    magic, version, _ = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2
    n, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    return json.loads(data[20:20 + n])


def test_cli_export_end_to_end(tmp_path: Path) -> None:
    t1 = write_take(tmp_path / "takeA.csv", 30, seed=1)
    t2 = write_take(tmp_path / "takeB.json", 20, seed=2)
    bad = tmp_path / "broken.csv"
    bad.write_text("frame,time_s,smile\n0,0.0,nan\n")
    outdir = tmp_path / "out"
    r = _run_cli(["export", str(t1), str(bad), str(t2), "-o", str(outdir)], tmp_path)
    assert r.returncode == 1, r.stderr
    assert "2 of 3 take(s) exported" in r.stdout and "FAILED" in r.stdout
    table = r.stdout[r.stdout.index("take "):]
    assert "takeA" in table and "broken" in table and "takeB" in table
    for stem in ("takeA", "takeB"):
        for ext in (".blend", ".glb", ".fbx"):
            assert (outdir / f"{stem}{ext}").stat().st_size > 1000, (stem, ext)
        g = _glb_json(outdir / f"{stem}.glb")
        prim = g["meshes"][0]["primitives"][0]
        assert len(prim["targets"]) == len(core_head.target_names())  # the default head's 13
        anim = g["animations"][0]
        assert any(c["target"]["path"] == "weights" for c in anim["channels"])
        sampler = anim["samplers"][anim["channels"][0]["sampler"]]
        n_keys = g["accessors"][sampler["input"]]["count"]
        assert g["accessors"][sampler["output"]]["count"] == len(prim["targets"]) * n_keys
        csv_rows = (outdir / f"{stem}_weights.csv").read_text().strip().splitlines()
        assert csv_rows[0] == "frame," + ",".join(ACTIONS)
        assert len(csv_rows) - 1 == g["accessors"][sampler["input"]]["count"]  # one glTF key per baked frame
    # the CSV holds the baked weights: compare with the core's computation
    traj = fm.load_trajectories(t1)
    frames, weights = M.compute_weights(traj, M.auto_match(ACTIONS), scene_fps=traj.fps)  # a fresh scene: the take's rate
    data = np.loadtxt(outdir / "takeA_weights.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], frames)
    np.testing.assert_allclose(data[:, 1 + ACTIONS.index("smile")], weights["smile"], atol=2e-6)
    # the FBX carries the shape-key animation (Blender's importer reads it back)
    with fm.quiet_blender():
        bpy.ops.import_scene.fbx(filepath=str(outdir / "takeA.fbx"), anim_offset=0.0)
    obj = next(o for o in bpy.data.objects if o.type == "MESH")
    fcs = {fc.data_path: fc for fc in fcurves_of(obj.data.shape_keys)}
    fc = fcs['key_blocks["smile"].value']
    got = np.array([fc.evaluate(f) for f in frames])
    np.testing.assert_allclose(got, weights["smile"], atol=1e-3)


def test_build_addon_zip(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_addon.py"), "-o", str(tmp_path)],
                       capture_output=True, text=True, timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0, r.stderr
    assert "manifest valid" in r.stdout and "smoke test: imported from the zip" in r.stdout
    import zipfile

    names = zipfile.ZipFile(tmp_path / "facemap-0.1.0.zip").namelist()
    assert "blender_manifest.toml" in names and "_vendor/facemap_core/targets/mapping.py" in names
    assert not any("numpy" in n or n.endswith(".whl") for n in names)


def test_cli_handlers_are_registered() -> None:
    from facemap_core.cli import blender as cli_blender

    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    cli_blender.register(sub)
    a = p.parse_args(["keyframe", "t.csv", "-o", "o.blend", "--engine", "cycles", "--resolution", "64x48"])
    assert a.func is cli_blender.cmd_keyframe and a.engine == "CYCLES" and a.blend is None
    a = p.parse_args(["export", "a.csv", "b.csv", "-o", "dir"])
    assert a.func is cli_blender.cmd_export and a.trajs == ["a.csv", "b.csv"]
    help_text = sub.choices["keyframe"].format_help()
    assert "default head" in help_text


def test_load_and_bake_a_fit_output_with_lost_frames_and_absent_actions(tmp_path: Path) -> None:
    """The add-on's Load Trajectories and Bake take `facemap fit`'s NaN rows and columns (one lost-frame policy)."""
    obj = fm.make_default_head(arkit=True)
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 25, 1.0  # the take's rate: no retiming
    vals = smooth_values(40)
    vals[:, [ACTIONS.index(a) for a in ("sad_forehead", "nose_wrinkle")]] = np.nan  # actions the model lacks
    vals[10:14] = np.nan  # a short gap: bridged
    vals[20:36] = np.nan  # 0.64 s: held
    p = write_take(tmp_path / "fit_output.csv", values=vals)
    with bpy.context.temp_override(object=obj, active_object=obj):
        assert bpy.ops.facemap.load_trajectories(filepath=str(p)) == {"FINISHED"}
        s = obj.facemap
        assert "8 actions (2 without values)" in s.traj_info and "20 lost" in s.traj_info, s.traj_info
        assert s.lost == "auto"
        assert bpy.ops.facemap.bake() == {"FINISHED"}
        assert "no channel for them" in s.status and "20 of 40 frames are lost" in s.status
        frames, weights = fm.read_baked_weights(obj)
        take = frames - s.start_frame
        assert not np.isin(np.r_[10:14, 20:35], take).any() and 35 in take
        assert not any(k.startswith("noseSneer") for k in weights)
        s.lost = "neutral"
        assert bpy.ops.facemap.bake() == {"FINISHED"}
        frames, weights = fm.read_baked_weights(obj)
        assert len(frames) == 40 and np.allclose(weights["mouthSmile_L"][20:36], 0.0)


def test_load_and_bake_a_live_link_face_capture(tmp_path: Path) -> None:
    """An iPhone capture (Live Link Face CSV) loads in the panel and bakes onto ARKit-named keys by name."""
    from facemap_core.io.livelinkface import write_livelinkface

    obj = fm.make_default_head(arkit=True)
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 30, 1.0
    t = np.arange(60) / 30.0
    smile = np.clip(np.sin(t * 2), 0, 1)
    p = tmp_path / "capture.csv"
    write_livelinkface(p, t, {"MouthSmileLeft": smile, "MouthSmileRight": smile}, fps=30)
    with bpy.context.temp_override(object=obj, active_object=obj):
        assert bpy.ops.facemap.load_trajectories(filepath=str(p)) == {"FINISHED"}
        s = obj.facemap
        assert "Live Link Face: 2 of 52 shapes move" in s.traj_info, s.traj_info
        s.mapping.clear()  # no mapping table is needed for a capture: its columns name the keys
        assert bpy.ops.facemap.bake() == {"FINISHED"}
        frames, weights = fm.read_baked_weights(obj)
        assert len(frames) == 60 and np.allclose(weights["mouthSmile_L"], smile, atol=1e-4)
