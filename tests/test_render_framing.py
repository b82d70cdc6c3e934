"""`facemap keyframe --render`: the face framed on an opaque backdrop, frames past the bake said and left out,
and a user's .blend rendered with its own engine (targets/framing.py, blender_addon/scene.py, commands.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bpy_scene import addon, fresh  # noqa: E402, F401

from blender_addon import headless as fm  # noqa: E402
from facemap_core.actions import ACTIONS  # noqa: E402
from facemap_core.io.trajectories import Trajectories, write_trajectories  # noqa: E402
from facemap_core.targets import framing  # noqa: E402
from facemap_core.targets import head as core_head  # noqa: E402

pytestmark = pytest.mark.blender


def _take(path: Path, n: int, fps: float) -> Path:
    t = np.arange(n) / fps
    vals = np.clip(0.5 + 0.5 * np.sin(2 * np.pi * 0.5 * t[:, None] + np.arange(len(ACTIONS))[None]), 0, 1)
    write_trajectories(path, Trajectories(np.arange(n), t, vals, ACTIONS, fps))
    return path


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), FACEMAP_PROGRESS="0")
    code = f"import sys; from facemap_core.cli.main import main; sys.exit(main({args!r}))"
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def _read_png(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None, path
    return img


def test_face_box_is_the_front_of_what_the_keys_move() -> None:
    """On a box mesh whose keys move only a patch of its front, the framed box is that patch; with no key
    moving enough vertices, the whole mesh."""
    rng = np.random.default_rng(0)
    mesh = rng.uniform(-1, 1, (2000, 3))
    patch = (mesh[:, 1] < -0.5) & (np.abs(mesh[:, 0]) < 0.4) & (np.abs(mesh[:, 2]) < 0.3)
    behind = mesh[:, 1] > 0.8  # moved a little too, as a jaw moves the underside of the chin
    key = mesh.copy()
    key[patch, 2] += 0.05
    key[behind, 2] += 0.01
    lo, hi, face = framing.face_box(mesh, [key])
    assert face
    assert np.all(lo[[0, 2]] >= [-0.4, -0.3]) and np.all(hi[[0, 2]] <= [0.4, 0.3]) and hi[1] < 0.0
    lo, hi, face = framing.face_box(mesh, [mesh.copy()])
    assert not face and np.allclose(lo, mesh.min(axis=0)) and np.allclose(hi, mesh.max(axis=0))


def test_front_view_fits_the_box_in_wide_and_tall_frames() -> None:
    lo, hi = np.array([-1.0, -0.5, -2.0]), np.array([1.0, 0.5, 2.0])
    half = np.arctan(0.5 * 36 / 50)
    for aspect in (0.5, 1.0, 2.0):
        loc, dist = framing.front_view(lo, hi, half, aspect, margin=1.0)
        span = 2 * dist * np.tan(half)  # across the larger side
        w, h = (span, span / aspect) if aspect >= 1 else (span * aspect, span)
        assert w >= 2.0 - 1e-9 and h >= 4.0 - 1e-9 and (np.isclose(w, 2.0) or np.isclose(h, 4.0))
        assert np.allclose(loc[[0, 2]], 0.0) and np.isclose(loc[1], -0.5 - dist)


def test_the_default_render_shows_the_face_large_on_an_opaque_backdrop(tmp_path: Path) -> None:
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    take = _take(tmp_path / "take.csv", 10, 25.0)
    r = _cli(["keyframe", str(take), "-o", str(tmp_path / "head.blend"), "--render", str(tmp_path / "r"),
              "--frames", "1"], tmp_path)
    assert r.returncode == 0, r.stderr
    img = _read_png(tmp_path / "r" / "frame_0001.png")
    assert img.shape == (256, 256, 4) and img[..., 3].min() == 255  # opaque: no transparent background
    corner = img[:8, :8, :3].reshape(-1, 3).astype(float)
    assert corner.std(axis=0).max() < 2 and 80 < corner.mean() < 200  # a plain mid grey
    with fm.quiet_blender():
        bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "head.blend"))
    scene, obj = bpy.context.scene, bpy.data.objects[fm.DEFAULT_HEAD_NAME]
    lm = core_head.make_head().landmarks
    uv = np.array([world_to_camera_view(scene, scene.camera, obj.matrix_world @ Vector(lm[k]))[:2]
                   for k in ("left_brow", "right_brow", "chin", "mouth_left", "mouth_right")])
    assert np.all((uv > 0) & (uv < 1))  # the whole face is in the frame
    assert uv[:, 1].max() - uv[:, 1].min() > 0.5  # brows to chin: over half the frame's height


def test_frames_past_a_retimed_bake_are_said_and_left_out(tmp_path: Path) -> None:
    fm.make_default_head("Actor")
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 24, 1.0
    blend = tmp_path / "user24.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    take = _take(tmp_path / "take30.csv", 60, 30.0)  # 2 s: scene frames 1-48 at 24 fps
    out = tmp_path / "out.blend"
    r = _cli(["keyframe", str(take), "--blend", str(blend), "--object", "Actor", "-o", str(out), "--render",
              str(tmp_path / "r"), "--frames", "1:60:10", "--resolution", "48x48"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "past the bake" in r.stderr and "retimed to the scene's 24 fps" in r.stderr
    assert sorted(p.name for p in (tmp_path / "r").glob("*.png")) == [f"frame_{f:04d}.png" for f in (1, 11, 21, 31,
                                                                                                        41)]
    assert "rendered 5 frame(s)" in r.stdout
    r = _cli(["keyframe", str(take), "--blend", str(blend), "--object", "Actor", "-o", str(out), "--force",
              "--render", str(tmp_path / "r2"), "--frames", "50:60"], tmp_path)
    assert r.returncode == 2 and "outside the bake" in r.stderr and "scene frames 1-" in r.stderr


def test_a_users_blend_renders_with_its_own_engine(tmp_path: Path) -> None:
    take = _take(tmp_path / "take.csv", 5, 25.0)
    for engine, expect, note in (("CYCLES", "CYCLES", False), ("EEVEE", "WORKBENCH", True)):
        with fm.quiet_blender():
            bpy.ops.wm.read_factory_settings(use_empty=True)
        fm.make_default_head("Actor")
        scene = bpy.context.scene
        scene.render.fps = 25
        scene.render.engine = next(e.identifier for e in scene.render.bl_rna.properties["engine"].enum_items
                                   if e.identifier.startswith("BLENDER_EEVEE")) if engine == "EEVEE" else engine
        blend = tmp_path / f"{engine}.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
        r = _cli(["keyframe", str(take), "--blend", str(blend), "-o", str(tmp_path / f"out_{engine}.blend"),
                  "--render", str(tmp_path / engine), "--frames", "1", "--resolution", "32x32", "--samples", "1"],
                 tmp_path)
        assert r.returncode == 0, r.stderr
        assert f"with {expect}" in r.stdout
        assert ("needs a GPU" in r.stderr) == note


def test_the_default_head_starts_neutral() -> None:
    """Every key of a new default head is at 0 before any bake (Blender 5.0 gives a new key the value 1)."""
    obj = fm.make_default_head("Actor", arkit=True)
    assert [k.value for k in obj.data.shape_keys.key_blocks[1:]] == [0.0] * (len(obj.data.shape_keys.key_blocks) - 1)
