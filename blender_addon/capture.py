"""The Capture section: track a video with a person's model inside Blender (§3.2), then bake (§3.3).

``bpy.ops.facemap.track(video=..., model=...)`` runs ``facemap_core.fit.tracking.fit_video`` with
the CLI's own sink (``TrackWriter``), so the trajectories file is the one ``facemap fit`` writes,
and takes the trajectories from that writer as the file holds them; then it bakes that take with the
panel's mapping (``takes.bake_take``, as the Bake operator does), so the curves are ``facemap keyframe``'s.
Invoked from the panel (not in background mode) the fit runs in a background thread that only
runs core code; a timer polls it, drives ``wm.progress_*`` and Esc cancels it. Called from a script
(``execute``, or any call in background mode) it runs synchronously. A cancelled or failed track
writes no file and changes nothing but the panel's status. Design: docs/blender.md.
"""

from __future__ import annotations

import importlib
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, StringProperty

from . import bake as _bake
from ._core import FaceMapError, actions
from ._core import mapping as core_mapping
from ._core import trajectories as core_traj
from .jobs import Job, JobOperator
from .properties import mapping_from_settings, options_from_settings, settings_from_mapping, timing_from_settings
from .takes import bake_take

FIT_IMAGE = "FaceMap Fit"
_LOST_ITEMS = [("nan", "NaN", "Lost frames get no value (no key)"),
               ("hold", "Hold", "Lost frames repeat the last tracked frame's values")]


def core(name: str) -> ModuleType:
    """A facemap_core module by dotted name, from the same copy the add-on uses (vendored or the repository's)."""
    base = actions.__name__.rpartition(".")[0]
    try:
        return importlib.import_module(f"{base}.{name}")
    except ModuleNotFoundError as e:
        raise FaceMapError(f"this build of the FaceMap extension cannot track ({e.name} is missing): install the "
                           "zip for your platform, facemap-<version>-<platform>.zip") from None


class TrackJob(Job):
    """One ``fit_video`` of a video into a trajectories CSV and a landmarks CSV, as ``facemap fit`` does;
    ``take`` is then the trajectories as that file holds them."""

    thread_name = "facemap-track"

    def __init__(self, model: str | Path, video: str | Path, output: Path, lost: str = "nan", smooth: bool = False):
        super().__init__()
        self.model = core("model.storage").load_model(model)
        self.reader = core("io.video").VideoReader(video)
        self.output, self.landmarks = output, output.with_suffix(".landmarks.csv")
        self.lost, self.smooth = lost, smooth
        self.total = max(self.reader.frame_count, 1)
        self.frames = 0
        self.truncated = False
        self.take: core_traj.Trajectories | None = None

    def describe(self) -> str:
        return f"Tracking {self.frames} of {self.total} frames (Esc cancels)"

    def run(self, progress: Callable[[float], None] | None = None) -> None:
        """Fit every frame (synchronously); sets ``error`` / ``cancelled``; files exist only on success."""
        writer = core("fit.track").TrackWriter  # facemap fit's own writer, keeping its rows for ``take``
        self._writer = writer.for_model(self.output, self.model, self.reader.size, landmarks=self.landmarks, keep=True)
        try:
            super().run(progress)
        finally:
            self.reader.close()

    def _work(self, progress: Callable[[float], None] | None) -> None:
        writer = self._writer
        try:
            track = core("fit.tracking").fit_video(self.model, self.reader, lost=self.lost, smooth=self.smooth,
                                                   keep=False, sink=_Sink(self, writer, progress))
            writer.close()
        except Exception:  # cancelled or failed: no file
            writer.abort()
            raise
        self.truncated = track.truncated
        self.take = writer.trajectories()  # the numbers of the file it wrote


running_job = TrackJob.running  # the track in progress (a script or another thread may ``cancel()`` it), or None


class _Sink:
    """The writer as ``fit_video``'s sink, counting frames and stopping on cancel; the writer's other
    methods (e.g. ``set_actions``, ``reads_params``) pass through, as the CLI's sink has them."""

    def __init__(self, job: TrackJob, writer: Any, progress: Callable[[float], None] | None = None):
        self._job, self._writer, self._progress = job, writer, progress

    def __call__(self, ff: Any) -> None:
        self._job.check_cancel()
        self._writer(ff)
        self._job.frames += 1
        self._job.fraction = min(self._job.frames / self._job.total, 1.0)
        if self._progress is not None:
            self._progress(self._job.fraction)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._writer, name)


def default_output(video: str) -> Path:
    """``//<video>_trajectories.csv`` beside a saved .blend, else in Blender's session temp folder."""
    name = f"{Path(video).stem}_trajectories.csv"
    return Path(bpy.path.abspath(f"//{name}")) if bpy.data.filepath else Path(bpy.app.tempdir or tempfile.gettempdir()) / name


class FACEMAP_OT_track(JobOperator, bpy.types.Operator):
    """Track the face in a video with the person's model, then bake it with the mapping table (Esc cancels)"""

    bl_idname = "facemap.track"
    bl_label = "Track"
    bl_options = {"REGISTER", "UNDO"}
    job_title = "Track"
    if TYPE_CHECKING:  # set by ``_prepare``
        _job: TrackJob

    video: StringProperty(name="Video", subtype="FILE_PATH", description="Video to track (default: the panel's)")
    model: StringProperty(name="Model", subtype="FILE_PATH", description="The person's model, .npz (default: the panel's)")
    output: StringProperty(name="Output", subtype="FILE_PATH",
                           description="Trajectories CSV to write (default: <video>_trajectories.csv beside the .blend)")
    replace: BoolProperty(name="Replace", default=False, description="Replace an existing trajectories file")
    lost: EnumProperty(name="Lost Frames", items=_LOST_ITEMS, default="nan")
    smooth: BoolProperty(name="Smooth", default=False, description="One Euro filter over the fit (as facemap fit --smooth)")

    # ------------------------------------------------------------------ before and after the fit (jobs.JobOperator)

    def _prepare(self, context: bpy.types.Context) -> bool:
        """Check everything before the fit starts (mesh, mapping, files); report and return False if not."""
        obj = context.object
        s = obj.facemap
        try:
            if running_job() is not None:
                raise FaceMapError("a track is already running: wait for it or press Esc")
            _bake.shape_key_datablock(obj)
            if not (self.video or s.capture_video) or not (self.model or s.capture_model):
                raise FaceMapError("choose a video and the person's model (.npz) first")
            video, model = bpy.path.abspath(self.video or s.capture_video), bpy.path.abspath(self.model or s.capture_model)
            self._auto = None
            if len(s.mapping) == 0:
                self._auto = core_mapping.auto_match(_bake.shape_key_names(obj), s.sign_mode)
                if not self._auto.entries:
                    raise FaceMapError(f"the mapping table is empty and no shape key of '{obj.name}' matches an "
                                       "action by name: fill the table or load a preset first")
            out = Path(bpy.path.abspath(self.output or s.capture_output)) if (self.output or s.capture_output) \
                else default_output(video)
            own_temp = not (self.output or s.capture_output) and not bpy.data.filepath
            for p in (out, out.with_suffix(".landmarks.csv")):
                if p.exists() and not (self.replace or s.capture_replace or own_temp):
                    raise FaceMapError("exists; tick Replace or choose another output", p)
            self._job = TrackJob(model, video, out, self.lost, self.smooth)
        except FaceMapError as e:
            return self._fail(s, str(e))
        self._obj_name, self._video, self._model = obj.name, video, model
        return True

    def _finish(self, context: bpy.types.Context) -> set[str]:
        """Bake the tracked take with the panel's mapping, or report why not; the scene and panel change only
        on success."""
        job = self._job
        obj = bpy.data.objects.get(self._obj_name)
        if obj is None:
            self.report({"ERROR"}, f"Track: object '{self._obj_name}' is gone; nothing was baked")
            return {"CANCELLED"}
        s = obj.facemap
        if job.cancelled:
            self._fail(s, f"Track cancelled after {job.frames} of {job.total} frames; nothing was baked.", "WARNING")
            return {"CANCELLED"}
        if job.error:
            self._fail(s, job.error)
            return {"CANCELLED"}
        take = Path(self._video).stem
        try:  # the table's mapping, or the auto-match as the table will hold it
            m = mapping_from_settings(s) if self._auto is None else core_mapping.Mapping(
                list(self._auto.entries), self._auto.sign_mode, timing_from_settings(s))
            assert job.take is not None  # set by a job that ended without error or cancel
            result = bake_take(obj, job.take, options_from_settings(s, m, take), scene=context.scene)
        except FaceMapError as e:
            self._fail(s, f"tracked into {job.output}, but the bake failed: {e}")
            return {"CANCELLED"}
        s.filepath, s.take_name = str(job.output), take
        if self._auto is not None:
            settings_from_mapping(s, self._auto, with_timing=False)
        s.capture_landmarks = str(job.landmarks)
        s.capture_video, s.capture_model = self._video, self._model
        s.traj_info = f"{job.frames} frames tracked from {Path(self._video).name}"
        s.status = (f"Tracked {job.frames} frames into {job.output.name}. {result.message}"
                    + (" The video stopped at a decoding fault: the frames before it were tracked." if job.truncated else ""))
        self.report({"INFO"}, s.status)
        return {"FINISHED"}


def _fit_overlay(video: str, landmarks: str, take_frame: int) -> tuple[np.ndarray, int, bool]:
    """The video frame nearest ``take_frame`` with the fitted landmarks as green dots: Blender's RGBA floats
    (bottom row first), the frame shown, and whether the face was lost there (no dots)."""
    frames, points = core("io.landmarks").read_landmarks_csv(landmarks, allow_missing=True)
    row = int(np.argmin(np.abs(frames - take_frame)))
    io_video = core("io.video")
    image = next((img for _, img in io_video.iter_selected(io_video.VideoReader(video), frames[row:row + 1])), None)
    if image is None:
        raise FaceMapError(f"the video has no frame {frames[row]}", video)
    rgb = image[:, :, ::-1].copy()
    pts = points[row]
    h, w = rgb.shape[:2]
    for x, y in np.rint(pts[np.isfinite(pts).all(axis=1)]).astype(int):
        rgb[max(y - 1, 0):min(y + 2, h), max(x - 1, 0):min(x + 2, w)] = (0, 220, 0)
    rgba = np.concatenate([rgb, np.full((h, w, 1), 255, np.uint8)], axis=2)[::-1]
    return rgba.astype(np.float32) / 255.0, int(frames[row]), not np.isfinite(pts).all()


class FACEMAP_OT_show_fit(bpy.types.Operator):
    """Show the fitted landmarks over the video at the current frame, as the image 'FaceMap Fit' (Image Editor)"""

    bl_idname = "facemap.show_fit"
    bl_label = "Show Fit"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        obj = context.object
        return obj is not None and obj.type == "MESH" and bool(obj.facemap.capture_landmarks)

    def execute(self, context: bpy.types.Context) -> set[str]:
        s, scene = context.object.facemap, context.scene
        fps = scene.render.fps / scene.render.fps_base
        try:
            traj = core("io.trajectories").read_trajectories(bpy.path.abspath(s.filepath)) if s.filepath else None
            offset = scene.frame_current - s.start_frame
            if traj is not None and s.retime:  # scene frame -> the take's frame nearest in time
                take_frame = int(traj.frames[int(np.argmin(np.abs(traj.time_s - traj.time_s[0] - offset / fps)))])
            else:
                take_frame = offset
            rgba, shown_frame, lost = _fit_overlay(bpy.path.abspath(s.capture_video),
                                                   bpy.path.abspath(s.capture_landmarks), take_frame)
        except FaceMapError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        h, w = rgba.shape[:2]
        img = bpy.data.images.get(FIT_IMAGE)
        if img is None or tuple(img.size) != (w, h):
            if img is not None:
                bpy.data.images.remove(img)
            img = bpy.data.images.new(FIT_IMAGE, w, h, alpha=True)
        img.pixels.foreach_set(rgba.ravel())
        img.update()
        shown = False
        for area in context.screen.areas if context.screen else ():
            if area.type == "IMAGE_EDITOR":
                area.spaces.active.image = img
                shown = True
        msg = (f"Fit at take frame {shown_frame} is in image '{FIT_IMAGE}'" + (" (the face was lost there)" if lost else "")
               + ("" if shown else "; open an Image Editor to see it"))
        self.report({"INFO"}, msg)
        return {"FINISHED"}


CLASSES = (FACEMAP_OT_track, FACEMAP_OT_show_fit)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
