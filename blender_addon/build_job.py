"""Build Model's work (build_model.py runs it): a person's model from a training video, as the CLI builds it.

``BuildPlan`` resolves and checks, before any work, what a build reads and writes; ``BuildJob`` runs the
command line's steps through the core (no mathematics here; it never touches ``bpy``, so it may run in
a background thread): landmarks (given, from keyframes as ``facemap build --keyframes``, or by the ``[landmarks]`` extra),
labels (given, the user's ``labels.json``, or proposed as ``facemap label`` proposes them), the label sheets
(``facemap label --sheets``) and the model (``facemap build``'s defaults, saved atomically) (§2, §3.1).
Progress comes from the core's progress bars, through which a cancel also stops the build.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import capture
from ._core import FaceMapError
from .jobs import Job

core = capture.core
LABELS_NAME = "labels.json"
#: facemap build's words for a clip without landmarks, with the panel's names for its options
NO_LANDMARKS = ("no landmarks for this clip: choose a Landmarks file, or Keyframes (a few annotated frames), or "
                "install the optional extra for automatic ones (pip install 'facemap[landmarks]', into Blender's "
                "Python; or make them outside Blender with: facemap landmarks VIDEO -o L.csv)")


class BuildPlan:
    """What one build reads and writes, checked before any work (in Blender's main thread)."""

    def __init__(self, video: Path, output: Path, landmarks: Path | None = None, keyframes: Path | None = None,
                 labels: Path | None = None, every: int = 1, overwrite: bool = False):
        self.video, self.output, self.every, self.overwrite = video, output, every, overwrite
        self.landmarks, self.keyframes, self.labels = landmarks, keyframes, labels
        self.made_landmarks = output.with_name(f"{output.stem}.take1.landmarks.csv")
        self.labels_json = output.with_name(LABELS_NAME)
        self.sheets = output.with_name(f"{output.stem}_sheets")

    def old_sheets(self) -> list[Path]:
        """Sheets already in the sheets folder, by the names ``facemap label --sheets`` writes."""
        if not self.sheets.is_dir():
            return []
        pats = core("cli.landmarks").SHEET_FILES
        return sorted({q for pat in pats for q in self.sheets.glob(pat) if q.is_file()})

    def check(self) -> None:
        """Every input exists, the landmarks can be had, the outputs can be written and none is replaced
        unless ``overwrite``; else a FaceMapError naming the file."""
        if not self.video.is_file():
            raise FaceMapError("no such video file", self.video)
        if self.landmarks is not None and self.keyframes is not None:
            raise FaceMapError("choose Landmarks or Keyframes for the clip, not both", self.video)
        for p, what in ((self.landmarks, "landmarks file"), (self.keyframes, "keyframes file"),
                        (self.labels, "labels file")):
            if p is not None and not p.exists():
                raise FaceMapError(f"no such {what}", p)
        if self.every < 1:
            raise FaceMapError(f"Every must be at least 1, got {self.every}")
        if self.output.suffix.lower() != ".npz":
            raise FaceMapError("the model file must end in .npz", self.output)
        if self.landmarks is None and self.keyframes is None \
                and not core("annotate.autolandmarks").extra_available():
            raise FaceMapError(NO_LANDMARKS, self.video)
        check_writable = core("io.files").check_writable
        outs = [self.output, *([self.made_landmarks] if self.landmarks is None else [])]
        for p in outs + ([self.labels_json] if self.labels is None else []):
            check_writable(p)
        if self.sheets.exists() and not self.sheets.is_dir():
            raise FaceMapError("the label sheets' folder is a file", self.sheets)
        existing = [p for p in outs if p.exists()] + self.old_sheets()
        if existing and not self.overwrite:
            raise FaceMapError("exists; tick Overwrite or choose another output", existing[0])
        if self.labels is None and self.labels_json.exists():
            self._check_reused_labels()

    def _check_reused_labels(self) -> None:
        """The labels.json to reuse is valid (a bad edit fails naming its line) and not another video's."""
        core("io.labels").read_labels(self.labels_json)
        meant = json.loads(self.labels_json.read_text(encoding="utf-8")).get("video")
        if isinstance(meant, str) and Path(meant).is_absolute() and Path(meant).resolve() != self.video.resolve():
            raise FaceMapError(f"it holds the labels of {meant}, not of this video: choose a Labels file or "
                               "another folder for the model", self.labels_json)


class _Bar:
    """A core progress bar of the build's own thread: counts into the job, and stops it on cancel."""

    def __init__(self, job: BuildJob, total: int | None, label: str):
        self.job, self.total, self.label, self.n = job, total, label, 0
        job.bar = (label, 0, total)

    def update(self, k: int = 1) -> None:
        self.job.check_cancel()
        self.n += k
        self.job._advance(self.label, self.n, self.total)

    def close(self) -> None:
        pass


class _NullBar:
    def update(self, k: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


class BuildJob(Job):
    """One build (landmarks, labels, sheets, model) of a ``BuildPlan``; core code only, no ``bpy``."""

    thread_name = "facemap-build"

    def __init__(self, plan: BuildPlan):
        super().__init__()
        self.plan = plan
        made = plan.landmarks is None
        self.stages = (["landmarks"] if made else []) + ["labels", "label sheets", "training frames", "model"]
        self.stage = ""
        self.bar: tuple[str, int, int | None] = ("", 0, None)  # the core's bar: label, count, total
        self.fraction = 0.0
        self.labels_note = ""
        self.sheets: list[Path] = []
        self.summary = ""
        self.notes: list[str] = []
        self._k = -1
        self._progress: Callable[[float], None] | None = None
        self._worker: threading.Thread | None = None

    # ------------------------------------------------------------------ progress and cancel

    def _enter(self, stage: str) -> None:
        self.check_cancel()
        self.stage, self.bar = stage, ("", 0, None)
        self._k += 1
        self._set_fraction(self._k / len(self.stages))

    def _advance(self, label: str, n: int, total: int | None) -> None:
        self.bar = (label, n, total)
        if total:
            self._set_fraction((self._k + min(n / total, 1.0)) / len(self.stages))

    def _set_fraction(self, f: float) -> None:
        self.fraction = max(self.fraction, f)
        if self._progress is not None:
            self._progress(self.fraction)

    def describe(self) -> str:
        label, n, total = self.bar
        detail = f" ({label} {n}" + (f" of {total})" if total else ")") if label else ""
        return f"Building {self.plan.output.name}: {self.stage}{detail} (Esc cancels)"

    # ------------------------------------------------------------------ the build

    def run(self, progress: Callable[[float], None] | None = None) -> None:
        """Build synchronously; sets ``error`` / ``cancelled``; the model exists only on success."""
        prog = core("progress")
        self._progress, self._worker = progress, threading.current_thread()
        mine = self._worker
        old_bar, old_note = prog.set_bar_factory(None), prog.set_note_handler(None)
        prog.set_bar_factory(lambda total, label: _Bar(self, total, label) if threading.current_thread() is mine
                             else old_bar(total, label) if old_bar else _NullBar())
        prog.set_note_handler(lambda msg: self.notes.append(msg) if threading.current_thread() is mine
                              else old_note(msg) if old_note else None)
        try:
            super().run(progress)
        finally:
            prog.set_bar_factory(old_bar)
            prog.set_note_handler(old_note)

    def _landmarks(self) -> tuple[Path, bool]:
        """The clip's landmarks file (made from keyframes or by the extra, as facemap build makes them) and
        whether it may have frames without landmarks."""
        p = self.plan
        if p.landmarks is not None:
            return p.landmarks, False
        self._enter("landmarks")
        if p.keyframes is not None:
            ann = core("annotate.annotation").annotate_video(p.video, p.keyframes, None, progress=True)
            core("annotate.review").write_annotation(p.made_landmarks, ann, omit_lost=True)
        else:
            ls = core("annotate.autolandmarks").detect_landmarks_video(p.video, progress=True)
            core("io.landmark_formats").write_landmarks(p.made_landmarks, ls)
        return p.made_landmarks, True

    def _labels(self, ls: Any, landmarks: Path) -> tuple[dict, list[int] | None]:
        """The labels the model is built from, and the neutral frames the sheets show beside each segment."""
        p = self.plan
        io_labels = core("io.labels")
        self._enter("labels")
        if p.labels is not None:
            self.labels_note = f"Labels from {p.labels.name}."
        elif p.labels_json.exists():
            self.labels_note = (f"Reused the existing {LABELS_NAME} (your edits are kept; delete it to have labels "
                                "proposed again).")
        else:
            return self._propose(ls, landmarks)
        labels = io_labels.read_labels(p.labels or p.labels_json)
        return labels, [(a + b) // 2 for a, b in labels.get("neutral", [])] or None

    def _propose(self, ls: Any, landmarks: Path) -> tuple[dict, list[int]]:
        """``facemap label VIDEO --landmarks L -o labels.json`` for one clip, with its defaults."""
        p = self.plan
        io_labels = core("io.labels")
        prop = core("annotate.labelling").propose_labels(ls.points)
        if not any(v for k, v in prop.labels.items() if k != "neutral"):
            raise FaceMapError("no action segments found in the landmarks' geometry: label the frames yourself "
                               "(a labels JSON, docs/formats.md) and choose it as Labels", landmarks)
        core("annotate.clip").write_proposal(p.labels_json, prop, str(p.video.resolve()), str(landmarks.resolve()))
        self.notes += prop.warnings
        self.labels_note = (f"Proposed labels into {LABELS_NAME}: review the sheets, edit it and build again "
                            "(it is reused, never replaced).")
        return io_labels.read_labels(p.labels_json), prop.rest_frames  # read back, as facemap build reads it

    def _work(self, progress: Callable[[float], None] | None) -> None:
        """The build's steps; ``progress`` (set by ``run``) is reached through the core's progress bars."""
        p = self.plan
        landmarks, gaps = self._landmarks()
        ls, _ = core("annotate.clip").clip_landmarks(landmarks, p.video)
        labels, rest = self._labels(ls, landmarks)
        self._enter("label sheets")
        old = p.old_sheets()
        self.sheets = core("annotate.sheets").write_contact_sheets(p.video, ls.points, labels, p.sheets, rest)
        for q in set(old) - set(self.sheets):  # Overwrite: no sheet of an earlier build's segments is left
            q.unlink(missing_ok=True)
        self._enter("training frames")
        data = core("model.build").load_training_takes([(str(p.video), str(landmarks))], None, every=p.every,
                                                       skip_missing=gaps)
        actions = core("actions")
        core("model.regions").resolve_action_regions(actions.DEFAULT_SET, data.scheme)
        self._enter("model")
        model = core("fit.calibrate").build_tracked_model(data, labels=labels, note=self.notes.append,
                                                          actions=actions.DEFAULT_SET)
        self.check_cancel()
        core("model.storage").save_model(p.output, model)
        self.summary = _summary(model, len(data.frames))


running_build = BuildJob.running  # the build in progress (a script or another thread may ``cancel()`` it), or None


def _summary(model: Any, n_frames: int) -> str:
    """The model's actions and, as facemap build warns, those left out or that will read poorly."""
    cli_build = core("cli.build")
    table = model.actions
    built = list(table.modes)
    out = f"{n_frames} frames, actions: {', '.join(built) or 'none'}."
    if table.missing:
        out += f" Not labelled (left out): {', '.join(table.missing)}."
    counts = table.labelled_frames
    poor = [a for a, noise in core("model.action_modes").readout_noise(table).items()
            if noise > cli_build.NOISY_READOUT or counts.get(a, cli_build.MIN_FRAMES) < cli_build.MIN_FRAMES]
    if poor:
        out += f" Will read poorly: {', '.join(poor)} (label more of their frames, or cleaner ones)."
    return out
