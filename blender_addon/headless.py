"""FaceMap's Python API for bpy scripts, and the ``facemap keyframe`` / ``facemap export`` commands.

Works in Blender's own Python (``blender -b -P script.py``) and with the ``bpy``
module (``pip install bpy``)::

    import bpy
    from blender_addon import headless as fm          # or: from bl_ext.user_default.facemap import headless

    head = fm.make_default_head("Head", arkit=True)   # a procedural head with ARKit-named shape keys
    result = fm.bake_trajectories(head, "take.csv")   # auto-matches shape keys to actions by name
    print(result.message)                             # what was baked and what happened to older animation
    fm.render_frames("frames/", range(1, 51, 10), obj=head, engine="WORKBENCH", resolution=(256, 256))
    fm.save_blend("take.blend")                       # atomic; refuses to overwrite without force=True

Public functions: :func:`load_trajectories`, :func:`resolve_mapping`,
:func:`plan_bake`, :func:`bake_trajectories`, :func:`clear_bake`,
:func:`make_default_head`, :func:`render_frames`, :func:`save_blend`,
:func:`export_gltf`, :func:`export_fbx`, :func:`export_weights_csv`,
:func:`evaluated_vertices`, and the command handlers :func:`cmd_keyframe`,
:func:`cmd_export`. Every user-facing failure is a ``FaceMapError`` raised
before the scene is changed.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import time
import uuid
from collections.abc import Iterable, Iterator
from pathlib import Path

import bpy
import numpy as np

from . import bake as _bake
from ._core import FaceMapError
from ._core import head as core_head
from ._core import mapping as core_mapping
from ._core import progress as core_progress
from ._core import trajectories as core_traj

BakeResult = _bake.BakeResult
clear_bake = _bake.clear_bake
evaluated_vertices = _bake.evaluated_vertices
read_baked_weights = _bake.read_baked_weights
key_block_coords = _bake.key_block_coords
shape_key_names = _bake.shape_key_names

DEFAULT_HEAD_NAME = "FaceMapHead"
ENGINES = {"WORKBENCH": "BLENDER_WORKBENCH", "CYCLES": "CYCLES", "EEVEE": "BLENDER_EEVEE"}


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


# --------------------------------------------------------------------------- inputs


def load_trajectories(path: str | Path) -> core_traj.Trajectories:
    """Read a trajectories CSV/JSON; NaN, wrong columns and empty files are FaceMapErrors naming the file."""
    return core_traj.read_trajectories(path, allow_nan=False)


def _as_trajectories(traj: str | Path | core_traj.Trajectories) -> tuple[core_traj.Trajectories, str]:
    if isinstance(traj, core_traj.Trajectories):
        core_mapping.check_finite(traj)
        return traj, ""
    return load_trajectories(traj), str(traj)


def resolve_mapping(obj: bpy.types.Object, mapping: core_mapping.Mapping | str | Path | None = None,
                    sign_mode: str | None = None) -> core_mapping.Mapping:
    """``mapping`` as a Mapping: a preset path is loaded, None auto-matches ``obj``'s shape keys by name.

    ``sign_mode`` (if given) overrides the mapping's. Checks that every mapped
    shape key exists on ``obj``.
    """
    names = _bake.shape_key_names(obj)
    if mapping is None:
        m = core_mapping.auto_match(names, sign_mode or "signed")
        if not m.entries:
            raise FaceMapError(f"no shape key of '{obj.name}' matches a FaceMap action or an ARKit name "
                               f"(it has {names}); give a mapping preset")
    elif isinstance(mapping, core_mapping.Mapping):
        m = mapping
    else:
        m = core_mapping.load_mapping(mapping)
    if sign_mode is not None:
        m = core_mapping.Mapping(list(m.entries), sign_mode, m.timing)
    m.validate()
    core_mapping.check_shape_keys(m, names, f"mesh object '{obj.name}'")
    return m


def scene_fps(scene: bpy.types.Scene | None = None) -> float:
    scene = scene or bpy.context.scene
    return float(scene.render.fps) / float(scene.render.fps_base)


def plan_bake(obj: bpy.types.Object, traj: str | Path | core_traj.Trajectories,
              mapping: core_mapping.Mapping | str | Path | None = None, *, timing: core_mapping.Timing | None = None,
              sign_mode: str | None = None, scene: bpy.types.Scene | None = None,
              ) -> tuple[np.ndarray, dict[str, np.ndarray], core_mapping.Mapping, core_traj.Trajectories, str]:
    """Validate everything and compute the weights, changing nothing.

    Returns (frames, weights, mapping, trajectories, source path).
    """
    _bake.shape_key_datablock(obj)
    t, source = _as_trajectories(traj)
    m = resolve_mapping(obj, mapping, sign_mode)
    frames, weights = core_mapping.compute_weights(t, m, timing, scene_fps(scene))
    _bake.check_weights(obj, frames, weights)
    return frames, weights, m, t, source


def bake_trajectories(obj: bpy.types.Object, traj: str | Path | core_traj.Trajectories,
                      mapping: core_mapping.Mapping | str | Path | None = None, *,
                      timing: core_mapping.Timing | None = None, sign_mode: str | None = None,
                      take_name: str | None = None, scene: bpy.types.Scene | None = None,
                      set_frame_range: bool = True, progress: _bake.ProgressFn | None = None) -> BakeResult:
    """Bake a take onto ``obj``'s shape keys as a new Action ``FaceMap_<take>`` on its Key datablock.

    ``traj``: a trajectories file or a ``Trajectories``. ``mapping``: a
    ``Mapping``, a preset JSON path, or None to auto-match by name (FaceMap or
    ARKit names). ``timing`` overrides the mapping's neutral calibration,
    start frame and retiming. The previous animation is kept (see
    ``BakeResult.message``). Raises ``FaceMapError`` on bad input, with the
    scene unchanged.
    """
    scene = scene or bpy.context.scene
    frames, weights, m, t, source = plan_bake(obj, traj, mapping, timing=timing, sign_mode=sign_mode, scene=scene)
    name = take_name or (Path(source).stem if source else "take")
    result = _bake.bake_weights(obj, frames, weights, name, source=source, scene=scene,
                                set_frame_range=set_frame_range, progress=progress)
    miss = core_mapping.missing_actions(t, m)
    if miss:
        result.notes.append(f"Actions {miss} are not in the trajectories; their rows were skipped.")
    settings = getattr(obj, "facemap", None)  # the add-on's panel state, when it is registered
    if settings is not None and hasattr(settings, "status"):
        settings.status = result.message
    return result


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

    ``arkit=False``: 10 targets named after FaceMap's actions (the 6 of Fig. 8
    plus the 4 single-brow targets). ``arkit=True``: per-side ARKit-style names
    (``browDown_L``, ``mouthSmile_R``... in ``arkit_spelling``) and a few
    extra shapes. ``dense=True`` gives about 25,000 vertices instead of 9,000.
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
    me.shape_keys.name = f"{name}_Key"
    me.update()
    with contextlib.suppress(RuntimeError, AttributeError):
        bpy.context.view_layer.objects.active = obj
        obj.select_set(True)
    return obj


# --------------------------------------------------------------------------- rendering


def _world_bbox(objs: Iterable[bpy.types.Object]) -> tuple[np.ndarray, np.ndarray]:
    pts = []
    for o in objs:
        mw = np.array(o.matrix_world)
        corners = np.array([list(c) + [1.0] for c in o.bound_box])
        pts.append((corners @ mw.T)[:, :3])
    allp = np.vstack(pts)
    return allp.min(axis=0), allp.max(axis=0)


def front_camera(obj: bpy.types.Object | None, scene: bpy.types.Scene, aspect: float = 1.0) -> bpy.types.Object:
    """A new camera looking along +Y at ``obj`` (or every mesh), framing it from the front."""
    objs = [obj] if obj is not None else [o for o in scene.objects if o.type == "MESH"]
    if not objs:
        raise FaceMapError("nothing to render: the scene has no mesh")
    lo, hi = _world_bbox(objs)
    centre = 0.5 * (lo + hi)
    cam = bpy.data.cameras.new("FaceMap_Camera")
    cam.lens = 50.0
    cam.sensor_width = 36.0
    half_fov = math.atan(0.5 * cam.sensor_width / cam.lens)
    size = max((hi[2] - lo[2]), (hi[0] - lo[0]) / max(aspect, 1e-6), (hi[0] - lo[0]) * min(aspect, 1.0))
    dist = 0.5 * size * 1.12 / math.tan(half_fov) + 0.5 * (hi[1] - lo[1])
    cam_obj = bpy.data.objects.new("FaceMap_Camera", cam)
    scene.collection.objects.link(cam_obj)
    cam_obj.location = (float(centre[0]), float(lo[1] - dist + 0.5 * (hi[1] - lo[1])), float(centre[2]))
    cam_obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    cam.clip_end = max(100.0, dist * 4)
    return cam_obj


def _add_default_lights(scene: bpy.types.Scene) -> list:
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
                made += _add_default_lights(scene)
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


# --------------------------------------------------------------------------- saving and exporting


def _temp_beside(path: Path, suffix: str) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{suffix}")


def _check_output(path: str | Path, force: bool) -> Path:
    p = Path(path)
    if p.exists() and not force:
        raise FaceMapError("output exists; use --force (force=True) to overwrite it", p)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise FaceMapError("cannot write here: the folder does not exist", p)
    if not os.access(parent, os.W_OK):
        raise FaceMapError("cannot write here: the folder is not writable", p)
    if p.is_dir():
        raise FaceMapError("cannot write here: it is a folder", p)
    return p


@contextlib.contextmanager
def _atomic(path: Path, suffix: str) -> Iterator[Path]:
    tmp = _temp_beside(path, suffix)
    try:
        yield tmp
        if not tmp.exists():
            raise FaceMapError("Blender wrote no file", path)
        os.replace(tmp, path)
    finally:
        for leftover in (tmp, tmp.with_name(tmp.name + "1")):
            if leftover.exists():
                leftover.unlink()


def save_blend(path: str | Path, force: bool = False) -> Path:
    """Save the current file as a copy at ``path``, atomically (temp file + rename).

    The open file (e.g. the input .blend) is never written. Refuses to replace
    an existing file unless ``force``.
    """
    p = _check_output(path, force)
    with _atomic(p, ".blend") as tmp, quiet_blender():
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, check_existing=False, compress=False)
    return p


def export_gltf(path: str | Path, take_name: str = "take", force: bool = False) -> Path:
    """Export the scene to a binary glTF (.glb) with morph targets and their animation."""
    p = _check_output(path, force)
    with _atomic(p, ".glb") as tmp, quiet_blender():
        bpy.ops.export_scene.gltf(filepath=str(tmp), export_format="GLB", use_selection=False,
                                  export_animations=True, export_morph=True, export_morph_animation=True,
                                  export_animation_mode="ACTIVE_ACTIONS",
                                  export_nla_strips_merged_animation_name=take_name,
                                  export_force_sampling=False, export_cameras=False, export_lights=False)
    return p


def export_fbx(path: str | Path, force: bool = False) -> Path:
    """Export the scene's meshes to FBX with the shape-key animation baked."""
    p = _check_output(path, force)
    with _atomic(p, ".fbx") as tmp, quiet_blender():
        bpy.ops.export_scene.fbx(filepath=str(tmp), use_selection=False, object_types={"MESH", "EMPTY", "ARMATURE"},
                                 bake_anim=True, bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                                 bake_anim_force_startend_keying=True, bake_anim_simplify_factor=0.0,
                                 add_leaf_bones=False)
    return p


def export_weights_csv(path: str | Path, obj: bpy.types.Object, force: bool = False) -> Path:
    """Write the baked keyframes of ``obj`` (as read back from Blender) as ``frame,<key>,...``."""
    p = _check_output(path, force)
    frames, weights = _bake.read_baked_weights(obj)
    with _atomic(p, ".csv") as tmp:
        tmp.write_text(core_mapping.weights_csv(frames, weights))
    return p


# --------------------------------------------------------------------------- the commands


def parse_frames(text: str) -> range:
    """``A:B`` (inclusive) or ``A:B:STEP`` or a single frame ``A``."""
    try:
        parts = [int(x) for x in text.split(":")]
    except ValueError:
        raise FaceMapError(f"--frames must look like A:B or A:B:STEP, not {text!r}") from None
    if len(parts) == 1:
        parts = [parts[0], parts[0]]
    if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] <= 0) or parts[1] < parts[0]:
        raise FaceMapError(f"--frames must look like A:B or A:B:STEP with A <= B, not {text!r}")
    return range(parts[0], parts[1] + 1, parts[2] if len(parts) == 3 else 1)


def parse_resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise FaceMapError(f"--resolution must look like WxH, e.g. 256x256, not {text!r}") from None
    if w < 8 or h < 8:
        raise FaceMapError(f"--resolution {text!r} is too small")
    return w, h


def _timing_from_args(args: argparse.Namespace, base: core_mapping.Timing) -> core_mapping.Timing:
    t = core_mapping.Timing(base.neutral, base.neutral_frame, base.neutral_range, base.start_frame, base.retime)
    if getattr(args, "start_frame", None) is not None:
        t.start_frame = args.start_frame
    if getattr(args, "neutral_frame", None) is not None:
        t.neutral, t.neutral_frame = "frame", args.neutral_frame
    if getattr(args, "neutral_range", None):
        fr = parse_frames(args.neutral_range)
        t.neutral, t.neutral_range = "range", (fr.start, fr.stop - 1)
    if getattr(args, "no_retime", False):
        t.retime = False
    return t


def _open_scene(blend: str | None, head: str = "default") -> None:
    """Load ``blend`` (read only) or a fresh empty scene holding the default head."""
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
    make_default_head(DEFAULT_HEAD_NAME, arkit="arkit" in head, dense="dense" in head)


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


def describe_mapping(m: core_mapping.Mapping, title: str = "mapping") -> str:
    """One line: ``title: smile -> mouthSmile_L + mouthSmile_R, ...; unmatched actions: ...``."""
    pos: dict[str, list[str]] = {}
    neg: dict[str, list[str]] = {}
    for e in m.entries:
        pos.setdefault(e.action, [])
        (pos if e.side == "positive" else neg).setdefault(e.action, []).append(e.shape_key)
    parts = []
    for a, keys in pos.items():
        s = f"{a} -> {' + '.join(keys) or '(nothing)'}"
        if a in neg:
            s += f" / negative part -> {' + '.join(neg[a])}"
        parts.append(s)
    un = core_mapping.unmatched_actions(m)
    return f"{title} ({m.sign_mode}): " + ", ".join(parts) + (f"; unmatched actions: {', '.join(un)}" if un else "")


def cmd_keyframe(args: argparse.Namespace) -> int:
    """``facemap keyframe``: bake one take into a copy of a .blend, optionally render frames."""
    out = _check_output(args.output, args.force)
    if not out.suffix.lower() == ".blend":
        raise FaceMapError("the output must be a .blend file", out)
    if args.blend and Path(args.blend).resolve() == out.resolve() and not args.force:
        raise FaceMapError("the output would replace the input .blend; choose another -o", out)
    render_frames_arg = parse_frames(args.frames) if args.frames else None
    resolution = parse_resolution(args.resolution)
    traj = load_trajectories(args.traj)  # fail fast, before Blender loads anything
    if args.map:
        core_mapping.load_mapping(args.map)
    _open_scene(args.blend, args.head)
    obj = find_object(args.object or (None if args.blend else DEFAULT_HEAD_NAME))
    m = resolve_mapping(obj, args.map, args.sign_mode)
    timing = _timing_from_args(args, m.timing)
    take = args.take or Path(args.traj).stem
    t0 = time.perf_counter()
    result = bake_trajectories(obj, traj, m, timing=timing, take_name=take)
    dt = time.perf_counter() - t0
    print(result.message)
    if not args.map:
        print(describe_mapping(m, "auto-matched by name"))
    save_blend(out, force=args.force)
    print(f"saved {out} (bake {dt:.3f} s{'' if args.blend else ', default head'})")
    if args.render:
        frames = render_frames_arg or range(int(result.frame_range[0]), int(math.ceil(result.frame_range[1])) + 1)
        paths = render_frames(args.render, frames, obj=obj, engine=args.engine, resolution=resolution,
                              samples=args.samples)
        print(f"rendered {len(paths)} frame(s) with {args.engine.upper()} to {args.render}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``facemap export``: for each take, a .blend, a .glb, an .fbx and a weights CSV; then a summary."""
    outdir = Path(args.output)
    if outdir.exists() and not outdir.is_dir():
        raise FaceMapError("the output must be a folder", outdir)
    if args.map:
        core_mapping.load_mapping(args.map)
    if args.blend and not Path(args.blend).is_file():
        raise FaceMapError("no such .blend file", args.blend)
    outdir.mkdir(parents=True, exist_ok=True)
    rows = []
    stems: dict[str, int] = {}
    for traj_path in args.trajs:
        stem = Path(traj_path).stem
        stems[stem] = stems.get(stem, 0) + 1
        if stems[stem] > 1:
            stem = f"{stem}_{stems[stem]}"
        t0 = time.perf_counter()
        row = {"take": stem, "status": "ok", "frames": "", "keys": "", "seconds": "", "detail": ""}
        try:
            traj = load_trajectories(traj_path)
            _open_scene(args.blend, args.head)
            obj = find_object(args.object or (None if args.blend else DEFAULT_HEAD_NAME))
            m = resolve_mapping(obj, args.map, args.sign_mode)
            result = bake_trajectories(obj, traj, m, timing=_timing_from_args(args, m.timing), take_name=stem)
            files = [save_blend(outdir / f"{stem}.blend", args.force),
                     export_gltf(outdir / f"{stem}.glb", take_name=stem, force=args.force),
                     export_fbx(outdir / f"{stem}.fbx", force=args.force),
                     export_weights_csv(outdir / f"{stem}_weights.csv", obj, force=args.force)]
            row.update(frames=str(result.n_frames), keys=str(len(result.shape_keys)),
                       detail=" ".join(f.name for f in files))
        except FaceMapError as e:
            row.update(status="FAILED", detail=str(e))
        except RuntimeError as e:  # a Blender exporter failed
            row.update(status="FAILED", detail=f"Blender: {str(e).strip().splitlines()[-1] if str(e).strip() else e}")
        row["seconds"] = f"{time.perf_counter() - t0:.1f}"
        rows.append(row)
        print(f"{row['take']}: {row['status']}" + (f" - {row['detail']}" if row["status"] != "ok" else ""),
              flush=True)
    print()
    print(format_table(rows, ["take", "status", "frames", "keys", "seconds", "detail"]))
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"\n{len(rows) - failed} of {len(rows)} take(s) exported to {outdir}"
          + (f"; {failed} failed" if failed else ""))
    return 1 if failed else 0


def format_table(rows: list[dict[str, str]], cols: list[str]) -> str:
    widths = {c: max(len(c), *(len(str(r[c])) for r in rows)) if rows else len(c) for c in cols}
    line = "  ".join(c.ljust(widths[c]) for c in cols).rstrip()
    sep = "  ".join("-" * widths[c] for c in cols)
    body = ["  ".join(str(r[c]).ljust(widths[c]) for c in cols).rstrip() for r in rows]
    return "\n".join([line, sep, *body])
