"""The Linux platform zip installs into Blender (the bpy module) with no network, and its Track operator bakes
what ``facemap fit`` then ``facemap keyframe`` bake; a failed or cancelled track leaves the scene as it was.

Blender runs in a subprocess that sees only bpy and numpy (``python -S`` with a folder of links): scipy and
OpenCV come from the zip's wheels, facemap_core from its vendored copy. The wheels are fetched at set-up time
(``make test`` runs ``scripts/build_addon.py --wheels build/wheels --fetch --fetch-only --platform linux-x64``);
without them these tests skip.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA, TEST_IDENTITY, needs_real_data

ROOT = Path(__file__).resolve().parents[1]
WHEELS = ROOT / "build" / "wheels"
pytestmark = [
    pytest.mark.blender, pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs the bpy module"),
    pytest.mark.skipif(len(list((WHEELS / "linux-x64").glob("*.whl"))) < 2,
                       reason=f"no Linux wheels in {WHEELS}: run `make test` (its set-up fetches them) or "
                              "scripts/build_addon.py --wheels build/wheels --fetch --fetch-only --platform linux-x64"),
]
FACEMAP = [sys.executable, "-m", "facemap_core.cli"]

IN_BLENDER = r"""
import importlib, json, sys, threading, time
from pathlib import Path
import bpy
zip_path, model, video, noise, out_dir, cli_blend = sys.argv[1:7]
out_dir = Path(out_dir)
bpy.ops.wm.read_factory_settings(use_empty=True)
assert bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                enable_on_install=True) == {"FINISHED"}
import cv2, scipy
ext = "bl_ext.user_default.facemap"
capture = importlib.import_module(ext + ".capture")
tracking = capture.core("fit.tracking")
scene_mod = importlib.import_module(ext + ".scene")
bake = importlib.import_module(ext + ".bake")
res = {"cv2": cv2.__file__, "scipy": scipy.__file__, "core": tracking.__name__}

def head():  # the scene facemap keyframe makes for a take at 25 fps (open_scene, less its factory reset)
    obj = scene_mod.make_default_head(scene_mod.DEFAULT_HEAD_NAME)
    scene_mod.set_scene_fps(bpy.context.scene, 25.0)
    bpy.context.view_layer.objects.active = obj
    return obj

def state(obj):
    key = obj.data.shape_keys
    ad = key.animation_data
    s = obj.facemap
    return {"action": ad.action.name if ad and ad.action else None, "actions": sorted(a.name for a in bpy.data.actions),
            "filepath": s.filepath, "mapping": len(s.mapping), "take": s.take_name}

# 1. a take the model cannot fit: an error in the status and the report, nothing changed
obj = head()
before = state(obj)
try:
    bpy.ops.facemap.track(video=noise, model=model, output=str(out_dir / "noise.csv"))
    res["fail_raised"] = ""
except RuntimeError as e:
    res["fail_raised"] = str(e)
res["fail_status"] = obj.facemap.status
res["fail_same"] = state(obj) == before
res["fail_files"] = sorted(p.name for p in out_dir.glob("noise*"))

# 2. cancelled (from another thread, as Esc does in the modal path): nothing baked, no file
def cancel_soon():
    while (job := capture.running_job()) is None or job.frames < 3:
        time.sleep(0.01)
    job.cancel()
threading.Thread(target=cancel_soon, daemon=True).start()
res["cancel_ret"] = sorted(bpy.ops.facemap.track(video=video, model=model, output=str(out_dir / "cancel.csv")))
res["cancel_status"] = obj.facemap.status
res["cancel_same"] = state(obj) == before
res["cancel_files"] = sorted(p.name for p in out_dir.glob("cancel*"))

# 3. tracked and baked with the panel's mapping
bpy.ops.facemap.auto_map()
res["ret"] = sorted(bpy.ops.facemap.track(video=video, model=model, output=str(out_dir / "blender.csv")))
res["status"] = obj.facemap.status
res["files"] = sorted(p.name for p in out_dir.glob("blender*"))
frames, w = bake.read_baked_weights(obj)
res["blender"] = {"frames": frames.tolist(), "keys": {k: v.tolist() for k, v in w.items()}}
bpy.ops.facemap.show_fit()
img = bpy.data.images[capture.FIT_IMAGE]
res["fit_image"] = list(img.size)
if cli_blend.endswith(".json"):  # curves read from a .blend that this Blender version cannot open
    res["cli"] = json.loads(Path(cli_blend).read_text())
else:
    bpy.ops.wm.open_mainfile(filepath=cli_blend)
    frames, w = bake.read_baked_weights(bpy.data.objects[scene_mod.DEFAULT_HEAD_NAME])
    res["cli"] = {"frames": frames.tolist(), "keys": {k: v.tolist() for k, v in w.items()}}
print("RESULT " + json.dumps(res))
"""

#: The curves of ``facemap keyframe``'s .blend, read with this repository's add-on and bpy (for other versions).
READ_CLI_CURVES = r"""
import json, sys
import bpy
from blender_addon import bake, scene
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
frames, w = bake.read_baked_weights(bpy.data.objects[scene.DEFAULT_HEAD_NAME])
open(sys.argv[2], "w").write(json.dumps({"frames": frames.tolist(), "keys": {k: v.tolist() for k, v in w.items()}}))
"""


def only_bpy_and_numpy(d: Path) -> Path:
    """A folder holding links to bpy and numpy only: Blender's own Python has those and nothing else we use."""
    import bpy  # noqa: F401 (located, not used)
    import numpy

    site = Path(numpy.__file__).resolve().parents[1]
    d.mkdir()
    for name in ("bpy", "numpy", "numpy.libs"):
        if (site / name).exists():
            (d / name).symlink_to(site / name)
    return d


@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_addon.py"), "--wheels", str(WHEELS),
                        "--platform", "linux-x64", "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "accepted by blender_ext.py validate" in r.stdout
    (z,) = out.glob("facemap-*-linux_x64.zip")
    return z


#: Other Pythons with a bpy module to install the zip into, e.g. a venv with bpy==4.2.0 (``FACEMAP_BPY_PYTHONS``,
#: separated by ``:``); their venvs must hold bpy and its own dependencies only.
OTHER_BPY = [p for p in os.environ.get("FACEMAP_BPY_PYTHONS", "").split(":") if p]


@pytest.mark.parametrize("blender_python", [None, *OTHER_BPY], ids=["this-bpy", *OTHER_BPY])
def test_track_operator_bakes_what_the_cli_chain_bakes(linux_zip: Path, action_model_path: Path,
                                                         tmp_path: Path, blender_python: str | None) -> None:
    from facemap_core.io.video import VideoWriter
    from facemap_core.synth import make_take, write_take

    write_take(make_take(TEST_IDENTITY, "performance", n_frames=30), tmp_path / "take")
    video = tmp_path / "take" / "video.mp4"
    noise = tmp_path / "noise.mp4"  # no face at all: the model cannot fit it
    rng = np.random.default_rng(0)
    with VideoWriter(noise, 25.0, (256, 256)) as w:
        for _ in range(10):
            w.write(rng.integers(0, 256, (256, 256, 3), dtype=np.uint8))
    for args in (["fit", action_model_path, video, "-o", tmp_path / "cli.csv"],
                 ["keyframe", tmp_path / "cli.csv", "-o", tmp_path / "cli.blend"]):
        r = subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    out = tmp_path / "blender_out"
    out.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(HOME=str(tmp_path / "home"), PYTHONNOUSERSITE="1")
    if blender_python is None:
        env["PYTHONPATH"] = str(only_bpy_and_numpy(tmp_path / "site"))
        cmd = [sys.executable, "-S", "-s"]
    else:  # its own venv: bpy and numpy, no scipy or OpenCV; a .blend saved by 5.0 does not open in 4.2
        cmd = [blender_python, "-s"]
        r = subprocess.run([sys.executable, "-c", READ_CLI_CURVES, str(tmp_path / "cli.blend"),
                            str(tmp_path / "cli.json")], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0, r.stderr[-3000:]
    r = subprocess.run([*cmd, "-c", IN_BLENDER, str(linux_zip), str(action_model_path),
                        str(video), str(noise), str(out),
                        str(tmp_path / ("cli.blend" if blender_python is None else "cli.json"))],
                       capture_output=True, text=True, env=env, cwd=tmp_path)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert r.returncode == 0 and lines, r.stdout[-3000:] + r.stderr[-3000:]
    res = json.loads(lines[-1][len("RESULT "):])

    local = str(tmp_path / "home")  # scipy and OpenCV from the zip's wheels, the core from its vendored copy
    assert res["cv2"].startswith(local) and res["scipy"].startswith(local), (res["cv2"], res["scipy"])
    assert res["core"] == "bl_ext.user_default.facemap._vendor.facemap_core.fit.tracking"

    assert "no face found" in res["fail_raised"], res["fail_raised"]
    assert res["fail_status"].startswith("Track failed:") and "no face found" in res["fail_status"]
    assert res["fail_same"] and res["fail_files"] == []

    assert res["cancel_ret"] == ["CANCELLED"] and res["cancel_status"].startswith("Track cancelled after")
    assert res["cancel_same"] and res["cancel_files"] == []

    assert res["ret"] == ["FINISHED"], res["status"]
    assert res["files"] == ["blender.csv", "blender.landmarks.csv"]
    assert (out / "blender.csv").read_text() == (tmp_path / "cli.csv").read_text()  # facemap fit's own file
    b, c = res["blender"], res["cli"]
    assert b["frames"] == c["frames"] and len(b["frames"]) == 30
    assert sorted(b["keys"]) == sorted(c["keys"]) and b["keys"]
    moved = 0.0
    for k in c["keys"]:
        np.testing.assert_allclose(b["keys"][k], c["keys"][k], rtol=0, atol=1e-6, err_msg=k)
        moved = max(moved, float(np.ptp(c["keys"][k])))
    assert moved > 0.05  # the take moves the face: the curves are not flat
    assert res["fit_image"] == [256, 256]


#: Every baked F-curve of an object, (data path, index) -> [[frame, value], ...]: shape keys and the head.
CURVES = r"""
def curves(obj, bake):
    out = {}
    for owner in (obj.data.shape_keys, obj):
        if owner.animation_data is not None and owner.animation_data.action is not None:
            for fc in bake._action_fcurves(owner):
                out[f"{fc.data_path}[{fc.array_index}]"] = [list(k.co) for k in fc.keyframe_points]
    return out
"""

#: The Track operator on a real clip, in the installed zip: its baked curves.
REAL_TRACK = CURVES + r"""
import importlib, json, sys
import bpy
zip_path, model, video, out_csv = sys.argv[1:5]
bpy.ops.wm.read_factory_settings(use_empty=True)
assert bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                enable_on_install=True) == {"FINISHED"}
ext = "bl_ext.user_default.facemap"
scene_mod = importlib.import_module(ext + ".scene")
bake = importlib.import_module(ext + ".bake")
obj = scene_mod.make_default_head(scene_mod.DEFAULT_HEAD_NAME)  # the scene facemap keyframe makes, at 25 fps
scene_mod.set_scene_fps(bpy.context.scene, 25.0)
bpy.context.view_layer.objects.active = obj
bpy.ops.facemap.auto_map()
res = {"ret": sorted(bpy.ops.facemap.track(video=video, model=model, output=out_csv)), "status": obj.facemap.status,
       "blender": curves(obj, bake)}
print("RESULT " + json.dumps(res))
"""

#: facemap keyframe's .blend, its curves read with this repository's add-on and bpy (a 4.2 bpy cannot open it).
READ_CLI_ALL_CURVES = CURVES + r"""
import json, sys
import bpy
from blender_addon import bake, scene
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
open(sys.argv[2], "w").write(json.dumps(curves(bpy.data.objects[scene.DEFAULT_HEAD_NAME], bake)))
"""


@pytest.fixture(scope="module")
def real_cli_bake(person_c_model: dict, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """What the CLI chain bakes of person_c_take1 with conftest's ``person_c_model`` (the first half of its
    reference landmarks, every 2nd frame, proposed labels): ``facemap fit`` of the whole clip, then ``facemap
    keyframe``, and every curve of that .blend (read with this repository's add-on and bpy)."""
    d = tmp_path_factory.mktemp("real_cli_bake")
    for args in (["fit", person_c_model["model"], SHARED_DATA / "person_c_take1.mp4", "-o", d / "cli.csv"],
                 ["keyframe", d / "cli.csv", "-o", d / "cli.blend"]):
        r = subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-c", READ_CLI_ALL_CURVES, str(d / "cli.blend"), str(d / "cli.json")],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    return {"model": person_c_model["model"], "csv": d / "cli.csv", "curves": json.loads((d / "cli.json").read_text())}


@pytest.mark.realdata
@needs_real_data
@pytest.mark.parametrize("blender_python", [None, *OTHER_BPY], ids=["this-bpy", *OTHER_BPY])
def test_track_operator_on_real_footage_bakes_what_the_cli_chain_bakes(linux_zip: Path, real_cli_bake: dict,
                                                                       tmp_path: Path,
                                                                       blender_python: str | None) -> None:
    """person_c_take1 with a model of person C (conftest's ``person_c_model``: the recipe of test_headpose's
    real test), tracked by the installed zip's Track operator: the trajectories file is facemap fit's and every
    baked curve facemap keyframe's, to 1e-6."""
    video, model = SHARED_DATA / "person_c_take1.mp4", real_cli_bake["model"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(HOME=str(tmp_path / "home"), PYTHONNOUSERSITE="1")
    if blender_python is None:
        env["PYTHONPATH"] = str(only_bpy_and_numpy(tmp_path / "site"))
        cmd = [sys.executable, "-S", "-s"]
    else:  # its own venv (e.g. bpy 4.2): bpy and numpy, no scipy or OpenCV
        cmd = [blender_python, "-s"]
    r = subprocess.run([*cmd, "-c", REAL_TRACK, str(linux_zip), str(model), str(video), str(tmp_path / "blender.csv")],
                       capture_output=True, text=True, env=env, cwd=tmp_path)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert r.returncode == 0 and lines, r.stdout[-3000:] + r.stderr[-3000:]
    res = json.loads(lines[-1][len("RESULT "):])
    res["cli"] = real_cli_bake["curves"]

    assert res["ret"] == ["FINISHED"], res["status"]
    assert (tmp_path / "blender.csv").read_text() == real_cli_bake["csv"].read_text()
    b, c = res["blender"], res["cli"]
    assert sorted(b) == sorted(c)
    assert any(k.startswith("rotation_euler") for k in c) and any(k.startswith("key_blocks") for k in c)
    moved = 0.0
    for k, keys in c.items():
        got, want = np.array(b[k]), np.array(keys)
        assert got.shape == want.shape and len(want) > 300, k
        np.testing.assert_array_equal(got[:, 0], want[:, 0], err_msg=k)  # the same frames keyed
        np.testing.assert_allclose(got[:, 1], want[:, 1], rtol=0, atol=1e-6, err_msg=k)
        moved = max(moved, float(np.ptp(want[:, 1])))
    assert moved > 0.05  # the real face moves the curves
