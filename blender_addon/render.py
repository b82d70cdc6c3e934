"""Rendering frames of a scene to PNG (Workbench or Cycles), with a temporary front camera and lights."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterable
from pathlib import Path

import bpy

from ._core import FaceMapError
from ._core import progress as core_progress
from .scene import add_default_lights, front_camera, quiet_blender

ENGINES = {"WORKBENCH": "BLENDER_WORKBENCH", "CYCLES": "CYCLES", "EEVEE": "BLENDER_EEVEE"}


RENDER_INFO = "render.json"


def _write_timing(out: Path, scene: bpy.types.Scene, frames: list[int], prefix: str) -> None:
    """``render.json`` beside the PNGs: the scene's rate and first frame, so a montage pairs frames by time."""
    info = {"format": "facemap-render", "version": 1, "fps": float(scene.render.fps) / float(scene.render.fps_base),
            "frame_start": int(scene.frame_start), "frames": frames, "prefix": prefix}
    tmp = out / f".{RENDER_INFO}.tmp"
    tmp.write_text(json.dumps(info) + "\n")
    tmp.replace(out / RENDER_INFO)


def render_frames(out_dir: str | Path, frames: Iterable[int], *, obj: bpy.types.Object | None = None,
                  scene: bpy.types.Scene | None = None, engine: str = "WORKBENCH",
                  resolution: tuple[int, int] = (256, 256), samples: int = 4, prefix: str = "frame_",
                  quiet: bool = True) -> list[Path]:
    """Render ``frames`` to ``out_dir/<prefix><frame:04d>.png`` and return the paths.

    ``engine``: "WORKBENCH" (fast, default studio lighting) or "CYCLES"
    (``samples`` samples on the CPU; EEVEE is accepted but is slow without a GPU).
    Without a scene camera a front camera framing ``obj`` is added for the
    render; for Cycles two sun lights are added if the scene has none. Those
    helpers and the render settings are removed/restored afterwards.
    """
    scene = scene or bpy.context.scene
    eng = ENGINES.get(engine.upper())
    if eng is None:
        raise FaceMapError(f"unknown render engine {engine!r}; use one of {sorted(ENGINES)}")
    w, h = int(resolution[0]), int(resolution[1])
    if w < 8 or h < 8 or w > 8192 or h > 8192:
        raise FaceMapError(f"resolution {w}x{h} is out of range (8..8192)")
    frames = [int(f) for f in frames]
    if not frames:
        raise FaceMapError("no frames to render")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r = scene.render
    saved = (r.engine, r.resolution_x, r.resolution_y, r.resolution_percentage, r.filepath,
             r.image_settings.file_format, scene.frame_current, scene.camera)
    made: list = []
    try:
        r.engine = eng
        r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
        r.image_settings.file_format = "PNG"
        if scene.camera is None:
            cam = front_camera(obj, scene, w / h)
            scene.camera = cam
            made.append(cam)
        if eng == "CYCLES":
            scene.cycles.samples = int(samples)
            scene.cycles.device = "CPU"
            with contextlib.suppress(AttributeError):
                scene.cycles.use_denoising = False
            if not any(o.type == "LIGHT" for o in scene.objects):
                made += add_default_lights(scene)
            if scene.world is None:
                world = bpy.data.worlds.new("FaceMap_World")
                world.color = (0.05, 0.05, 0.05)
                scene.world = world
                made.append(world)
        paths = []
        bar = core_progress.Progress(len(frames), f"render {engine.lower()}")
        for f in frames:
            scene.frame_set(f)
            p = out / f"{prefix}{f:04d}.png"
            r.filepath = str(p)
            ctx = quiet_blender() if quiet else contextlib.nullcontext()
            with ctx:
                bpy.ops.render.render(write_still=True)
            if not p.exists():
                raise FaceMapError(f"the render of frame {f} was not written", p)
            paths.append(p)
            bar.update()
        bar.close()
        _write_timing(out, scene, frames, prefix)
        return paths
    finally:
        (r.engine, r.resolution_x, r.resolution_y, r.resolution_percentage, r.filepath,
         r.image_settings.file_format) = saved[:6]
        scene.camera = saved[7]
        scene.frame_set(saved[6])
        for thing in made:
            if isinstance(thing, bpy.types.World):
                scene.world = None
                bpy.data.worlds.remove(thing)
            else:
                data = thing.data
                bpy.data.objects.remove(thing)
                if isinstance(data, bpy.types.Camera):
                    bpy.data.cameras.remove(data)
                elif isinstance(data, bpy.types.Light):
                    bpy.data.lights.remove(data)
