"""Build Model, in the Capture section: a person's model from a training video inside Blender (§2, §3.1).

The steps are the command line's, run by ``build_job.BuildJob`` through the core (no mathematics here):

1. landmarks: the Landmarks file; else the Keyframes propagated through the clip (``facemap build
   --keyframes``); else the optional ``[landmarks]`` extra's detector, if Blender's Python can import it.
   Made landmarks are written beside the model as ``<model>.take1.landmarks.csv``, as the CLI names them.
2. labels: the Labels file; else ``labels.json`` beside the model: reused if it exists (it may hold the
   user's edits, so it is never replaced), otherwise proposed from the landmarks' geometry as ``facemap
   label`` proposes them and written there.
3. label sheets, as ``facemap label --sheets`` draws them, into ``<model>_sheets/``, loaded as images
   (``FaceMap <sheet>.png``) for review in the Image Editor.
4. the model, as ``facemap build`` builds it (``load_training_takes``, ``build_tracked_model`` with the
   CLI's defaults), saved atomically; it becomes the panel's Model, for Track.

An existing model, made landmarks file or sheet is refused unless Overwrite is set (the CLI's ``--force``).
The build tracks its own training video (the tracked read-out: ~15 s for a 765-frame take), so, like
Track, from the panel it runs in a background thread that runs only core code, polled by a timer (Esc
cancels); from a script (``execute``) or in background mode it runs synchronously. A failed or cancelled
build writes no model. Design: docs/blender.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import bpy
from bpy.props import BoolProperty, IntProperty, StringProperty

from . import capture
from ._core import FaceMapError
from .build_job import BuildJob, BuildPlan, running_build
from .jobs import JobOperator

IMAGE_PREFIX = "FaceMap "


def load_sheets(paths: list[Path], folder: Path) -> list[bpy.types.Image]:
    """The sheets as images ``FaceMap <file>`` (reloaded if already there); earlier sheets of ``folder`` go."""
    keep = {str(p.resolve()) for p in paths}
    for img in list(bpy.data.images):
        f = bpy.path.abspath(img.filepath)
        if img.name.startswith(IMAGE_PREFIX) and f and Path(f).parent.resolve() == folder.resolve() \
                and str(Path(f).resolve()) not in keep:
            bpy.data.images.remove(img)
    images = []
    for p in paths:
        img = bpy.data.images.load(str(p), check_existing=True)
        img.reload()
        img.name = f"{IMAGE_PREFIX}{p.name}"
        images.append(img)
    return images


def default_output(video: Path) -> Path:
    """``//<video>_model.npz`` beside a saved .blend, else beside the video."""
    name = f"{video.stem}_model.npz"
    return Path(bpy.path.abspath(f"//{name}")) if bpy.data.filepath else video.with_name(name)


class FACEMAP_OT_build_model(JobOperator, bpy.types.Operator):
    """Build the person's model from a training video: landmarks, proposed labels (with sheets to review), model"""

    bl_idname = "facemap.build_model"
    bl_label = "Build Model"
    bl_options = {"REGISTER", "UNDO"}
    job_title = "Build Model"
    if TYPE_CHECKING:  # set by ``_prepare``
        _job: BuildJob

    video: StringProperty(name="Video", subtype="FILE_PATH", description="Training video (default: the panel's)")
    landmarks: StringProperty(name="Landmarks", subtype="FILE_PATH", description="Its landmarks (default: the panel's)")
    keyframes: StringProperty(name="Keyframes", subtype="FILE_PATH",
                              description="Instead of landmarks: a few annotated frames (default: the panel's)")
    labels: StringProperty(name="Labels", subtype="FILE_PATH",
                           description="Labels JSON (default: the panel's; none: labels.json beside the model)")
    output: StringProperty(name="Output", subtype="FILE_PATH", description="Model file, .npz (default: the panel's)")
    every: IntProperty(name="Every", default=0, min=0, description="Use every Nth frame (0: the panel's)")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace an existing model, made landmarks file and label sheets")

    def _prepare(self, context: bpy.types.Context) -> bool:
        s = context.object.facemap

        def path(own: str, panel: str) -> Path | None:
            v = own or panel
            return Path(bpy.path.abspath(v)) if v else None

        try:
            if running_build() is not None or capture.running_job() is not None:
                raise FaceMapError("a build or a track is already running: wait for it or press Esc")
            video = path(self.video, s.build_video)
            if video is None:
                raise FaceMapError("choose the person's training video first")
            plan = BuildPlan(video, path(self.output, s.build_output) or default_output(video),
                             path(self.landmarks, s.build_landmarks), path(self.keyframes, s.build_keyframes),
                             path(self.labels, s.build_labels), self.every or s.build_every,
                             self.overwrite or s.build_overwrite)
            plan.check()
        except FaceMapError as e:
            return self._fail(s, str(e))
        self._job, self._obj_name = BuildJob(plan), context.object.name
        return True

    def _finish(self, context: bpy.types.Context) -> set[str]:
        """Load the sheets for review, and on success make the model the panel's Model; report either way."""
        job, plan = self._job, self._job.plan
        shown = ""
        if job.sheets:
            images = load_sheets(job.sheets, plan.sheets)
            for area in context.screen.areas if context.screen else ():
                if area.type == "IMAGE_EDITOR":
                    area.spaces.active.image = images[0]
            shown = (f" {len(images)} label sheet(s) to review in the Image Editor: images "
                     f"'{IMAGE_PREFIX}...' ({plan.sheets.name}/).")
        obj = bpy.data.objects.get(self._obj_name)
        if obj is None:
            self.report({"ERROR"}, f"Build Model: object '{self._obj_name}' is gone")
            return {"CANCELLED"}
        s = obj.facemap
        notes = f" Notes: {'; '.join(job.notes)}." if job.notes else ""
        if job.cancelled:
            self._fail(s, f"Build Model cancelled during {job.stage}; no model was written.{shown}", "WARNING")
            return {"CANCELLED"}
        if job.error:
            self._fail(s, f"{job.error}.{shown}" if shown else job.error)
            return {"CANCELLED"}
        s.capture_model = str(plan.output)
        s.status = f"Built {plan.output.name} (now the Model for Track): {job.summary} {job.labels_note}{shown}{notes}"
        self.report({"INFO"}, s.status)
        return {"FINISHED"}


CLASSES = (FACEMAP_OT_build_model,)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
