"""What the Capture section's Live polls (§3.2 on a camera): a tracked camera, or Live Link Face packets.

``TrackFeed`` loads the person's model and runs ``facemap_core.live.LivePipeline`` on a camera or on a
video played at its own rate, in a thread of its own; ``LinkFeed`` receives the iPhone app's packets
(``live.livelink.LiveLinkReceiver``). Neither touches ``bpy``: Blender's timer (``live.py``) reads
``latest()``, which never blocks. Each can record what arrives into a take file, which the add-on then
bakes with ``takes.bake_take`` (the trajectories CSV of ``facemap fit``, or a Live Link Face CSV).
Design: docs/blender.md ("Live").
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import TYPE_CHECKING

from ._core import FaceMapError
from .capture import core

if TYPE_CHECKING:  # the repository's copy (the vendored one is the same code)
    from facemap_core.live.livelink import LiveLinkPacket, LiveLinkTake
    from facemap_core.live.pipeline import LivePipeline, LiveSample
    from facemap_core.live.sources import FrameSource
    from facemap_core.model.appearance import AppearanceModel

#: The last model loaded (its path and file stamp, and the model): a second session starts at once,
#: with the model's fitters already prepared (``fit/cache.py``).
_MODEL: list[tuple[tuple[str, int, int], AppearanceModel]] = []
_MODEL_LOCK = threading.Lock()


def cached_model(path: str | Path) -> AppearanceModel:
    """``load_model(path)``, or the model already loaded from that file if it has not changed since."""
    p = Path(path).resolve()
    try:
        st = p.stat()
    except OSError:
        raise FaceMapError("no such model file", path) from None
    stamp = (str(p), st.st_mtime_ns, st.st_size)
    with _MODEL_LOCK:
        if _MODEL and _MODEL[0][0] == stamp:
            return _MODEL[0][1]
    model = core("model.storage").load_model(p)
    with _MODEL_LOCK:
        _MODEL[:] = [(stamp, model)]
    return model


def _message(e: BaseException) -> str:
    return str(e) if isinstance(e, FaceMapError) else f"{type(e).__name__}: {e}"


class TrackFeed:
    """The person's model tracking a live source, in a background thread (the model loads there too).

    ``source``: ``"camera"`` (``camera``: an OpenCV index or a URL) or ``"video"`` (``video``: a file
    played in real time at its own rate, or ``video_fps``: the stand-in camera). ``smooth``: the live filter
    on (off: the tracker's values, as ``facemap live --no-filter``).
    """

    kind = "track"

    def __init__(self, model: str | Path, source: str, camera: str = "0", video: str | Path = "",
                 smooth: bool = True, video_fps: float | None = None):
        sources = core("live.sources")
        self._pipeline_mod, self._settings = core("live.pipeline"), core("live.smoothing").LiveFilterSettings(
            smooth=smooth)
        if not Path(model).is_file():
            raise FaceMapError("no such model file", model)
        self.source: FrameSource
        if source == "video":
            self.source = sources.VideoSource(video, fps=video_fps)  # checks the file; opened in the thread
            self.label = Path(video).name
        else:
            self.source = sources.CameraSource(sources.parse_camera(camera or "0"))
            self.label = self.source.label
        self.model_path = Path(model)
        self.pipe: LivePipeline | None = None
        self.error: str | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="facemap-live-feed", daemon=True)

    def start(self) -> TrackFeed:
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            model = cached_model(self.model_path)
            pipe = self._pipeline_mod.LivePipeline(model, self.source, self._settings, keep_images=False)
            with self._lock:
                self.pipe = pipe
            if not self._stop.is_set():  # stop() after this point stops the pipeline itself
                pipe.run()
        except BaseException as e:  # shown by the timer, which ends the session
            self.error = _message(e)
        finally:
            self.source.stop()

    def _pipe(self) -> LivePipeline | None:
        with self._lock:
            return self.pipe

    @property
    def ended(self) -> bool:
        """The feed delivers no more (the video ended, the camera is gone, an error, or ``stop``)."""
        return self._thread.ident is not None and not self._thread.is_alive()

    @property
    def delivering(self) -> bool:
        """The first sample has arrived (Record is possible)."""
        pipe = self._pipe()
        return pipe is not None and pipe.latest() is not None

    def latest(self) -> LiveSample | None:
        """The newest ``LiveSample``, or None."""
        pipe = self._pipe()
        return pipe.latest() if pipe is not None else None

    def stats_text(self) -> str:
        pipe = self._pipe()
        if pipe is None:
            return "loading the model"
        if pipe.latest() is None:
            return f"starting {self.label} (preparing the tracker)"
        s = pipe.stats
        return f"{s.rate:.0f} frames/s tracked, {s.dropped} dropped"

    def record(self, path: Path, landmarks: Path | None = None) -> None:
        """From the next frame on, ``facemap fit``'s trajectories CSV (and landmarks) of the frames tracked."""
        pipe = self._pipe()
        if pipe is None or pipe.latest() is None:
            raise FaceMapError("Live has not tracked a frame yet: wait for the first values")
        pipe.record(path, landmarks=landmarks)

    def stop_recording(self) -> tuple[Path | None, int]:
        """``(path, rows)`` of the take, renamed into place; ``(None, 0)`` if no frame was tracked meanwhile."""
        pipe = self._pipe()
        return pipe.stop_recording() if pipe is not None else (None, 0)

    @property
    def dropped(self) -> int:
        pipe = self._pipe()
        return int(pipe.stats.dropped) if pipe is not None else 0

    def stop(self) -> None:
        """End after the current frame, without waiting (a recording still open is kept)."""
        self._stop.set()
        pipe = self._pipe()
        if pipe is not None:
            pipe.stop(timeout=0)

    def join(self, timeout: float) -> None:
        if self._thread.ident is not None:
            self._thread.join(timeout)


class LinkFeed:
    """Live Link Face packets received on a UDP port (the iPhone app, or any sender of its format)."""

    kind = "livelink"

    def __init__(self, port: int, host: str = "0.0.0.0"):
        self._ll = core("live.livelink")
        self.rx = self._ll.LiveLinkReceiver(port=port, host=host)  # FaceMapError if the port is taken
        self.label = f"Live Link UDP port {self.rx.port}"
        self.error: str | None = None
        self._take: LiveLinkTake | None = None
        self._path: Path | None = None
        self._lock = threading.Lock()
        self.rx.on_packet(self._on_packet)

    def start(self) -> LinkFeed:
        self.rx.start()
        return self

    def _on_packet(self, packet: LiveLinkPacket, received: float) -> None:
        with self._lock:
            if self._take is not None:
                self._take.add(packet, received)

    ended = False
    delivering = True  # packets may come at any time: Record waits for them

    def latest(self) -> tuple[LiveLinkPacket, float] | None:
        """The newest packet and its arrival (``time.perf_counter()``), or None."""
        return self.rx.latest()

    def stats_text(self) -> str:
        got = self.rx.latest()
        if got is None:
            return f"waiting for packets on UDP port {self.rx.port}"
        subject = got[0].subject or got[0].device_id
        return f"{self.rx.received} packet(s) from '{subject}'" + (" (no face)" if got[0].values is None else "")

    def record(self, path: Path, landmarks: Path | None = None) -> None:
        with self._lock:
            self._take, self._path = self._ll.LiveLinkTake(), path

    def stop_recording(self) -> tuple[Path | None, int]:
        """Write the packets received since ``record`` as a Live Link Face CSV: ``(path, rows)``, or
        ``(None, 0)`` if none had a face."""
        with self._lock:
            take, path = self._take, self._path
            self._take = self._path = None
        if take is None or not len(take) or path is None:
            return None, 0
        take.write(path)
        return path, len(take)

    dropped = 0

    def stop(self) -> None:
        self.rx.stop()

    def join(self, timeout: float) -> None:
        """The receiver's thread ends within ``stop``."""
