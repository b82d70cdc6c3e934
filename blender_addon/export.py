"""Saving and exporting a scene atomically: a .blend copy, glTF (.glb), FBX and the baked weights as CSV."""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import bpy

from . import bake as _bake
from ._core import FaceMapError
from ._core import mapping as core_mapping
from .scene import quiet_blender


def _temp_beside(path: Path, suffix: str) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{suffix}")


def check_output(path: str | Path, force: bool) -> Path:
    """``path`` if it can be written: a file in a writable folder, existing only with ``force``."""
    p = Path(path)
    if p.exists() and not force:
        raise FaceMapError("exists; pass --force (force=True from Python) to replace it", p)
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
    p = check_output(path, force)
    with _atomic(p, ".blend") as tmp, quiet_blender():
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, check_existing=False, compress=False)
    return p


def export_gltf(path: str | Path, take_name: str = "take", force: bool = False) -> Path:
    """Export the scene to a binary glTF (.glb) with morph targets and their animation."""
    p = check_output(path, force)
    with _atomic(p, ".glb") as tmp, quiet_blender():
        bpy.ops.export_scene.gltf(filepath=str(tmp), export_format="GLB", use_selection=False,
                                  export_animations=True, export_morph=True, export_morph_animation=True,
                                  export_animation_mode="ACTIVE_ACTIONS",
                                  export_nla_strips_merged_animation_name=take_name,
                                  export_force_sampling=False, export_cameras=False, export_lights=False)
    return p


def export_fbx(path: str | Path, force: bool = False) -> Path:
    """Export the scene's meshes to FBX with the shape-key animation baked."""
    p = check_output(path, force)
    with _atomic(p, ".fbx") as tmp, quiet_blender():
        bpy.ops.export_scene.fbx(filepath=str(tmp), use_selection=False, object_types={"MESH", "EMPTY", "ARMATURE"},
                                 bake_anim=True, bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                                 bake_anim_force_startend_keying=True, bake_anim_simplify_factor=0.0,
                                 add_leaf_bones=False)
    return p


def export_weights_csv(path: str | Path, obj: bpy.types.Object, force: bool = False) -> Path:
    """Write the baked keyframes of ``obj`` (as read back from Blender) as ``frame,<key>,...``."""
    p = check_output(path, force)
    frames, weights = _bake.read_baked_weights(obj)
    with _atomic(p, ".csv") as tmp:
        tmp.write_text(core_mapping.weights_csv(frames, weights))
    return p
