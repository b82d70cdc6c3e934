"""Scene set-up for FaceMap's bpy API: the default head, a front camera and lights, opening a scene, finding the mesh.

Also :func:`quiet_blender`, which silences Blender's own console chatter for a block.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path

import bpy
import numpy as np

from . import bake as _bake
from ._core import FaceMapError
from ._core import framing as core_framing
from ._core import head as core_head

DEFAULT_HEAD_NAME = "FaceMapHead"


# --------------------------------------------------------------------------- output noise


@contextlib.contextmanager
def quiet_blender() -> Iterator[None]:
    """Silence Blender's own stdout/stderr chatter (render 'Saved:' lines, exporter logs) for a block.

    Set FACEMAP_BLENDER_VERBOSE=1 to keep it.
    """
    if os.environ.get("FACEMAP_BLENDER_VERBOSE") == "1":
        yield
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        for fd in (1, 2):
            saved.append((fd, os.dup(fd)))
            os.dup2(devnull, fd)
        os.close(devnull)
    except OSError:
        for fd, dup in saved:
            os.dup2(dup, fd)
            os.close(dup)
        yield
        return
    try:
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        for fd, dup in saved:
            os.dup2(dup, fd)
            os.close(dup)


# --------------------------------------------------------------------------- the default head


def _materials() -> list[bpy.types.Material]:
    mats = []
    for name, rgba in core_head.MATERIALS:
        mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
        mat.diffuse_color = rgba
        mat.roughness = 0.6
        tree = getattr(mat, "node_tree", None)
        if tree is None and hasattr(mat, "use_nodes"):
            with contextlib.suppress(AttributeError, TypeError):
                mat.use_nodes = True
            tree = getattr(mat, "node_tree", None)
        if tree is not None:
            for node in tree.nodes:
                if node.type == "BSDF_PRINCIPLED":
                    node.inputs["Base Color"].default_value = rgba
                    node.inputs["Roughness"].default_value = 0.55
        mats.append(mat)
    return mats


def make_default_head(name: str = DEFAULT_HEAD_NAME, arkit: bool = False, dense: bool = False,
                      arkit_spelling: str = "underscore", scene: bpy.types.Scene | None = None) -> bpy.types.Object:
    """Create FaceMap's procedural head (``facemap_core.targets.head``) as a mesh object with shape keys.

    ``arkit=False``: 13 targets named after FaceMap's actions (the 6 of Fig. 8,
    the 4 single-brow targets, the jaw and the two blinks). ``arkit=True``:
    per-side ARKit-style names (``browDown_L``, ``mouthSmile_R``, ``eyeBlink_L``...
    in ``arkit_spelling``) and two extra shapes. ``dense=True`` gives about 25,000 vertices instead of 9,000.
    The object is linked to ``scene`` (default: the current scene) and made active.
    """
    scene = scene or bpy.context.scene
    h = core_head.make_head(dense=dense, naming="arkit" if arkit else "facemap", arkit_spelling=arkit_spelling)
    me = bpy.data.meshes.new(name)
    me.from_pydata(h.verts.tolist(), [], h.faces)
    for mat in _materials():
        me.materials.append(mat)
    me.polygons.foreach_set("material_index", h.material_index.astype(np.int32))
    me.polygons.foreach_set("use_smooth", np.ones(len(h.faces), dtype=bool))
    me.update()
    obj = bpy.data.objects.new(name, me)
    scene.collection.objects.link(obj)
    basis = obj.shape_key_add(name="Basis", from_mix=False)
    basis.interpolation = "KEY_LINEAR"
    for tname, co in h.targets.items():
        kb = obj.shape_key_add(name=tname, from_mix=False)
        kb.data.foreach_set("co", co.astype(np.float32).ravel())
        kb.value = 0.0  # the neutral face: Blender 5.0 gives a new key the value 1 (4.2 gave 0)
    me.shape_keys.name = f"{name}_Key"
    me.update()
    with contextlib.suppress(RuntimeError, AttributeError):
        bpy.context.view_layer.objects.active = obj
        obj.select_set(True)
    return obj


# --------------------------------------------------------------------------- camera and lights


def _world_bbox(objs: Iterable[bpy.types.Object]) -> tuple[np.ndarray, np.ndarray]:
    pts = []
    for o in objs:
        mw = np.array(o.matrix_world)
        corners = np.array([list(c) + [1.0] for c in o.bound_box])
        pts.append((corners @ mw.T)[:, :3])
    allp = np.vstack(pts)
    return allp.min(axis=0), allp.max(axis=0)


def _face_box(objs: list[bpy.types.Object]) -> tuple[np.ndarray, np.ndarray, bool]:
    """World-space box of what the shape keys move (``targets.framing.face_box``) for a single mesh with
    keys; else the objects' bounding box."""
    obj = objs[0] if len(objs) == 1 else None
    keys = obj.data.shape_keys if obj is not None and obj.type == "MESH" else None
    if obj is None or keys is None or len(keys.key_blocks) < 2:
        lo, hi = _world_bbox(objs)
        return lo, hi, False
    mw = np.array(obj.matrix_world)

    def world(block: bpy.types.ShapeKey) -> np.ndarray:
        co = np.empty(len(block.data) * 3, dtype=np.float64)
        block.data.foreach_get("co", co)
        co = co.reshape(-1, 3)
        return co @ mw[:3, :3].T + mw[:3, 3]

    blocks = list(keys.key_blocks)
    return core_framing.face_box(world(blocks[0]), (world(b) for b in blocks[1:]))


def front_camera(obj: bpy.types.Object | None, scene: bpy.types.Scene, aspect: float = 1.0) -> bpy.types.Object:
    """A new camera looking along +Y at ``obj`` (or every mesh), framing from the front what its shape keys move
    (the face: ``targets.framing``), or the whole mesh where they move too little to tell."""
    objs = [obj] if obj is not None else [o for o in scene.objects if o.type == "MESH"]
    if not objs:
        raise FaceMapError("nothing to render: the scene has no mesh")
    lo, hi, face = _face_box(objs)
    cam = bpy.data.cameras.new("FaceMap_Camera")
    cam.lens = 50.0
    cam.sensor_width = 36.0
    half_fov = math.atan(0.5 * cam.sensor_width / cam.lens)
    margin = core_framing.FACE_MARGIN if face else core_framing.WHOLE_MARGIN
    location, dist = core_framing.front_view(lo, hi, half_fov, aspect, margin)
    cam_obj = bpy.data.objects.new("FaceMap_Camera", cam)
    scene.collection.objects.link(cam_obj)
    cam_obj.location = tuple(float(v) for v in location)
    cam_obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    cam.clip_end = max(100.0, dist * 4)
    return cam_obj


def add_default_lights(scene: bpy.types.Scene) -> list:
    """Two sun lights (key and fill) linked to ``scene``; returns their objects."""
    made = []
    key = bpy.data.lights.new("FaceMap_Key", type="SUN")
    key.energy = 1.7
    key.angle = 0.35  # soft shadows
    ko = bpy.data.objects.new("FaceMap_Key", key)
    ko.rotation_euler = (math.radians(60), math.radians(-25), math.radians(-20))
    fill = bpy.data.lights.new("FaceMap_Fill", type="SUN")
    fill.energy = 0.6
    fill.angle = 0.8
    fo = bpy.data.objects.new("FaceMap_Fill", fill)
    fo.rotation_euler = (math.radians(75), math.radians(35), math.radians(30))
    for o in (ko, fo):
        scene.collection.objects.link(o)
        made.append(o)
    return made


# --------------------------------------------------------------------------- the scene and its mesh


def set_scene_fps(scene: bpy.types.Scene, fps: float) -> None:
    """Set the scene's frame rate to ``fps`` (``render.fps`` / ``render.fps_base``, e.g. 30 / 1.001)."""
    n = max(1, round(float(fps)))
    scene.render.fps, scene.render.fps_base = n, n / float(fps)


def ready_to_render(scene: bpy.types.Scene, obj: bpy.types.Object | None) -> list[str]:
    """Give ``scene`` what F12 needs where it lacks it: a camera framing ``obj`` and lights; say what was added."""
    notes = []
    if scene.camera is None:
        scene.camera = front_camera(obj, scene, scene.render.resolution_x / max(1, scene.render.resolution_y))
        notes.append("added a front camera (the scene had none)")
    if not any(o.type == "LIGHT" for o in scene.objects):
        add_default_lights(scene)
        notes.append("added two sun lights (the scene had none)")
    return notes


#: The fresh scene's world colour (linear RGB): a mid grey the skin stands out from, in every engine.
BACKDROP = (0.18, 0.18, 0.19)


def open_scene(blend: str | None, head: str = "default", fps: float | None = None) -> None:
    """Load ``blend`` (read only) or a fresh scene holding the default head, at ``fps``, ready to render.

    A fresh scene takes the take's frame rate (no retiming), Workbench (renders without a GPU), a
    camera and lights, so its saved .blend renders with F12 as it is.
    """
    if blend:
        p = Path(blend)
        if not p.is_file():
            raise FaceMapError("no such .blend file", p)
        try:
            with quiet_blender():
                bpy.ops.wm.open_mainfile(filepath=str(p), load_ui=False)
        except RuntimeError as e:
            raise FaceMapError(f"Blender cannot open it: {str(e).strip().splitlines()[-1]}", p) from None
        return
    with quiet_blender():
        bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = make_default_head(DEFAULT_HEAD_NAME, arkit="arkit" in head, dense="dense" in head)
    scene = bpy.context.scene
    if fps:
        set_scene_fps(scene, fps)
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x = scene.render.resolution_y = 512
    scene.world = bpy.data.worlds.new("FaceMap_World")  # an opaque grey backdrop (no world renders transparent)
    scene.world.color = BACKDROP
    ready_to_render(scene, obj)


def find_object(name: str | None) -> bpy.types.Object:
    """The named object, else the active mesh with shape keys, else the only one."""
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise FaceMapError(f"no object named '{name}' (objects: {sorted(o.name for o in bpy.data.objects)})")
        _bake.shape_key_datablock(obj)
        return obj
    active = getattr(bpy.context.view_layer.objects, "active", None)
    cands = [o for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys is not None
             and len(o.data.shape_keys.key_blocks) > 1]
    if active is not None and active in cands:
        return active
    if len(cands) == 1:
        return cands[0]
    if not cands:
        raise FaceMapError("the scene has no mesh with shape keys; name one with --object")
    raise FaceMapError(f"several meshes have shape keys {sorted(o.name for o in cands)}; choose one with --object")
