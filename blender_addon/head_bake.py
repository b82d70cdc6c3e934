"""The bpy adapter for head rotation: a take's head pose keyed onto the mesh object or a named bone.

The angles and their axes are ``facemap_core.targets.head_rotation``'s (yaw about +Z, roll about
+Y, pitch about -X in the head's Front-view axes, composed as Blender's XYZ Euler); this module only
reads the target's rest orientation and writes ``rotation_euler`` keys in bulk
(``keyframe_points.add`` + ``foreach_set``), as one Action on the object (or on the bone's armature),
through the same slotted-action path as the shape keys (:func:`.bake._new_action`). An action that
was already on that object is kept as the shape-key bake keeps its own (stashed, fake user), and
:func:`clear_head` restores it with the rest rotation; :func:`clear_take` clears both bakes.
"""

from __future__ import annotations

import importlib
import json
from typing import Any

import bpy
import numpy as np

from . import _core
from . import bake as _bake
from ._core import FaceMapError

#: ``facemap_core.targets.head_rotation``, from wherever ``_core`` found the core (vendored or not).
core_head = importlib.import_module(".head_rotation", _core.arkit.__package__)


def head_target(obj: bpy.types.Object, bone: str = "") -> tuple[bpy.types.Object, bpy.types.PoseBone | None]:
    """The object to key, and the pose bone (None: the object itself); a FaceMapError if ``bone`` is not found.

    A bone is looked for on ``obj`` if it is an armature, else on its armature parent or the
    object of its first Armature modifier.
    """
    if not bone:
        return obj, None
    arm = obj if obj.type == "ARMATURE" else None
    if arm is None and obj.parent is not None and obj.parent.type == "ARMATURE":
        arm = obj.parent
    if arm is None:
        arm = next((m.object for m in getattr(obj, "modifiers", []) if m.type == "ARMATURE" and m.object), None)
    if arm is None:
        raise FaceMapError(f"--head-bone {bone!r}: '{obj.name}' has no armature (not a parent, nor an Armature "
                           "modifier)")
    pb = arm.pose.bones.get(bone)
    if pb is None:
        raise FaceMapError(f"--head-bone {bone!r}: armature '{arm.name}' has no such bone (it has "
                           f"{[b.name for b in arm.pose.bones]})")
    return arm, pb


def _mat(m: Any) -> np.ndarray:
    return np.array([list(row) for row in m], dtype=np.float64)


def bake_head_rotation(obj: bpy.types.Object, frames: np.ndarray, angles: np.ndarray, take_name: str,
                       bone: str = "") -> str:
    """Key ``angles`` ((M, 3) roll, yaw, pitch in degrees) at scene ``frames`` on ``obj`` or its ``bone``."""
    target, pb = head_target(obj, bone)
    frames = np.asarray(frames, dtype=np.float64)
    if len(frames) == 0:
        raise FaceMapError("no head rotation keys to bake")
    if pb is None:
        basis = _mat(target.parent.matrix_world.to_3x3().normalized()) if target.parent else np.eye(3)
        rest = _mat(target.matrix_basis.to_3x3().normalized())
        path, group, mode_was = "rotation_euler", "FaceMap head", target.rotation_mode
        target.rotation_mode = "XYZ"
    else:
        basis = _mat((target.matrix_world.to_3x3() @ pb.bone.matrix_local.to_3x3()).normalized())
        rest = _mat(pb.matrix_basis.to_3x3().normalized())
        group, mode_was = pb.name, pb.rotation_mode
        path = f'pose.bones["{bpy.utils.escape_identifier(pb.name)}"].rotation_euler'
        pb.rotation_mode = "XYZ"
    euler = core_head.rotation_keys(angles, basis, rest)
    clear_head(obj, quiet=True)
    name = f"{_bake.ACTION_PREFIX}{take_name or 'take'}_head"
    if name in bpy.data.actions:
        bpy.data.actions[name].name = _bake._unique_action_name(name)
    ad = target.animation_data
    old = ad.action if ad is not None else None
    stash = ""
    if old is not None:
        stash = _bake._stash(target, old)
        old.use_fake_user = True
    act, fcurves = _bake._new_action(target, name, id_type="OBJECT")
    act["facemap_head_of"] = obj.name
    act["facemap_prev_action"] = old.name if old is not None else ""
    act["facemap_prev_stash"] = stash
    act["facemap_rest"] = json.dumps({"mode": mode_was, "matrix": rest.tolist()})
    n = len(frames)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = frames
    interp = np.full(n, 1, dtype=np.int32)  # LINEAR
    for axis in range(3):
        try:  # a channelbag's (4.4+) or a legacy action's (4.2/4.3) F-curve collection
            fc = fcurves.new(path, index=axis, group_name=group)
        except TypeError:
            fc = fcurves.new(path, index=axis, action_group=group)
        co[1::2] = euler[:, axis]
        fc.keyframe_points.add(n)
        fc.keyframe_points.foreach_set("co", co)
        fc.keyframe_points.foreach_set("interpolation", interp)
        fc.update()
    obj["facemap_head_action"] = act.name
    obj["facemap_head_target"] = target.name
    where = f"bone '{pb.name}' of '{target.name}'" if pb is not None else f"'{target.name}'"
    msg = f"Keyed head rotation ({n} keys, XYZ Euler: x = -pitch, y = roll, z = yaw) onto {where} as '{act.name}'."
    if old is not None:
        msg += f" Its previous action '{old.name}' was stashed on '{stash}' (kept, fake user)."
    return msg


def bake_take_head(obj: bpy.types.Object, take: object, timing: object, take_name: str, bone: str = "",
                   scene: bpy.types.Scene | None = None) -> str:
    """Plan (``core_head.plan_head_rotation``) and key a take's head rotation; "" if it has none."""
    scene = scene or bpy.context.scene
    fps = float(scene.render.fps) / float(scene.render.fps_base)
    keys = core_head.plan_head_rotation(take, timing, fps)
    if keys is None:
        if bone:
            head_target(obj, bone)  # still report a wrong bone name
        return ""
    msg = bake_head_rotation(obj, keys.frames, keys.angles, take_name, bone)
    return msg + "".join(f" {n[0].upper()}{n[1:]}." for n in keys.notes)


def clear_head(obj: bpy.types.Object, quiet: bool = False) -> str:
    """Remove ``obj``'s FaceMap head rotation bake, restoring the previous action and the rest rotation."""
    name, tname = obj.get("facemap_head_action", ""), obj.get("facemap_head_target", "")
    act, target = bpy.data.actions.get(name) if name else None, bpy.data.objects.get(tname) if tname else None
    for k in ("facemap_head_action", "facemap_head_target"):
        if k in obj:
            del obj[k]
    if act is None or target is None or act.get("facemap_head_of") != obj.name:
        return ""
    rest = json.loads(act.get("facemap_rest", "{}"))
    prev = bpy.data.actions.get(act.get("facemap_prev_action", ""))
    stash = act.get("facemap_prev_stash", "")
    ad = target.animation_data
    fc0 = next(iter(_bake._action_fcurves(target)), None) if ad is not None and ad.action == act else None
    path = fc0.data_path if fc0 is not None else "rotation_euler"
    if ad is not None and ad.action == act:
        ad.action = None
    bpy.data.actions.remove(act)
    owner = target
    if path.startswith("pose.bones["):
        owner = target.pose.bones.get(path[len('pose.bones["'):path.index('"]')]) or target
    if rest and owner is not None:
        from mathutils import Matrix

        owner.rotation_mode = "XYZ"
        owner.rotation_euler = Matrix(rest["matrix"]).to_euler("XYZ")
        owner.rotation_mode = rest.get("mode", "XYZ")
    if prev is not None and ad is not None:
        for track in list(ad.nla_tracks):
            if stash and track.name.startswith(_bake.STASH_TRACK) and len(track.strips) == 1 and \
                    track.strips[0].action == prev:
                ad.nla_tracks.remove(track)
                break
        ad.action = prev
        if hasattr(ad, "action_slot") and ad.action_slot is None and len(prev.slots):
            ad.action_slot = prev.slots[0]
    return "" if quiet else f" Removed the head rotation '{name}'."


def clear_take(obj: bpy.types.Object) -> str:
    """Remove ``obj``'s FaceMap bake (``bake.clear_bake``) and its head rotation (``clear_head``)."""
    return _bake.clear_bake(obj) + clear_head(obj)
