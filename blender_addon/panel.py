"""The FaceMap panel: 3D View > Sidebar (N) > "FaceMap" tab, for the active mesh."""

from __future__ import annotations

import textwrap
from typing import Any

import bpy

from . import bake as _bake
from . import live
from ._core import mapping as core_mapping
from .operators import (
    FACEMAP_OT_auto_map,
    FACEMAP_OT_bake,
    FACEMAP_OT_clear,
    FACEMAP_OT_load_preset,
    FACEMAP_OT_load_trajectories,
    FACEMAP_OT_mapping_add,
    FACEMAP_OT_mapping_remove,
    FACEMAP_OT_save_preset,
)
from .properties import FaceMapSettings


class FACEMAP_UL_mapping(bpy.types.UIList):
    """One row per mapping entry: action -> shape key, then side, gain, offset and clamp."""

    def draw_item(self, context: bpy.types.Context, layout: bpy.types.UILayout, data: Any, item: Any,
                  icon: int, active_data: object, active_propname: str, index: int = 0) -> None:
        obj = context.object
        key = obj.data.shape_keys if obj is not None and obj.type == "MESH" else None
        col = layout.column(align=True)
        row = col.row(align=True)
        row.prop(item, "action", text="")
        if key is not None:
            missing = item.shape_key and item.shape_key not in key.key_blocks
            row.prop_search(item, "shape_key", key, "key_blocks", text="", icon="ERROR" if missing else "SHAPEKEY_DATA")
        else:
            row.prop(item, "shape_key", text="")
        row = col.row(align=True)
        row.prop(item, "side", text="")
        row.prop(item, "gain")
        row.prop(item, "offset")
        row = col.row(align=True)
        row.label(text="Clamp")
        row.prop(item, "clamp_min")
        row.prop(item, "clamp_max")


def _wrap(layout: bpy.types.UILayout, text: str, width: int) -> None:
    for para in text.split("\n"):
        for line in textwrap.wrap(para, max(20, width)) or [""]:
            layout.label(text=line)


def _draw_live(box: bpy.types.UILayout, s: FaceMapSettings, width: int) -> None:
    """Live (live.py): the source, Live / Stop Live, Record / Stop, and the running session's status line."""
    sess = live.session()
    box.label(text="Live", icon="PLAY")
    col = box.column()
    col.enabled = sess is None  # the source is chosen before Live starts
    col.row().prop(s, "live_source", expand=True)
    if s.live_source == "camera":
        col.prop(s, "live_camera")
    elif s.live_source == "livelink":
        col.prop(s, "live_port")
    if s.live_source != "livelink":
        col.prop(s, "live_smooth")
    box.prop(s, "live_folder")
    row = box.row(align=True)
    row.scale_y = 1.4
    row.operator("facemap.live", text="Stop Live" if sess else "Live", icon="PAUSE" if sess else "PLAY",
                 depress=sess is not None)
    rec = sess is not None and sess.recording is not None
    sub = row.row(align=True)
    sub.enabled = sess is not None
    sub.operator("facemap.live_record", text="Stop" if rec else "Record", icon="RECORD_ON" if rec else "RECORD_OFF",
                 depress=rec)
    if sess is not None:
        _wrap(box.column(align=True), sess.describe(), width)


class VIEW3D_PT_facemap(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "FaceMap"
    bl_label = "FaceMap"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.object is not None and context.object.type == "MESH"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        obj = context.object
        s = obj.facemap
        key = obj.data.shape_keys
        region = getattr(context, "region", None)
        width = int((region.width if region is not None else 300) / 7)

        box = layout.box()  # Capture: track a video in Blender (capture.py), then bake with the mapping below
        box.label(text="Capture", icon="CAMERA_DATA")
        box.prop(s, "capture_video")
        box.prop(s, "capture_model")
        row = box.row(align=True)
        row.prop(s, "capture_output")
        row.prop(s, "capture_replace", text="", icon="FILE_REFRESH")
        row = box.row(align=True)
        row.scale_y = 1.4
        row.operator("facemap.track", icon="TRACKER")
        row.operator("facemap.show_fit", icon="IMAGE_DATA")
        _draw_live(box.box(), s, width)
        sub = box.box()  # Build Model (build_model.py): the Model above, from a training video
        sub.label(text="Build Model", icon="USER")
        sub.prop(s, "build_video")
        sub.prop(s, "build_landmarks")
        sub.prop(s, "build_keyframes")
        sub.prop(s, "build_labels")
        row = sub.row(align=True)
        row.prop(s, "build_output")
        row.prop(s, "build_overwrite", text="", icon="FILE_REFRESH")
        sub.prop(s, "build_every")
        sub.operator("facemap.build_model", icon="USER")

        box = layout.box()
        box.label(text="Take", icon="FILE")
        row = box.row(align=True)
        row.prop(s, "filepath", text="")
        row.operator(FACEMAP_OT_load_trajectories.bl_idname, text="", icon="FILEBROWSER")
        if s.traj_info:
            box.label(text=s.traj_info, icon="INFO")
        box.prop(s, "take_name")

        box = layout.box()
        box.label(text="Mapping", icon="SHAPEKEY_DATA")
        if key is None or len(key.key_blocks) < 2:
            box.label(text="This mesh has no shape keys", icon="ERROR")
        row = box.row()
        row.template_list("FACEMAP_UL_mapping", "", s, "mapping", s, "mapping_index", rows=4)
        col = row.column(align=True)
        col.operator(FACEMAP_OT_mapping_add.bl_idname, text="", icon="ADD")
        col.operator(FACEMAP_OT_mapping_remove.bl_idname, text="", icon="REMOVE")
        row = box.row(align=True)
        row.operator(FACEMAP_OT_auto_map.bl_idname, icon="LINKED")
        row = box.row(align=True)
        row.operator(FACEMAP_OT_load_preset.bl_idname, text="Load Preset", icon="IMPORT")
        row.operator(FACEMAP_OT_save_preset.bl_idname, text="Save Preset", icon="EXPORT")
        box.prop(s, "sign_mode", expand=True)

        box = layout.box()
        box.label(text="Timing", icon="TIME")
        box.prop(s, "neutral", expand=True)
        if s.neutral == "frame":
            box.prop(s, "neutral_frame")
        elif s.neutral == "range":
            row = box.row(align=True)
            row.prop(s, "neutral_first")
            row.prop(s, "neutral_last")
        box.prop(s, "start_frame")
        fps = context.scene.render.fps / context.scene.render.fps_base
        box.prop(s, "retime", text=f"Retime to Scene ({fps:g} fps)")
        box.prop(s, "lost")

        box = layout.box()
        box.label(text="Bake", icon="ACTION")
        row = box.row(align=True)
        row.scale_y = 1.4
        row.operator(FACEMAP_OT_bake.bl_idname, icon="REC")
        row.operator(FACEMAP_OT_clear.bl_idname, text="Clear", icon="TRASH")
        row = box.row(align=True)
        row.prop(s, "head_rotation")
        sub = row.row(align=True)
        sub.enabled = s.head_rotation
        arm = obj.parent if obj.parent is not None and obj.parent.type == "ARMATURE" else None
        if arm is not None:
            sub.prop_search(s, "head_bone", arm.data, "bones", text="")
        else:
            sub.prop(s, "head_bone", text="")
        act = _bake.facemap_action(obj)
        if act is not None:
            box.label(text=f"Baked: {act.name}", icon="CHECKMARK")
        elif key is not None and key.animation_data is not None and key.animation_data.action is not None:
            box.label(text=f"Current action: {key.animation_data.action.name} (kept on bake)", icon="INFO")
        unmatched = core_mapping.unmatched_actions(
            core_mapping.Mapping([core_mapping.MappingEntry(it.action, it.shape_key, side=it.side)
                                  for it in s.mapping], s.sign_mode))
        if s.mapping and unmatched:
            _wrap(box.column(), f"Not driven: {', '.join(unmatched)}", width)
        if s.status:
            _wrap(box.column(align=True), s.status, width)


CLASSES = (FACEMAP_UL_mapping, VIEW3D_PT_facemap)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
