"""Sets a mesh's shape-key values and head rotation from live values, without keys, and puts them back (§3.3).

The weights are the panel's mapping table's (``live.weights.SampleWeights``: Eq. 1's w_i, as a bake maps
them), or Live Link Face weights by ARKit name; the head's (roll, yaw, pitch) become the rotation that
``targets.head_rotation.rotation_keys`` gives the bake, on the object or the Head Bone, in the target's own
rotation mode. ``live.py`` calls it from Blender's timer. Design: docs/blender.md ("Live").
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING

import bpy
import numpy as np
from mathutils import Euler

from . import bake as _bake
from ._core import FaceMapError
from ._core import mapping as core_mapping
from .capture import core
from .head_bake import head_target
from .properties import mapping_from_settings

if TYPE_CHECKING:  # the repository's copy (the vendored one is the same code)
    from facemap_core.live.weights import SampleWeights


def _mat(m: Iterable[Iterable[float]]) -> np.ndarray:
    return np.array([list(row) for row in m], dtype=np.float64)


class Driver:
    """Sets one mesh's shape-key values and head rotation without keys, and puts them back (``restore``)."""

    def __init__(self, obj: bpy.types.Object):
        self.obj_name = obj.name
        self._keys: dict[str, tuple[float, float, float]] = {}  # value and slider range before Live
        self._head: tuple | None = None  # (config, target name, bone name, basis, rest, saved rotation)
        self._weights: tuple[tuple, SampleWeights] | None = None  # (the table's signature, SampleWeights)
        self.note = ""  # a problem with the table or the head bone, shown in the status

    def obj(self) -> bpy.types.Object | None:
        obj = bpy.data.objects.get(self.obj_name)
        return obj if obj is not None and obj.type == "MESH" and obj.data.shape_keys is not None else None

    # -- shape keys ------------------------------------------------------------------------------------
    def weights_of(self, obj: bpy.types.Object, actions: tuple[str, ...]) -> SampleWeights | None:
        """The panel's table as ``SampleWeights`` (rebuilt when the table changes; the last good one on error)."""
        s = obj.facemap
        sig = (s.sign_mode, actions, *((it.action, it.shape_key, it.gain, it.offset, it.clamp_min, it.clamp_max,
                                        it.side) for it in s.mapping))
        if self._weights is None or self._weights[0] != sig:
            try:
                m = mapping_from_settings(s)
                core_mapping.check_shape_keys(m, _bake.shape_key_names(obj), f"'{obj.name}'")
                self._weights = (sig, core("live.weights").SampleWeights(m, actions))
                self.note = ""
            except FaceMapError as e:
                self.note = f"the mapping table: {e}"
                if self._weights is None:
                    return None
                self._weights = (sig, self._weights[1])
        return self._weights[1]

    def set_keys(self, obj: bpy.types.Object, weights: dict[str, float]) -> None:
        blocks = obj.data.shape_keys.key_blocks
        for name, w in weights.items():
            kb = blocks.get(name)
            if kb is None:
                continue
            if name not in self._keys:
                self._keys[name] = (kb.value, kb.slider_min, kb.slider_max)
            if w < kb.slider_min:  # the mapping's clamp may reach past the slider (as the bake widens it)
                kb.slider_min = max(-10.0, math.floor(w * 100) / 100)
            if w > kb.slider_max:
                kb.slider_max = min(10.0, math.ceil(w * 100) / 100)
            kb.value = w

    # -- head rotation ---------------------------------------------------------------------------------
    def set_head(self, obj: bpy.types.Object, angles: np.ndarray) -> None:
        """``angles``: (roll, yaw, pitch) in degrees, onto the object or the Head Bone (as the bake keys them)."""
        s = obj.facemap
        config = (s.head_rotation, s.head_bone)
        if self._head is not None and self._head[0] != config:
            self._restore_head()
        if not s.head_rotation or not np.isfinite(angles).all():
            return
        if self._head is None:
            try:
                target, pb = head_target(obj, s.head_bone)
            except FaceMapError as e:
                self.note = str(e)
                return
            owner = target if pb is None else pb
            if pb is None:  # bake_head_rotation's axes: the parent's (or the world's), the rest before Live
                basis = _mat(target.parent.matrix_world.to_3x3().normalized()) if target.parent else np.eye(3)
            else:
                basis = _mat((target.matrix_world.to_3x3() @ pb.bone.matrix_local.to_3x3()).normalized())
            rest = _mat(owner.matrix_basis.to_3x3().normalized())
            saved = (owner.rotation_mode, tuple(owner.rotation_euler), tuple(owner.rotation_quaternion),
                     tuple(owner.rotation_axis_angle))
            self._head = (config, target.name, pb.name if pb is not None else "", basis, rest, saved)
        owner = self._owner()
        if owner is None:
            return
        _, _, _, basis, rest, _ = self._head
        euler = core("targets.head_rotation").rotation_keys(np.asarray(angles, dtype=np.float64)[None], basis,
                                                            rest)[0]
        _set_rotation(owner, euler)

    def _owner(self) -> bpy.types.Object | bpy.types.PoseBone | None:
        if self._head is None:
            return None
        target = bpy.data.objects.get(self._head[1])
        if target is None:
            return None
        return target.pose.bones.get(self._head[2]) if self._head[2] else target

    def _restore_head(self) -> None:
        owner, head = self._owner(), self._head
        self._head = None
        if owner is None or head is None:
            return
        mode, euler, quat, axis_angle = head[5]
        owner.rotation_mode = mode
        owner.rotation_euler, owner.rotation_quaternion, owner.rotation_axis_angle = euler, quat, axis_angle

    def restore(self) -> None:
        """Put back the values, slider ranges and head rotation the mesh had before Live set them."""
        obj = self.obj()
        if obj is not None:
            blocks = obj.data.shape_keys.key_blocks
            for name, (value, lo, hi) in self._keys.items():
                kb = blocks.get(name)
                if kb is not None:
                    kb.slider_min, kb.slider_max = lo, hi
                    kb.value = value
        self._keys.clear()
        self._restore_head()


def _set_rotation(owner: bpy.types.Object | bpy.types.PoseBone, euler_xyz: np.ndarray) -> None:
    """An XYZ Euler rotation onto an object or pose bone in its own rotation mode (left as it is)."""
    mode = owner.rotation_mode
    if mode == "XYZ":
        owner.rotation_euler = tuple(float(v) for v in euler_xyz)
        return
    m = Euler(tuple(float(v) for v in euler_xyz), "XYZ").to_matrix()
    if mode == "QUATERNION":
        owner.rotation_quaternion = m.to_quaternion()
    elif mode == "AXIS_ANGLE":
        axis, angle = m.to_quaternion().to_axis_angle()
        owner.rotation_axis_angle = (angle, *axis)
    else:
        owner.rotation_euler = m.to_euler(mode)
