"""``facemap live --protocol P.json --save-video V.mp4``: a new person's training video, recorded with the prompts.

No model: the camera's frames go to V as they come while the protocol's prompts are shown (a window beside
the camera's view where a display exists, else a status line), and V's protocol as it ran, its windows in
V's frames, goes beside it (docs/recording.md, "Recording with facemap live").
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import FaceMapError

if TYPE_CHECKING:
    import numpy as np

    from ..live.prompting import RecordedTake
    from ..live.sources import Frame, FrameSource
    from .live import _Status

#: Seconds between redraws of the preview (about 15 a second: enough for a countdown).
REDRAW_S = 0.066


def check_protocol_args(args: argparse.Namespace) -> Path:
    """The one-line errors of a prompted recording's arguments; returns where its protocol will be written."""
    from ..live.prompting import protocol_path_for

    if args.model:
        raise FaceMapError("--protocol records a training video with the prompts and needs no model "
                           "(leave MODEL out)")
    if args.livelink_in is not None:
        raise FaceMapError("--protocol needs a camera or a video (--camera, --video), not --livelink-in")
    if not args.save_video:
        raise FaceMapError("--protocol records the training video: give --save-video V.mp4")
    for flag, given in (("--record", args.record), ("--landmarks-out", args.landmarks_out),
                        ("--livelink-out", args.livelink_out)):
        if given:
            raise FaceMapError(f"{flag} needs a model to track; --protocol only records the video")
    for flag, given in (("--seconds", args.seconds), ("--frames", args.frames)):
        if given is not None:
            raise FaceMapError(f"{flag}: with --protocol the recording lasts as long as the protocol")
    out = protocol_path_for(args.save_video)
    if out.resolve() == Path(args.protocol).resolve():
        raise FaceMapError("the recorded protocol would replace the --protocol file; save the video under "
                           "another name", out)
    return out


def record_prompted(args: argparse.Namespace, source: FrameSource, status: _Status) -> int:
    """Run the protocol on ``source``, recording its frames (see the module docstring)."""
    from ..io.protocol import read_protocol
    from ..live.prompting import PromptedRecording, draw_prompted_preview, missed_frames, state_text
    from ..live.window import PreviewWindow, display_available

    protocol = read_protocol(args.protocol)
    source.open()
    rec = PromptedRecording(protocol, args.save_video, source.fps, source.size)
    source.on_grab(rec.add)
    stopped: str | None = None  # why it stopped before the protocol's end
    error: BaseException | None = None
    try:
        source.start()
        if not args.no_preview and display_available():
            shown: list[Frame | None] = [None]
            drawn = [0.0]  # when the preview was last drawn
            window = PreviewWindow(f"FaceMap: recording with protocol {protocol.name!r}")

            def poll() -> np.ndarray | None | bool:
                if rec.done or source.ended:
                    return False
                shown[0] = source.get(timeout=0) or shown[0]
                now = time.perf_counter()
                if now - drawn[0] < REDRAW_S:  # the capture thread's writing comes first
                    return None
                drawn[0], frame = now, shown[0]
                return draw_prompted_preview(None if frame is None else frame.image, rec.state(now), rec.n,
                                             missed_frames(rec.times))

            window.loop(poll)
            if not (rec.done or source.ended):
                stopped = "Escape or the window closed"
        else:
            last: int | None = -1
            while not (rec.done or source.ended):
                source.get(timeout=0.05)
                st = rec.state(time.perf_counter())
                status.show(f"{state_text(st)}  [{rec.n} frames]", force=st.index != last)  # a new prompt at once
                last = st.index
    except KeyboardInterrupt:
        stopped = "Ctrl-C"
    except Exception as e:  # the camera failed: keep what was recorded, then say why
        error, stopped = e, "an error"
    finally:
        source.stop()
        status.end()
    take = rec.finish()
    if stopped is None and not take.complete:
        stopped = f"the {source.name} ended"
    _summary(args, take, protocol.name, protocol.duration_s, stopped)
    if error is not None:
        raise error
    return 0


def _summary(args: argparse.Namespace, take: RecordedTake, name: str, duration: float, stopped: str | None) -> None:
    from ..live.prompting import clock

    if take.video is None:
        print(f"no frame was grabbed: nothing written{f' (stopped by {stopped})' if stopped else ''}")
        return
    cut = "" if take.complete else \
        f", cut short ({stopped or 'stopped'}) at {clock(take.capture_s)} of {clock(duration)}"
    print(f"recorded {take.frames} frames ({take.frames / take.fps:.1f} s at {take.fps:g} fps) with protocol "
          f"{name!r}{cut}: {take.prompts_recorded} of {take.prompts} prompt windows, {take.dropped} frames dropped")
    print(f"  video     {take.video}")
    if take.protocol_path is not None:
        print(f"  protocol  {take.protocol_path} (its windows in the video's frames, offset 0: "
              "aligning the take to it needs no search)")
    else:
        print("  no prompt window was reached: no protocol written")
    if take.dropped:
        print(f"  {take.dropped} frames dropped: the camera missed them (gaps in its frames' timing); the windows "
              "are still each frame's own")
    real = take.capture_fps
    if math.isfinite(real) and abs(real / take.fps - 1) > 0.05:
        print(f"  the frames came at {real:.1f} frames/s, not the {take.fps:g} the camera reports: the video plays "
              f"{take.fps / real:.2f} times as fast as life; its protocol's windows are in its frames")


__all__ = ["check_protocol_args", "record_prompted"]
