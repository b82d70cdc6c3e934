"""The Live and Record buttons of the Capture section (``live.py`` does the work; docs/blender.md, "Live").

``bpy.ops.facemap.live()`` starts Live on the active mesh, and stops it when it runs; from the panel it
also watches for Esc. ``bpy.ops.facemap.live_record()`` starts a take, and ends and bakes it when one is
being recorded. Without an event loop (the ``bpy`` module, ``blender -b``) no timer fires: a script calls
``live.session().tick()`` itself.
"""

from __future__ import annotations

import bpy
from bpy.props import IntProperty, StringProperty

from . import live
from ._core import FaceMapError


class FACEMAP_OT_live(bpy.types.Operator):
    """Live: the chosen source drives the active mesh's shape keys and head rotation in real time, without keys (press again, or Esc, to stop)"""

    bl_idname = "facemap.live"
    bl_label = "Live"
    bl_options = {"REGISTER"}

    # a script's arguments (SKIP_SAVE: the panel's button never reuses them)
    source: StringProperty(name="Source", description="camera, video or livelink (default: the panel's)",
                           options={"SKIP_SAVE"})
    camera: StringProperty(name="Camera", description="Camera index or URL (default: the panel's)",
                           options={"SKIP_SAVE"})
    video: StringProperty(name="Video", subtype="FILE_PATH", options={"SKIP_SAVE"},
                          description="Video played as the camera (default: the panel's)")
    model: StringProperty(name="Model", subtype="FILE_PATH", options={"SKIP_SAVE"},
                          description="The person's model (default: the panel's)")
    port: IntProperty(name="Port", default=0, min=0, max=65535, options={"SKIP_SAVE"},
                      description="Live Link UDP port (0: the panel's)")

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        obj = context.object
        return live.session() is not None or (obj is not None and obj.type == "MESH")

    def _toggle(self, context: bpy.types.Context) -> tuple[bool, live.LiveSession | None]:
        """Stop the running session, or start one on the active mesh: (done, the session started)."""
        sess = live.session()
        if sess is not None:
            self.report({"INFO"}, sess.stop("Live stopped.", push_undo=True))
            return True, None
        obj = context.object
        try:
            return True, live.start_session(context, obj, self.source, self.camera, self.video, self.model, self.port)
        except FaceMapError as e:
            obj.facemap.status = f"Live failed: {e}"
            self.report({"ERROR"}, obj.facemap.status)
            return False, None

    def execute(self, context: bpy.types.Context) -> set[str]:
        return {"FINISHED"} if self._toggle(context)[0] else {"CANCELLED"}

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        done, sess = self._toggle(context)
        if not done:
            return {"CANCELLED"}
        if sess is None or bpy.app.background or context.window is None:
            return {"FINISHED"}
        self._session = sess
        context.window_manager.modal_handler_add(self)  # only to catch Esc: the timer does the work
        return {"RUNNING_MODAL"}

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        sess = self._session
        if sess.ended or live.session() is not sess:
            return {"FINISHED", "PASS_THROUGH"}
        if event.type == "ESC" and event.value == "PRESS":
            self.report({"INFO"}, sess.stop("Live stopped (Esc).", push_undo=True))
            return {"FINISHED"}
        return {"PASS_THROUGH"}  # the rest of Blender stays usable

    def cancel(self, context: bpy.types.Context) -> None:
        """Blender ends the operator (a file is loaded, the window closes): Live stops, a take is kept as a file."""
        if not self._session.ended:
            self._session.stop("Live stopped.", bake=False)


class FACEMAP_OT_live_record(bpy.types.Operator):
    """Record what Live delivers as a new take; press again to stop: the take is baked as Load Trajectories bakes it"""

    bl_idname = "facemap.live_record"
    bl_label = "Record"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return live.session() is not None

    def execute(self, context: bpy.types.Context) -> set[str]:
        sess = live.session()
        if sess is None:  # Live ended between poll and execute
            self.report({"WARNING"}, "Record: Live is not running")
            return {"CANCELLED"}
        obj = sess.driver.obj()
        if sess.recording is not None:
            msg = sess.stop_recording()
            if obj is not None:
                obj.facemap.status = msg
            self.report({"WARNING"} if "failed" in msg or msg.startswith("Nothing") else {"INFO"}, msg)
            return {"FINISHED"}
        try:
            path = sess.start_recording()
        except FaceMapError as e:
            self.report({"ERROR"}, f"Record: {e}")
            return {"CANCELLED"}
        if obj is not None:
            obj.facemap.status = f"Recording {path}"
        return {"FINISHED"}


CLASSES = (FACEMAP_OT_live, FACEMAP_OT_live_record)


def register() -> None:
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.app.handlers.load_pre.append(live._stop_on_load)


def unregister() -> None:
    sess = live.session()
    if sess is not None:
        sess.stop("Live stopped: the add-on was disabled.", bake=False)
    if live._stop_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(live._stop_on_load)
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
