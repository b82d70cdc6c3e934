"""The live pipeline (§3.2, live): the newest frame of a source, tracked by the person's model, filtered, handed on.

Each frame the tracker takes is fitted by ``fit.tracking.track_frames`` (the tracker of ``facemap fit``,
with its lost-face detection), recorded as ``facemap fit`` would write it (``fit.track.TrackWriter``),
given its head pose (``fit.headpose``) and passed through the live filter (``live.smoothing``). The
result, a ``LiveSample`` carrying the frame's grab time, goes to the sinks (Live Link, a status line)
and is kept as ``latest()`` for a polling consumer (a preview window, Blender's timer).
Usage and scripting: docs/live.md.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..fit.headpose import HeadPose
from ..fit.threads import blas_threads
from ..fit.track import FrameFit, TrackWriter
from ..fit.tracking import check_frame_size, track_frames
from .smoothing import LiveFilter, LiveFilterSettings
from .sources import Frame, FrameSource

if TYPE_CHECKING:
    from ..model.appearance import AppearanceModel

Sink = Callable[["LiveSample"], None]
#: Latencies kept for the statistics (the most recent ones).
LATENCY_WINDOW = 100_000


@dataclass(frozen=True)
class LiveSample:
    """What the pipeline gives for one tracked frame; ``values``/``head``/``points`` are what to show."""

    index: int  # the source's frame number
    time_s: float  # the frame's time in the take
    grabbed: float  # time.perf_counter() when the source delivered the frame
    ready: float  # time.perf_counter() when these values were ready
    values: np.ndarray  # (A,) the actions, filtered (or held, or easing to 0 while the face is lost)
    raw: np.ndarray  # (A,) the tracker's values, as `facemap fit` writes them (NaN when lost)
    head: np.ndarray  # (3,) head roll, yaw, pitch in degrees (fit.headpose), filtered like the values
    points: np.ndarray  # (n, 2) the landmarks to draw, filtered (NaN when none are shown)
    raw_points: np.ndarray  # (n, 2) the tracker's landmarks (NaN when lost)
    state: str  # "tracking", "holding", "easing" or "neutral" (live.smoothing.STATES)
    quality: float  # the fit's quality (1 - residual; 0 when lost)
    detected: bool  # a face detection (re)started the fit on this frame
    actions: tuple[str, ...]  # the names of ``values``
    image: np.ndarray | None = field(default=None, repr=False)  # the frame (BGR), unless not kept

    @property
    def lost(self) -> bool:
        return self.state != "tracking"

    @property
    def latency(self) -> float:
        """Seconds from the frame's grab to these values."""
        return self.ready - self.grabbed

    def value_map(self) -> dict[str, float]:
        """``{action: value}`` of the shown values."""
        return dict(zip(self.actions, self.values.tolist()))

    def head_pose(self) -> dict[str, float]:
        """``{"head_roll", "head_yaw", "head_pitch"}`` in degrees (the trajectories' head columns)."""
        return dict(zip(("head_roll", "head_yaw", "head_pitch"), self.head.tolist()))


@dataclass
class LiveStats:
    """Counters of a run: frames grabbed, tracked (samples), dropped and lost, detections, latencies."""

    grabbed: int = 0
    samples: int = 0
    dropped: int = 0
    lost: int = 0
    detections: int = 0
    elapsed: float = 0.0
    latencies: deque = field(default_factory=lambda: deque(maxlen=LATENCY_WINDOW))
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def add_latency(self, seconds: float) -> None:
        with self._lock:
            self.latencies.append(seconds)

    def latency_ms(self, percentile: float = 50.0, last: int | None = None) -> float:
        """A percentile of the grab-to-values latency in milliseconds, over the ``last`` samples (default all
        kept); NaN before the first sample. Safe while the pipeline runs."""
        with self._lock:
            if not self.latencies:
                return float("nan")
            a = np.array(self.latencies, dtype=np.float64)
        return 1000.0 * float(np.percentile(a[-last:] if last else a, percentile))

    @property
    def rate(self) -> float:
        """Samples per second of the run so far."""
        return self.samples / self.elapsed if self.elapsed > 0 else 0.0


class LivePipeline:
    """A person's model tracking a live source (module docstring). ``run`` blocks; ``start`` runs it in a thread.

    ``settings``: the live filter's. ``tracker``: the tracking generator, ``track_frames``' signature (a
    test or a profiler may wrap it). ``keep_images=False`` leaves ``LiveSample.image`` None. Other
    keyword options go to the tracker (``track_frames``' thresholds, ``detector``, ...).
    """

    def __init__(self, model: AppearanceModel, source: FrameSource, settings: LiveFilterSettings | None = None, *,
                 tracker: Callable[..., Iterator[FrameFit]] = track_frames, keep_images: bool = True,
                 **track_options: Any):
        self.model, self.source = model, source
        self.actions = model.action_names
        self.settings = settings or LiveFilterSettings()
        self.keep_images = keep_images
        self._tracker, self._options = tracker, track_options
        self._filter = LiveFilter(len(self.actions), model.scheme.n_points, self.settings)
        self._sinks: list[Sink] = []
        self._lock = threading.Lock()
        self._latest: LiveSample | None = None
        self._writer: TrackWriter | None = None
        self._record_path: Path | None = None
        self._current: Frame | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._track_stats: dict = {}
        self._head: HeadPose | None = None
        self._t0: float | None = None  # when the source started (``max_seconds`` and the rate count from it)
        self.error: BaseException | None = None
        self.stats = LiveStats()

    # -- outputs --------------------------------------------------------------------------------
    def add_sink(self, sink: Sink) -> None:
        """Call ``sink(sample)`` for every sample, in the pipeline's thread, as soon as it is ready."""
        self._sinks.append(sink)

    def latest(self) -> LiveSample | None:
        """The newest sample (None before the first); safe from any thread."""
        with self._lock:
            return self._latest

    def record(self, path: str | Path, landmarks: str | Path | None = None) -> None:
        """Start writing the trajectories CSV of ``facemap fit`` (and its ``--landmarks-out``) from the next
        frame on; ``stop_recording`` (or the end of the run) renames the files into place."""
        self.source.open()
        writer = TrackWriter.for_model(path, self.model, self.source.size, landmarks=landmarks)
        with self._lock:
            if self._writer is not None:
                writer.abort()
                raise RuntimeError("already recording")
            self._writer, self._record_path = writer, Path(path)

    def stop_recording(self) -> tuple[Path | None, int]:
        """End the recording: ``(path, rows)``; a recording with no rows leaves no file (path None)."""
        with self._lock:
            writer, path = self._writer, self._record_path
            self._writer = self._record_path = None
        if writer is None:
            return None, 0
        if writer.n == 0:
            writer.abort()
            return None, 0
        writer.close()
        return path, writer.n

    @property
    def recording(self) -> bool:
        with self._lock:
            return self._writer is not None

    # -- running --------------------------------------------------------------------------------
    def run(self, max_frames: int | None = None, max_seconds: float | None = None) -> LiveStats:
        """Track until the source ends, ``stop``, ``max_frames`` samples or ``max_seconds`` (wall clock, from the
        source's start, once the tracker is prepared).

        The recording (if any) is kept whatever ends the run, Ctrl-C included (its files renamed into place).
        """
        fits = None
        try:
            self.source.open()
            label = getattr(self.source, "path", None) or getattr(self.source, "label", None)
            check_frame_size(self.model, *self.source.size, None if label is None else str(label))
            self._head = HeadPose.from_model(self.model, self.source.size)
            options = {"lost": "nan", "smooth": False, "read_c": False, **self._options}
            fits = self._tracker(self.model, self._images(), stats=self._track_stats, **options)
            with blas_threads(1):
                for ff in fits:
                    assert self._current is not None and self._t0 is not None
                    self._step(self._current, ff)
                    self.stats.elapsed = time.perf_counter() - self._t0
                    if (max_frames is not None and self.stats.samples >= max_frames) or (
                            max_seconds is not None and self.stats.elapsed >= max_seconds):
                        break
        finally:
            close = getattr(fits, "close", None)
            if close is not None:
                close()
            self.source.stop()
            self.stats.elapsed = time.perf_counter() - self._t0 if self._t0 is not None else 0.0
            self._count()
            self.stop_recording()
        return self.stats

    def start(self, max_frames: int | None = None, max_seconds: float | None = None) -> LivePipeline:
        """``run`` in a background thread; ``error`` holds what ended it, if it failed."""
        def work() -> None:
            try:
                self.run(max_frames, max_seconds)
            except BaseException as e:
                self.error = e

        self._thread = threading.Thread(target=work, name="facemap-live", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Ask the run to end after the current frame, and wait for it (when it runs in a thread)."""
        self._stop.set()
        self.wait(timeout)

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for a background run to end; True if it has."""
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- inside -----------------------------------------------------------------------------------
    def _images(self) -> Iterator[np.ndarray]:
        """The tracker's frames: the newest each time it asks (the frames in between are dropped).

        The source starts on the tracker's first request, once its fitters are prepared (seconds on a
        first use), so that the take does not begin with a backlog of dropped frames.
        """
        self.source.start()
        self._t0 = time.perf_counter()
        while not self._stop.is_set():
            frame = self.source.get(timeout=0.1)
            if frame is None:
                if self.source.finished:
                    return
                continue
            self._current = frame
            yield frame.image

    def _step(self, frame: Frame, ff: FrameFit) -> None:
        ff = dataclasses.replace(ff, index=frame.index, time_s=frame.time_s)
        with self._lock:
            if self._writer is not None:
                self._writer(ff)
        if ff.lost:
            values, head, points, state = self._filter.update(frame.time_s, None)
        else:
            assert self._head is not None
            pose = self._head(ff.points)
            values, head, points, state = self._filter.update(frame.time_s, ff.values, pose[:3], ff.points, pose[5])
        sample = LiveSample(frame.index, frame.time_s, frame.grabbed, time.perf_counter(), values, ff.values,
                            head, points, ff.points, state, float(ff.quality), bool(ff.detected), self.actions,
                            frame.image if self.keep_images else None)
        s = self.stats
        s.samples += 1
        s.lost += int(ff.lost)
        s.add_latency(sample.latency)
        self._count()
        with self._lock:
            self._latest = sample
        for sink in self._sinks:
            sink(sample)

    def _count(self) -> None:
        self.stats.grabbed = self.source.grabbed
        self.stats.dropped = self.source.dropped
        self.stats.detections = int(self._track_stats.get("detections", 0))


__all__ = ["LivePipeline", "LiveSample", "LiveStats", "Sink"]
