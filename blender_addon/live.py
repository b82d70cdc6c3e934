"""Live in the Capture section (§3.2 on a camera, §3.3 Eq. 1): a source drives the mesh in real time; Record bakes it.

**Live** starts a feed (``live_feed``: the person's model tracking a camera or a video played at its own
rate, or Live Link Face packets) whose work runs off Blender's main thread. Blender's timer calls
``LiveSession.tick``, which reads only the newest sample and has ``live_driver.Driver`` set the target
mesh's shape-key values (through the panel's mapping, as a bake maps them; Live Link by ARKit name, as
the Live Link Face CSV import does) and the head rotation (onto the object or the Head Bone, as the bake
keys it), without keys. Stop puts the mesh back as it was. **Record** has the feed write what arrives as a take file (``facemap fit``'s trajectories CSV, or a
Live Link Face CSV); Stop bakes that file with ``takes.bake_take`` and the panel's settings, which is the
bake of Load Trajectories. Design: docs/blender.md ("Live").
"""

from __future__ import annotations

import atexit
import math
import time
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING

import bpy
import numpy as np

from . import bake as _bake
from ._core import FaceMapError
from ._core import mapping as core_mapping
from .capture import core
from .head_bake import head_target
from .live_driver import Driver
from .live_feed import LinkFeed, TrackFeed
from .properties import mapping_from_settings, options_from_settings, settings_from_mapping
from .takes import bake_take, load_trajectories

if TYPE_CHECKING:  # the repository's copy (the vendored one is the same code)
    from facemap_core.live.livelink import LiveLinkPacket
    from facemap_core.live.pipeline import LiveSample

#: Seconds between two timer ticks: half a 60 Hz display frame, so a sample waits at most that for Blender (a
#: tick with no new sample only reads a pointer); docs/figures.md ("Live") gives the measured latency.
TIMER_STEP = 1.0 / 120.0
#: Seconds between two redraws of the panel's status line.
STATUS_STEP = 0.25
#: Seconds Stop waits for the feed's thread to end (it ends after the frame being fitted).
FEED_JOIN = 0.5
_SESSIONS: list[LiveSession] = []
_FEEDS: list[TrackFeed | LinkFeed] = []  # feeds started in this Python, joined at exit (a thread inside OpenCV must not be killed)


def session() -> LiveSession | None:
    """The running Live session, or None."""
    return _SESSIONS[0] if _SESSIONS else None


def take_path(folder: str, prefix: str) -> Path:
    """``<folder>/<prefix>_NNN.csv``, the first number whose file and action ``FaceMap_<stem>`` do not exist;
    the folder is the Takes Folder, else beside the saved .blend, else Blender's session temp folder."""
    if folder:
        d = Path(bpy.path.abspath(folder))
        if not d.is_dir():
            raise FaceMapError("the Takes Folder does not exist", d)
    else:
        d = Path(bpy.path.abspath("//")) if bpy.data.filepath else Path(bpy.app.tempdir or ".")
    n = 1
    while (d / f"{prefix}_{n:03d}.csv").exists() or f"{_bake.ACTION_PREFIX}{prefix}_{n:03d}" in bpy.data.actions:
        n += 1
    return d / f"{prefix}_{n:03d}.csv"


class LiveSession:
    """One Live run: a feed (``live_feed``) driving a mesh (``Driver``); ``tick`` is what Blender's timer runs."""

    def __init__(self, obj: bpy.types.Object, feed: TrackFeed | LinkFeed, scene: bpy.types.Scene):
        self.driver = Driver(obj)
        self.feed, self.scene_name = feed, scene.name
        self.latencies: deque[float] = deque(maxlen=10_000)  # seconds from grab (or arrival) to values set
        self.applied = 0
        self.state = ""  # the newest sample's (tracking, holding, easing, neutral; "no face" for Live Link)
        self.ended = False
        self.recording: Path | None = None
        self._recording_since = 0.0
        self._landmarks: Path | None = None
        self.last: object = None  # the newest sample (or Live Link packet and arrival) set on the mesh

    @property
    def label(self) -> str:
        return f"'{self.driver.obj_name}' from {self.feed.label}"

    def tick(self) -> bool:
        """Set the newest sample's values on the mesh (True if there was a new one); end when the feed ends."""
        if self.ended:
            return False
        obj = self.driver.obj()
        if obj is None:
            self.stop(f"Live stopped: '{self.driver.obj_name}' is gone (or lost its shape keys)", bake=False)
            return False
        feed = self.feed
        if isinstance(feed, TrackFeed):
            sample = feed.latest()
            fresh = sample is not None and sample is not self.last
            if sample is not None and fresh:
                self.last = sample
                self._apply_sample(obj, sample)
        else:
            got = feed.latest()
            fresh = got is not None and got is not self.last
            if got is not None and fresh:
                self.last = got
                self._apply_packet(obj, *got)
        if self.feed.error or self.feed.ended:
            why = f"Live failed: {self.feed.error}" if self.feed.error else f"Live stopped: {self.feed.label} ended"
            self.stop(why, push_undo=True)
        return fresh

    def _apply_sample(self, obj: bpy.types.Object, sample: LiveSample) -> None:
        weights = self.driver.weights_of(obj, tuple(sample.actions))
        if weights is not None:
            self.driver.set_keys(obj, weights(sample.values))
        self.driver.set_head(obj, np.asarray(sample.head, dtype=np.float64))
        self._done(sample.grabbed, sample.state)

    def _apply_packet(self, obj: bpy.types.Object, packet: LiveLinkPacket, arrived: float) -> None:
        if packet.values is None:  # the phone sees no face: the last values stay
            self.state = "no face"
            return
        self.driver.set_keys(obj, packet.shape_key_weights(_bake.shape_key_names(obj)))
        pose = packet.head_pose()
        self.driver.set_head(obj, np.array([pose.get("head_roll", 0.0), pose.get("head_yaw", 0.0),
                                            pose.get("head_pitch", 0.0)]))
        self._done(arrived, "tracking")

    def _done(self, since: float, state: str) -> None:
        self.latencies.append(time.perf_counter() - since)
        self.applied += 1
        self.state = state

    def latency_ms(self, percentile: float = 50.0) -> float:
        """A percentile of grab (or packet arrival) to values set, through this timer, in ms (NaN before any)."""
        return 1000.0 * float(np.percentile(np.array(self.latencies), percentile)) if self.latencies else math.nan

    def describe(self) -> str:
        """The panel's status line while Live runs."""
        text = f"Live on {self.label}: {self.feed.stats_text()}"
        if self.latencies:
            text += f", {self.latency_ms(50):.0f} ms to Blender (95 %: {self.latency_ms(95):.0f})"
        if self.state and self.state != "tracking":
            text += f"; face {self.state}" if self.state != "no face" else "; the phone sees no face"
        if self.recording is not None:
            text += f". Recording {self.recording.name}: {time.perf_counter() - self._recording_since:.0f} s"
        if self.driver.note:
            text += f". Not applied: {self.driver.note}"
        return text + ". Esc stops."

    # -- recording -------------------------------------------------------------------------------------
    def start_recording(self) -> Path:
        obj = self.driver.obj()
        if self.recording is not None or obj is None:
            raise FaceMapError("already recording" if obj is not None else "the target mesh is gone")
        if not self.feed.delivering:
            raise FaceMapError("Live has not delivered values yet: wait for the first ones")
        video = isinstance(self.feed, TrackFeed) and self.feed.source.name == "video"
        path = take_path(obj.facemap.live_folder, "live" if self.feed.kind == "track" else "livelink")
        landmarks = path.with_suffix(".landmarks.csv") if video else None  # Show Fit over the video's frames
        self.feed.record(path, landmarks)
        self.recording, self._landmarks, self._recording_since = path, landmarks, time.perf_counter()
        return path

    def stop_recording(self, bake: bool = True, push_undo: bool = False) -> str:
        """End the take (its file is kept) and bake it as Load Trajectories would; the message says what happened."""
        want, self.recording = self.recording, None
        if want is None:
            return ""
        path, rows = self.feed.stop_recording()
        if path is None and want.exists():  # the feed ended first and closed the take itself
            path = want
        if path is None:
            return "Nothing was recorded (no frame arrived with a face)."
        obj = self.driver.obj()
        if not bake or obj is None:
            return f"Recorded {path.name}, not baked (Live was interrupted)."
        self.driver.restore()  # the bake's rest pose, and what Clear restores, are the mesh's own values
        scene = bpy.data.scenes.get(self.scene_name) or bpy.context.scene
        s = obj.facemap
        try:
            take = load_trajectories(path)
            m = None if self.feed.kind == "livelink" else mapping_from_settings(s)
            result = bake_take(obj, take, options_from_settings(s, m, path.stem), scene=scene)
        except FaceMapError as e:
            return f"Recorded {path.name}, but the bake failed: {e}"
        from .operators import _traj_summary

        s.filepath, s.take_name, s.traj_info = str(path), path.stem, _traj_summary(take)
        s.capture_landmarks = str(self._landmarks) if self._landmarks and self._landmarks.exists() else ""
        if push_undo and not bpy.app.background:
            try:
                bpy.ops.ed.undo_push(message=f"FaceMap Record {path.stem}")
            except RuntimeError:
                pass
        n = rows or len(take)
        dropped = f" ({self.feed.dropped} camera frames dropped in the session)" if self.feed.dropped else ""
        temp = bpy.app.tempdir and path.parent == Path(bpy.app.tempdir)
        keep = " It is in Blender's temp folder: set a Takes Folder, or save the .blend, to keep takes." if temp else ""
        return f"Recorded {n} frames into {path.name}{dropped}. {result.message}{keep}"

    def stop(self, why: str = "Live stopped.", bake: bool = True, push_undo: bool = False) -> str:
        """End the session: a take being recorded is ended (and baked), the mesh put back as it was."""
        if self.ended:
            return ""
        self.ended = True
        msg = self.stop_recording(bake, push_undo)
        self.feed.stop()
        self.feed.join(FEED_JOIN)  # the camera is released for the next session; at most a frame's fit
        self.driver.restore()
        if self in _SESSIONS:
            _SESSIONS.remove(self)
        text = f"{why.rstrip('.')}. {msg}" if msg else why
        obj = self.driver.obj()
        if obj is not None:
            obj.facemap.status = text
        _redraw()
        return text


def start_session(context: bpy.types.Context, obj: bpy.types.Object, source: str = "", camera: str = "",
                  video: str = "", model: str = "", port: int = 0, video_fps: float | None = None) -> LiveSession:
    """Check everything, then start Live on ``obj`` (empty arguments: the panel's; ``video_fps`` plays the
    video at another rate than its own); FaceMapError if it cannot."""
    if session() is not None:
        raise FaceMapError("Live is already running: stop it first")
    _bake.shape_key_datablock(obj)
    s = obj.facemap
    source = source or s.live_source
    if s.head_rotation and s.head_bone:
        head_target(obj, s.head_bone)
    auto = None
    feed: TrackFeed | LinkFeed
    if source == "livelink":
        arkit = core("targets.arkit")
        if not arkit.match_columns(core("io.livelinkface").ARKIT_SHAPES, _bake.shape_key_names(obj)):
            raise FaceMapError(f"no shape key of '{obj.name}' has an ARKit name (eyeBlinkLeft, jawOpen, "
                               "mouthSmile_L, ...): Live Link drives the shape keys by their ARKit names")
        feed = LinkFeed(int(port or s.live_port))
    elif source in ("camera", "video"):
        model, video = model or s.capture_model, video or s.capture_video
        if not model or (source == "video" and not video):
            raise FaceMapError("choose the person's model (.npz)" + (" and a video" if source == "video" else ""))
        model, video = bpy.path.abspath(model), bpy.path.abspath(video) if video else ""
        if len(s.mapping) == 0:
            auto = core_mapping.auto_match(_bake.shape_key_names(obj), s.sign_mode)
            if not auto.entries:
                raise FaceMapError(f"the mapping table is empty and no shape key of '{obj.name}' matches an action "
                                   "by name: fill the table or load a preset first")
        else:
            core_mapping.check_shape_keys(mapping_from_settings(s), _bake.shape_key_names(obj), f"'{obj.name}'")
        feed = TrackFeed(model, source, camera or s.live_camera, video, s.live_smooth, video_fps)
    else:
        raise FaceMapError(f"unknown Live source {source!r} (camera, video or livelink)")
    if auto is not None:
        settings_from_mapping(s, auto, with_timing=False)
    for old in _FEEDS:  # a previous session's camera must be released before this one opens it
        old.join(2.0)
    sess = LiveSession(obj, feed, context.scene)
    _SESSIONS[:] = [sess]
    _FEEDS[:] = [feed]
    feed.start()
    if not bpy.app.background:  # the bpy module and blender -b have no event loop: scripts call tick()
        bpy.app.timers.register(lambda: _timer(sess), first_interval=TIMER_STEP)
    s.status = f"Live on {sess.label}" + (f"; auto-mapped {len(auto.entries)} row(s) by name" if auto else "")
    return sess


_last_redraw = [0.0]


def _redraw(throttle: bool = False) -> None:
    now = time.perf_counter()
    if throttle and now - _last_redraw[0] < STATUS_STEP:
        return
    _last_redraw[0] = now
    wm = getattr(bpy.context, "window_manager", None)
    for window in wm.windows if wm is not None else ():
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def _timer(sess: LiveSession) -> float | None:
    """Blender's timer: one tick, then the next in ``TIMER_STEP`` seconds (None ends it)."""
    if sess.ended or session() is not sess:
        return None
    try:
        sess.tick()
    except Exception as e:  # never raised into Blender's event loop: shown, and Live ends
        sess.stop(f"Live failed: {type(e).__name__}: {e}", push_undo=True)
    _redraw(throttle=True)
    return None if sess.ended else TIMER_STEP


@atexit.register
def _join_feeds() -> None:
    """Python is exiting: stop the feeds and let their threads end (a thread killed inside OpenCV aborts)."""
    for feed in _FEEDS:
        feed.stop()
        feed.join(5.0)


@bpy.app.handlers.persistent
def _stop_on_load(*_args: object) -> None:
    """A file is loaded: the session's mesh is going away (a take being recorded is kept as a file)."""
    sess = session()
    if sess is not None:
        sess.stop("Live stopped: another file was loaded.", bake=False)
