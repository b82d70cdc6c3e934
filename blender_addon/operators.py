"""FaceMap operators: load trajectories, auto-map, presets, bake, clear.

Each one reports bad input with ``self.report({'ERROR'}, ...)`` and returns
``{'CANCELLED'}`` before changing anything, so the .blend stays as it was.
Data-changing operators are undoable (``{'REGISTER', 'UNDO'}``).
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
from bpy.props import StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from . import bake as _bake
from . import headless
from ._core import FaceMapError
from ._core import livelinkface as core_llf
from ._core import mapping as core_mapping
from .head_bake import clear_take
from .properties import mapping_from_settings, options_from_settings, settings_from_mapping
from .takes import Take, bake_take


def _mesh_poll(context: bpy.types.Context) -> bool:
    obj = context.object
    return obj is not None and obj.type == "MESH"


def _target(op: bpy.types.Operator, context: bpy.types.Context) -> bpy.types.Object | None:
    """The active object if it is a mesh with shape keys; otherwise report why and return None."""
    try:
        obj = context.object
        _bake.shape_key_datablock(obj)
        return obj
    except FaceMapError as e:
        op.report({"ERROR"}, str(e))
        return None


def _is_livelinkface(traj: object) -> bool:
    return isinstance(traj, core_llf.LiveLinkFaceTake)


def _traj_summary(traj: Take) -> str:
    """One line on a take: frames, rate, actions with values, lost frames (NaN rows)."""
    if isinstance(traj, core_llf.LiveLinkFaceTake):  # ARKit curves, baked by name (no mapping table)
        moving = sum(1 for v in traj.shapes.values() if np.nanmax(np.abs(v), initial=0.0) > 0)
        return f"{len(traj)} frames at {traj.fps:g} fps, Live Link Face: {moving} of {len(traj.shapes)} shapes move"
    empty = core_mapping.empty_actions(traj.values, traj.actions)
    have = [j for j, a in enumerate(traj.actions) if a not in empty]
    lost = int(core_mapping.lost_rows(traj.values[:, have]).sum()) if have else len(traj)
    text = f"{len(traj)} frames at {traj.fps:g} fps, {len(have)} actions"
    if empty:
        text += f" ({len(empty)} without values)"
    return text + (f", {lost} lost" if lost else "")


class FACEMAP_OT_load_trajectories(bpy.types.Operator, ImportHelper):
    """Load a FaceMap trajectories file (CSV or JSON) for the active mesh"""

    bl_idname = "facemap.load_trajectories"
    bl_label = "Load Trajectories"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default="*.csv;*.json", options={"HIDDEN"})

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.object is not None

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = context.object
        if obj is None or obj.type != "MESH":
            self.report({"ERROR"}, "select a mesh with shape keys first")
            return {"CANCELLED"}
        path = bpy.path.abspath(self.filepath)
        try:
            traj = headless.load_trajectories(path)
        except FaceMapError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        s = obj.facemap
        s.filepath = self.filepath
        s.traj_info = _traj_summary(traj)
        s.take_name = Path(path).stem
        msg = f"Loaded {Path(path).name}: {s.traj_info}."
        if _is_livelinkface(traj):
            msg += " Its ARKit curves drive the shape keys of the same names (no mapping table)."
        elif len(s.mapping) == 0 and obj.data.shape_keys is not None:
            m = core_mapping.auto_match(_bake.shape_key_names(obj), s.sign_mode)
            if m.entries:
                settings_from_mapping(s, m, with_timing=False)
                msg += f" Auto-mapped {len(m.entries)} row(s) by name."
        s.status = msg
        self.report({"INFO"}, msg)
        return {"FINISHED"}


class FACEMAP_OT_auto_map(bpy.types.Operator):
    """Fill the mapping table by matching shape-key names to actions (FaceMap or ARKit names)"""

    bl_idname = "facemap.auto_map"
    bl_label = "Auto-Map by Name"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(lambda cls, context: _mesh_poll(context))

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = _target(self, context)
        if obj is None:
            return {"CANCELLED"}
        s = obj.facemap
        m = core_mapping.auto_match(_bake.shape_key_names(obj), s.sign_mode)
        if not m.entries:
            self.report({"ERROR"}, f"no shape key of '{obj.name}' matches a FaceMap action or an ARKit name; "
                                   "fill the table by hand or load a preset")
            return {"CANCELLED"}
        settings_from_mapping(s, m, with_timing=False)
        un = core_mapping.unmatched_actions(m)
        msg = f"Auto-mapped {len(m.entries)} row(s)." + (f" Unmatched actions: {', '.join(un)}." if un else "")
        s.status = msg
        self.report({"INFO"}, msg)
        return {"FINISHED"}


class FACEMAP_OT_mapping_add(bpy.types.Operator):
    """Add a row to the mapping table"""

    bl_idname = "facemap.mapping_add"
    bl_label = "Add Mapping Row"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(lambda cls, context: _mesh_poll(context))

    def execute(self, context: bpy.types.Context) -> set[str]:
        s = context.object.facemap
        s.mapping.add()
        s.mapping_index = len(s.mapping) - 1
        return {"FINISHED"}


class FACEMAP_OT_mapping_remove(bpy.types.Operator):
    """Remove the selected row of the mapping table"""

    bl_idname = "facemap.mapping_remove"
    bl_label = "Remove Mapping Row"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(lambda cls, context: _mesh_poll(context) and len(context.object.facemap.mapping) > 0)

    def execute(self, context: bpy.types.Context) -> set[str]:
        s = context.object.facemap
        if not 0 <= s.mapping_index < len(s.mapping):
            self.report({"ERROR"}, "no mapping row is selected")
            return {"CANCELLED"}
        s.mapping.remove(s.mapping_index)
        s.mapping_index = min(s.mapping_index, len(s.mapping) - 1)
        return {"FINISHED"}


class FACEMAP_OT_load_preset(bpy.types.Operator, ImportHelper):
    """Load a mapping preset (JSON): the table, sign mode and timing"""

    bl_idname = "facemap.load_preset"
    bl_label = "Load Mapping Preset"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    poll = classmethod(lambda cls, context: _mesh_poll(context))

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = context.object
        try:
            m = core_mapping.load_mapping(bpy.path.abspath(self.filepath))
        except FaceMapError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        settings_from_mapping(obj.facemap, m, with_timing=True)
        msg = f"Loaded preset {Path(self.filepath).name}: {len(m.entries)} row(s)."
        try:
            core_mapping.check_shape_keys(m, _bake.shape_key_names(obj), f"'{obj.name}'")
        except FaceMapError as e:
            self.report({"WARNING"}, str(e))
            msg += f" Warning: {e}"
        obj.facemap.status = msg
        self.report({"INFO"}, msg)
        return {"FINISHED"}


class FACEMAP_OT_save_preset(bpy.types.Operator, ExportHelper):
    """Save the mapping table, sign mode and timing as a preset (JSON)"""

    bl_idname = "facemap.save_preset"
    bl_label = "Save Mapping Preset"
    bl_options = {"REGISTER"}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    poll = classmethod(lambda cls, context: _mesh_poll(context))

    def execute(self, context: bpy.types.Context) -> set[str]:
        s = context.object.facemap
        try:
            core_mapping.save_mapping(bpy.path.abspath(self.filepath), mapping_from_settings(s))
        except FaceMapError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Saved mapping preset {self.filepath}")
        return {"FINISHED"}


class FACEMAP_OT_bake(bpy.types.Operator):
    """Bake the loaded trajectories onto the active mesh's shape keys as a new action (older animation is kept)"""

    bl_idname = "facemap.bake"
    bl_label = "Bake"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(lambda cls, context: _mesh_poll(context))

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = _target(self, context)
        if obj is None:
            return {"CANCELLED"}
        s = obj.facemap
        if not s.filepath:
            self.report({"ERROR"}, "no trajectories file: load one first")
            return {"CANCELLED"}
        path = bpy.path.abspath(s.filepath)
        if len(s.mapping) == 0 and not core_llf.is_livelinkface(path):
            self.report({"ERROR"}, "the mapping table is empty: Auto-Map or load a preset")
            return {"CANCELLED"}
        wm = context.window_manager
        started = False
        try:
            traj = headless.load_trajectories(path)
            m = mapping_from_settings(s)
            if wm is not None:
                wm.progress_begin(0, max(1, len(m.shape_keys())))
                started = True
            result = bake_take(obj, traj, options_from_settings(s, m, s.take_name or Path(path).stem),
                               scene=context.scene, progress=(lambda i, n: wm.progress_update(i)) if started else None)
        except FaceMapError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        finally:
            if started:
                wm.progress_end()
        s.status = result.message
        self.report({"INFO"}, result.message)
        return {"FINISHED"}


class FACEMAP_OT_clear(bpy.types.Operator):
    """Remove the FaceMap bake from the active mesh and restore the animation that was there before"""

    bl_idname = "facemap.clear"
    bl_label = "Clear Bake"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(lambda cls, context: _mesh_poll(context))

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = _target(self, context)
        if obj is None:
            return {"CANCELLED"}
        try:
            msg = clear_take(obj)
        except FaceMapError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        obj.facemap.status = msg
        self.report({"INFO"}, msg)
        return {"FINISHED"}


CLASSES = (FACEMAP_OT_load_trajectories, FACEMAP_OT_auto_map, FACEMAP_OT_mapping_add, FACEMAP_OT_mapping_remove,
           FACEMAP_OT_load_preset, FACEMAP_OT_save_preset, FACEMAP_OT_bake, FACEMAP_OT_clear)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
