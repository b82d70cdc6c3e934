"""FaceMap's Python API for bpy scripts, and the ``facemap keyframe`` / ``facemap export`` commands.

Works in Blender's own Python (``blender -b -P script.py``) and with the ``bpy``
module (``pip install bpy``)::

    import bpy
    from blender_addon import headless as fm          # or: from bl_ext.user_default.facemap import headless

    head = fm.make_default_head("Head", arkit=True)   # a procedural head with ARKit-named shape keys
    result = fm.bake_take(head, "take.csv")           # shape keys auto-matched by name, and the head rotation
    print(result.message)                             # what was baked and what happened to older animation
    fm.bake_take(head, "take.csv", fm.BakeOptions(mapping="rig.json", lost="hold", head_bone="head",
                                                  take_name="take_hold"))   # the command line's options
    fm.render_frames("frames/", range(1, 51, 10), obj=head, engine="WORKBENCH", resolution=(256, 256))
    fm.save_blend("take.blend")                       # atomic; refuses to overwrite without force=True

Public functions: :func:`bake_take` with :class:`BakeOptions` (the bake that ``facemap keyframe``,
``facemap export``, ``facemap batch`` and the panel run: shape keys, then head rotation),
:func:`load_trajectories`, :func:`resolve_mapping`, :func:`plan_bake`, :func:`bake_trajectories`
(the shape keys only), :func:`clear_bake`, :func:`bake_take_head` (the head rotation only),
:func:`make_default_head`, :func:`render_frames`, :func:`save_blend`,
:func:`export_gltf`, :func:`export_fbx`, :func:`export_weights_csv`,
:func:`evaluated_vertices`, and the command handlers :func:`cmd_keyframe`,
:func:`cmd_export`. Every user-facing failure is a ``FaceMapError`` raised
before the scene is changed. This module only gathers them: they live in
:mod:`.takes`, :mod:`.bake`, :mod:`.scene`, :mod:`.render`, :mod:`.export` and
:mod:`.commands`.
"""

from __future__ import annotations

from . import bake as _bake
from .commands import cmd_export, cmd_keyframe, describe_mapping, format_table, parse_frames, parse_resolution
from .export import export_fbx, export_gltf, export_weights_csv, save_blend
from .head_bake import bake_head_rotation, bake_take_head, clear_head, clear_take
from .render import ENGINES, render_frames
from .scene import DEFAULT_HEAD_NAME, find_object, front_camera, make_default_head, quiet_blender
from .takes import BakeOptions, bake_take, bake_trajectories, load_trajectories, plan_bake, resolve_mapping, scene_fps

BakeResult = _bake.BakeResult
clear_bake = clear_take  # the shape keys' bake and the head rotation's
evaluated_vertices = _bake.evaluated_vertices
read_baked_weights = _bake.read_baked_weights
key_block_coords = _bake.key_block_coords
shape_key_names = _bake.shape_key_names

__all__ = [
    "DEFAULT_HEAD_NAME", "ENGINES", "BakeOptions", "BakeResult",
    # baking a take (Eq. 1): bake_take is the whole bake, the others its steps
    "bake_take", "load_trajectories", "resolve_mapping", "scene_fps", "plan_bake", "bake_trajectories", "clear_bake",
    "read_baked_weights", "evaluated_vertices", "key_block_coords", "shape_key_names",
    # head rotation (head_yaw/pitch/roll) onto the object or a bone
    "bake_take_head", "bake_head_rotation", "clear_head",
    # the scene, rendering, saving and exporting
    "quiet_blender", "make_default_head", "front_camera", "find_object", "render_frames",
    "save_blend", "export_gltf", "export_fbx", "export_weights_csv",
    # the commands
    "cmd_keyframe", "cmd_export", "parse_frames", "parse_resolution", "describe_mapping", "format_table",
]
