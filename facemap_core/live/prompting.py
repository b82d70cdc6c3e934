"""A training video recorded live with its protocol's prompts (§2's recording, with exact windows).

The prompts run on their own clock from the first frame captured: a frame captured ``t`` seconds after the
first is shown segment ``protocol.segment_at(t)``, so every frame's prompt is known. The frames go to the
video as the source delivers them, until the first frame at or past the protocol's end. The protocol as it
ran is then written beside the video with its windows in the video's own frames (frame k at k / fps; a
camera's real rate may differ from the rate it reports) and offset 0 (``io.protocol.Recorded``), so that
alignment to the recording needs no search. docs/recording.md ("Recording with facemap live").
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..io.protocol import Protocol, Recorded, Segment, write_protocol
from ..io.video import VideoWriter
from .sources import Frame

#: Frame times are kept to the microsecond, so that a frame on a window's edge is in the later window.
TIME_DECIMALS = 6


@dataclass(frozen=True)
class PromptState:
    """What the protocol shows at prompt time ``t``: the segment, the time left in it, and the next prompt."""

    t: float
    index: int | None  # the segment shown (None once the protocol has ended)
    left_s: float  # seconds left in it
    next_prompt: Segment | None  # the next window that prompts an action or an expression
    next_in_s: float | None  # seconds until it opens
    number: int | None  # the shown prompt's number among the prompts (1, 2, ...; None while neutral)
    prompts: int  # prompt windows in the protocol
    protocol: Protocol

    @property
    def segment(self) -> Segment | None:
        return None if self.index is None else self.protocol.segments[self.index]

    @property
    def done(self) -> bool:
        return self.index is None


def prompt_state(protocol: Protocol, t: float) -> PromptState:
    """The prompt shown at ``t`` seconds of the protocol's clock (before 0: its first segment)."""
    segs = protocol.segments
    prompt_idx = [i for i, s in enumerate(segs) if not s.is_neutral]
    i = 0 if t < 0 else protocol.segment_at(t)
    if i is None:
        return PromptState(t, None, 0.0, None, None, None, len(prompt_idx), protocol)
    nxt = next((j for j in prompt_idx if j > i), None)
    number = prompt_idx.index(i) + 1 if i in prompt_idx else None
    return PromptState(t, i, segs[i].end_s - max(t, 0.0), None if nxt is None else segs[nxt],
                       None if nxt is None else segs[nxt].start_s - max(t, 0.0), number, len(prompt_idx), protocol)


def clock(t: float) -> str:
    """``m:ss`` of ``t`` seconds (rounded down)."""
    t = max(0.0, t)
    return f"{int(t // 60)}:{int(t % 60):02d}"


def state_text(state: PromptState) -> str:
    """One line: the clock, the prompt and its instruction with the seconds left, then what comes next."""
    from ..annotate.protocol import prompt_title

    total = state.protocol.duration_s
    head = f"{clock(state.t)}/{clock(total)}"
    s = state.segment
    if s is None:
        return f"{head}  the end"
    if not s.is_neutral:
        text = f"{head}  NOW {prompt_title(s.prompt)} ({state.number} of {state.prompts})"
        text += f": {s.text}" if s.text else ""
        text += f"  {state.left_s:.1f} s left"
        return text + ("" if state.next_prompt is not None else ", then the end")
    word = "GET READY" if state.index == 0 else "REST"
    if state.next_prompt is not None and state.next_in_s is not None:
        return f"{head}  {word}: relax  next: {prompt_title(state.next_prompt.prompt)} in " \
               f"{math.ceil(state.next_in_s - 1e-9)} s"
    return f"{head}  {word}: relax  the end in {math.ceil(state.left_s - 1e-9)} s"


def missed_frames(times: np.ndarray | list[float]) -> int:
    """Frames a camera missed, from its frames' capture times: each gap longer than 1.5 of its usual frame
    interval (the median) holds that many intervals, less one."""
    t = np.asarray(times, dtype=np.float64)
    if len(t) < 3:
        return 0
    gaps = np.diff(t)
    period = float(np.median(gaps))
    if not period > 0:
        return 0
    long = gaps[gaps > 1.5 * period]
    return int(np.sum(np.maximum(np.rint(long / period) - 1, 0)))


def recorded_protocol(protocol: Protocol, times: np.ndarray | list[float], fps: float, *, video: str | None = None,
                      dropped: int = 0, complete: bool = True) -> Protocol | None:
    """The protocol as it ran in a recording whose frame k was captured at prompt time ``times[k]``
    (increasing), written at ``fps``: each segment [start, end) becomes the frames captured in it, in the
    video's time (frame k at k / fps), the segments no frame fell in left out; offset 0, rate 1. A boundary
    lies halfway between a window's last frame and the next one's first, so that the frames it gives do not
    hang on how a reader rounds (nor on the file's 6 decimals). None if no frame fell in a prompt window (a
    protocol needs one)."""
    t = np.round(np.asarray(times, dtype=np.float64), TIME_DECIMALS)
    n = len(t)

    def boundary(x: float) -> float:  # in the video's time, before the first frame captured at or after x
        return round(max(int(np.searchsorted(t, x, side="left")) - 0.5, 0.0) / fps, TIME_DECIMALS)

    segments = []
    for s in protocol.segments:
        a, b = boundary(s.start_s), boundary(s.end_s)
        if b > a:
            segments.append(replace(s, start_s=a, end_s=b))
    if not any(not s.is_neutral for s in segments):
        return None
    lead_in = boundary(protocol.lead_in_s) if protocol.lead_in_s > 0 else 0.0
    rec = Recorded(0.0, 1.0, float(fps), n, video, int(dropped), bool(complete))
    return Protocol(tuple(segments), protocol.name, lead_in, protocol.user_actions, rec)


def protocol_path_for(video: str | Path) -> Path:
    """Where the protocol of a recorded video goes: beside it, ``take.mp4`` -> ``take.protocol.json``."""
    p = Path(video)
    return p.with_name(f"{p.stem}.protocol.json")


@dataclass(frozen=True)
class RecordedTake:
    """What a prompted recording wrote: the video and its protocol (None where nothing was written)."""

    video: Path | None
    protocol_path: Path | None
    protocol: Protocol | None  # the protocol as it ran (its windows in the video's frames)
    frames: int
    fps: float
    dropped: int
    complete: bool  # the recording covers the whole protocol
    capture_s: float  # the prompt clock's time at the last frame
    prompts_recorded: int  # prompt windows with at least one frame
    prompts: int

    @property
    def capture_fps(self) -> float:
        """The rate the frames actually arrived at (NaN under two frames)."""
        return (self.frames - 1) / self.capture_s if self.frames > 1 and self.capture_s > 0 else math.nan


class PromptedRecording:
    """A protocol run on a live source: ``add`` (the source's ``on_grab`` callback) writes each frame until
    the protocol ends; ``state(now)`` is the prompt to show; ``finish()`` closes the video and writes the
    protocol as it ran, atomically, beside it (``protocol_path_for``)."""

    def __init__(self, protocol: Protocol, video: str | Path, fps: float, size: tuple[int, int]):
        self.protocol = protocol
        self.fps = float(fps)
        self.video_path = Path(video)
        self.protocol_path = protocol_path_for(video)
        self._writer: VideoWriter | None = VideoWriter(video, fps, size)
        self._lock = threading.Lock()
        self.times: list[float] = []
        self.done = False  # a frame at or past the protocol's end has arrived
        self._t0: float | None = None
        self._newest: tuple[float, float] | None = None  # (prompt time, grabbed) of the newest frame written

    @property
    def n(self) -> int:
        return len(self.times)

    def add(self, frame: Frame) -> None:
        """Write ``frame`` if it falls within the protocol (the first frame at or past its end sets ``done``)."""
        with self._lock:
            if self.done or self._writer is None:
                return
            if self._t0 is None:
                self._t0 = frame.time_s
            t = round(frame.time_s - self._t0, TIME_DECIMALS)
            if t >= self.protocol.duration_s:
                self.done = True
                return
            self._writer.write(frame.image)
            self.times.append(t)
            self._newest = (t, frame.grabbed)

    def clock(self, now: float) -> float | None:
        """The prompt clock at ``now`` (``time.perf_counter()``): the newest frame's prompt time plus the time
        since it was grabbed (None before the first frame)."""
        newest = self._newest
        return None if newest is None else newest[0] + max(0.0, now - newest[1])

    def state(self, now: float) -> PromptState:
        t = self.clock(now)
        return prompt_state(self.protocol, 0.0 if t is None else t)

    def finish(self) -> RecordedTake:
        """Close the video (removed if no frame was written) and write the protocol as it ran beside it."""
        with self._lock:
            writer, self._writer = self._writer, None
            times = list(self.times)
        n = len(times)
        prompts = len(self.protocol.prompts)
        if writer is None:
            raise RuntimeError("a prompted recording finishes once")
        if n == 0:
            writer.abort()
            return RecordedTake(None, None, None, 0, self.fps, 0, False, 0.0, 0, prompts)
        writer.close()
        period = float(np.median(np.diff(times))) if n > 1 else 1.0 / self.fps
        complete = self.done or times[-1] + period >= self.protocol.duration_s - 1e-6
        dropped = missed_frames(times)
        ran = recorded_protocol(self.protocol, times, self.fps, video=self.video_path.name, dropped=dropped,
                                complete=complete)
        if ran is not None:
            write_protocol(self.protocol_path, ran)
        return RecordedTake(self.video_path, None if ran is None else self.protocol_path, ran, n, self.fps, dropped,
                            complete, times[-1], 0 if ran is None else len(ran.prompts), prompts)

    def abort(self) -> None:
        """Remove the video being written (nothing is kept)."""
        with self._lock:
            writer, self._writer = self._writer, None
        if writer is not None:
            writer.abort()


def draw_prompted_preview(image: np.ndarray | None, state: PromptState, frames: int, dropped: int,
                          height: int = 360) -> np.ndarray:
    """The preview while recording: the camera frame (``height`` pixels high) beside the prompt screen of
    the prompt video (``annotate.prompt_video``) at the state's time, a recording line under the frame."""
    import cv2

    from ..annotate.prompt_video import PromptVideo

    screen = PromptVideo(state.protocol, (height * 16 // 9, height)).frame(state.t)
    screen = cv2.cvtColor(screen, cv2.COLOR_RGB2BGR)
    if image is None:
        view = np.full((height, height * 4 // 3, 3), 48, np.uint8)
    else:
        frame = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        scale = height / frame.shape[0]
        view = cv2.resize(frame, (max(1, round(frame.shape[1] * scale)), height), interpolation=cv2.INTER_AREA)
    view[height - 24:] //= 3
    cv2.circle(view, (14, height - 12), 6, (40, 40, 230), -1)
    cv2.putText(view, f"REC {clock(state.t)}  {frames} frames  {dropped} dropped", (26, height - 7),
                cv2.FONT_HERSHEY_SIMPLEX, 0.42, (235, 235, 235), 1, cv2.LINE_AA)
    return np.concatenate([view, screen], axis=1)


__all__ = ["PromptState", "PromptedRecording", "RecordedTake", "draw_prompted_preview", "missed_frames",
           "prompt_state", "protocol_path_for", "recorded_protocol", "state_text"]
