"""``facemap live``: a camera (or a video played in real time) tracked live by a person's model (docs/live.md)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import FaceMapError
from . import common

if TYPE_CHECKING:
    import numpy as np

    from ..io.video import VideoWriter
    from ..live.livelink import LiveLinkSender
    from ..live.pipeline import LivePipeline
    from ..live.sources import FrameSource

LIVE_HELP = """\
Track a camera live with the person's model: the same tracker as `facemap fit`,
on the newest frame each time (frames the tracker has no time for are dropped,
never queued, and counted), the action values and head angles smoothed by the
live filter. A preview window shows the fitted mesh and the action bars where
a display exists (--no-preview: a status line instead).

Sources: --camera N (an OpenCV camera index, or a stream URL) or --video FILE
(a video played in real time at its own rate, or --fps: a stand-in camera).

Outputs, any together:
  --record TAKE.csv     the trajectories CSV of `facemap fit` (raw, unfiltered:
                        keyframe and export work on it), one row per tracked
                        frame, numbered by the source's frames
  --save-video V.mp4    every frame the camera delivered (the record's frame
                        numbers are this video's)
  --livelink-out        the ARKit values and head angles as Live Link Face
                        packets (UDP, default 127.0.0.1:11111): Unreal's Live
                        Link and any receiver of the iPhone app take them

With --protocol P.json --save-video V.mp4 (no model) it records a new person's
training video: the protocol's prompts (`facemap protocol`) run from the first
frame, shown beside the camera's view (or on the status line), every frame
goes to V until the protocol ends, and V.protocol.json beside it is the
protocol as it ran, its windows in V's frames (aligning the take to it
needs no search). Dropped frames are counted; Escape, q or Ctrl-C
cut it short and keep what was recorded.

With --livelink-in [HOST:]PORT (no model) it receives Live Link Face packets
instead (e.g. from the iPhone app), and --record writes them as a Live Link
Face CSV (what the app exports; keyframe and export read it).

A lost face holds its last values for --hold seconds, then eases to neutral
over --ease seconds, until detection finds it again. Ctrl-C (or Escape in the
window) stops; what was recorded is kept. --seconds / --frames stop by
themselves.
"""


def _check_args(args: argparse.Namespace) -> None:
    for flag, v, least in (("--fps", args.fps, None), ("--seconds", args.seconds, None),
                           ("--frames", args.frames, None), ("--hold", args.hold, 0.0), ("--ease", args.ease, 0.0)):
        if v is not None and not (v >= least if least is not None else v > 0):
            raise FaceMapError(f"{flag} must be {'positive' if least is None else 'at least 0'}, not {v:g}")
    proto_out = None
    if args.protocol:
        from .live_protocol import check_protocol_args

        proto_out = check_protocol_args(args)
    elif args.livelink_in is not None:
        if args.model:
            raise FaceMapError("--livelink-in receives Live Link Face packets and needs no model (leave MODEL out)")
        for flag, given in (("--save-video", args.save_video), ("--livelink-out", args.livelink_out),
                            ("--landmarks-out", args.landmarks_out)):
            if given:
                raise FaceMapError(f"{flag} needs a camera or a video (--camera, --video), not --livelink-in")
    elif not args.model:
        raise FaceMapError("a model is needed to track (facemap live MODEL.npz --camera 0); to record a new "
                           "person's training video with the prompts, give --protocol P.json --save-video V.mp4")
    if args.landmarks_out and not args.record:
        raise FaceMapError("--landmarks-out goes with --record")
    if args.loop and not args.video:
        raise FaceMapError("--loop plays a --video again at its end; it needs --video")
    if args.size and not args.camera:
        raise FaceMapError("--size is the frame size asked of a --camera")
    if args.size:
        _size(args.size)
    rec = common.check_suffix(args.record, (".csv",), "--record") if args.record else None
    lm = common.check_suffix(args.landmarks_out, (".csv",), "--landmarks-out") if args.landmarks_out else None
    vid = common.check_suffix(args.save_video, (".mp4", ".webm", ".avi"), "--save-video") if args.save_video else None
    common.check_distinct(rec, lm, vid, proto_out)
    common.check_outputs(args.force, rec, lm, vid, proto_out)


class _Status:
    """The status line on stderr: rewritten in place on a terminal, silent otherwise."""

    def __init__(self, quiet: bool):
        self.on = not quiet and sys.stderr.isatty()
        self._last = 0.0

    def show(self, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if self.on and (force or now - self._last >= 0.25):
            self._last = now
            print(f"\r{text[:160]:<100}", end="", file=sys.stderr, flush=True)

    def end(self) -> None:
        if self.on:
            print(file=sys.stderr, flush=True)


def cmd_live(args: argparse.Namespace) -> int:
    _check_args(args)
    if args.livelink_in is not None:
        return _livelink_in(args)
    if args.protocol:
        from .live_protocol import record_prompted

        return record_prompted(args, _source(args), _Status(args.quiet))
    return _track(args)


def _source(args: argparse.Namespace) -> FrameSource:
    from ..live.sources import CameraSource, VideoSource, parse_camera

    if args.video:
        return VideoSource(args.video, fps=args.fps, loop=args.loop)
    w, h = _size(args.size) if args.size else (None, None)
    return CameraSource(parse_camera(args.camera), w, h, args.fps)


def _size(text: str) -> tuple[int, int]:
    return common.parse_size(text, "--size", "640x480", (16, 16))


def _track(args: argparse.Namespace) -> int:
    from ..io.video import VideoWriter
    from ..live.livelink import LiveLinkOut, LiveLinkSender, parse_address
    from ..live.pipeline import LivePipeline
    from ..live.preview import PreviewDrawer, status_text
    from ..live.smoothing import LiveFilterSettings
    from ..live.window import PreviewWindow, display_available
    from ..model.storage import load_model

    model = load_model(args.model)
    source = _source(args).open()
    settings = dataclasses.replace(LiveFilterSettings(), smooth=not args.no_filter, hold_s=args.hold,
                                   ease_s=args.ease)
    want_window = not args.no_preview and display_available()
    pipeline = LivePipeline(model, source, settings, keep_images=want_window)
    sender = video = None
    status = _Status(args.quiet)
    interrupted = False
    try:
        if args.livelink_out:
            host, port = parse_address(args.livelink_out)
            sender = LiveLinkSender(host, port, subject=args.subject, fps=source.fps)
            pipeline.add_sink(LiveLinkOut(pipeline.actions, sender))
        if args.save_video:
            video = VideoWriter(args.save_video, source.fps, source.size)
            source.on_grab(lambda frame: video.write(frame.image))
        if args.record:
            pipeline.record(args.record, landmarks=args.landmarks_out)
        pipeline.start(max_frames=args.frames, max_seconds=args.seconds)
        if want_window:
            drawer = PreviewDrawer(model)
            shown: list[object] = [None]  # the sample last drawn
            window = PreviewWindow(f"FaceMap live: {Path(args.model).name}")

            def poll() -> np.ndarray | None | bool:
                if not pipeline.running:
                    return False
                sample = pipeline.latest()
                if sample is None or sample is shown[0]:
                    return None
                shown[0] = sample
                return drawer.draw(sample, pipeline.stats)

            window.loop(poll)
        else:
            while pipeline.running:
                sample = pipeline.latest()
                if sample is not None:
                    status.show(status_text(sample, pipeline.stats))
                time.sleep(0.05)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        pipeline.stop()  # ends the run, whose end renames the recording into place (or, if empty, removes it)
        if pipeline.recording:  # never started
            pipeline.stop_recording()
        status.end()
        if video is not None:
            video.close() if video.n else video.abort()
        if sender is not None:
            sender.close()
    if pipeline.error is not None and not isinstance(pipeline.error, KeyboardInterrupt):
        raise pipeline.error
    _summary(args, pipeline, source, video, sender, interrupted)
    return 0


def _summary(args: argparse.Namespace, pipeline: LivePipeline, source: FrameSource, video: VideoWriter | None,
             sender: LiveLinkSender | None, interrupted: bool) -> None:
    st = pipeline.stats
    how = " (stopped by Ctrl-C)" if interrupted else ""
    print(f"tracked {st.samples} of {st.grabbed} frames in {st.elapsed:.1f} s{how}: {st.dropped} dropped, "
          f"{st.lost} lost, {st.detections} detection(s); latency median {st.latency_ms(50):.0f} ms, "
          f"95th percentile {st.latency_ms(95):.0f} ms")
    if args.record:
        print(f"  trajectories {args.record}" + (f", landmarks {args.landmarks_out}" if args.landmarks_out else "")
              if st.samples else "  nothing was tracked: no trajectories written")
    if video is not None:
        print(f"  video        {args.save_video} ({video.n} frames at {source.fps:g} fps)" if video.n
              else "  no frame was grabbed: no video written")
    if sender is not None:
        print(f"  Live Link    {sender.sent} packets to {sender.address[0]}:{sender.address[1]} "
              f"(subject {sender.subject})")


def _livelink_in(args: argparse.Namespace) -> int:
    from ..live.livelink import LiveLinkReceiver, LiveLinkTake, parse_address

    host, port = parse_address(args.livelink_in, default_host="0.0.0.0")
    take = LiveLinkTake(limit=args.frames)
    receiver = LiveLinkReceiver(port, host)
    if args.record:
        receiver.on_packet(take.add)
    status = _Status(args.quiet)
    t0 = time.monotonic()
    interrupted = False
    receiver.start()
    try:
        while True:
            got = receiver.latest()
            if got is not None:
                p = got[0]
                status.show(f"{receiver.received} packets from {p.subject!r}, {len(take)} recorded, "
                            f"{'face' if p.values is not None else 'no face'}")
            if args.seconds is not None and time.monotonic() - t0 >= args.seconds:
                break
            if args.frames is not None and (len(take) if args.record else receiver.received) >= args.frames:
                break
            time.sleep(0.02)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        receiver.stop()
        status.end()
    how = " (stopped by Ctrl-C)" if interrupted else ""
    print(f"received {receiver.received} Live Link Face packets on port {receiver.port}{how}, "
          f"{receiver.rejected} malformed")
    if args.record:
        if len(take):
            take.write(args.record)
            print(f"  Live Link Face CSV {args.record} ({len(take)} frames at {take.rate:g} fps)")
        else:
            print("  no packet with a face arrived: no CSV written")
    return 0


def register(subparsers: Any) -> None:
    """Add the ``live`` command to an argparse subparsers object."""
    p = subparsers.add_parser("live", help="track a camera live: preview, record, Live Link out (and in)",
                              description=LIVE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", metavar="MODEL.npz", nargs="?", default=None,
                   help="the person's model (facemap build); not with --livelink-in or --protocol")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--camera", metavar="N|URL", help="an OpenCV camera index (0 is the first) or a stream URL")
    src.add_argument("--video", metavar="FILE", help="a video played in real time as a stand-in camera")
    src.add_argument("--livelink-in", metavar="[HOST:]PORT", nargs="?", const="11111", default=None,
                     help="receive Live Link Face packets on this UDP port (default 11111) instead of tracking")
    p.add_argument("--fps", type=float, default=None,
                   help="the video's playback rate (default its own), or the rate asked of the camera")
    p.add_argument("--size", metavar="WxH", default=None, help="the frame size asked of the camera")
    p.add_argument("--loop", action="store_true", help="play the --video again at its end")
    p.add_argument("--record", metavar="TAKE.csv", default=None,
                   help="write the trajectories CSV of `facemap fit` (with --livelink-in: a Live Link Face CSV)")
    p.add_argument("--landmarks-out", metavar="L.csv", default=None,
                   help="with --record, also write the fitted landmarks (as `facemap fit --landmarks-out`)")
    p.add_argument("--save-video", metavar="V.mp4", default=None, help="keep every frame the camera delivered")
    p.add_argument("--livelink-out", metavar="[HOST:]PORT", nargs="?", const="127.0.0.1:11111", default=None,
                   help="send Live Link Face packets (default 127.0.0.1:11111)")
    p.add_argument("--subject", default="FaceMap", help="the Live Link subject name sent (default FaceMap)")
    p.add_argument("--no-preview", action="store_true", help="no window: a status line on the terminal")
    p.add_argument("--no-filter", action="store_true",
                   help="show and send the tracker's raw values (the lost-face hold and ease still apply)")
    p.add_argument("--hold", type=float, default=0.3, metavar="S",
                   help="seconds a lost face's last values are held (default 0.3)")
    p.add_argument("--ease", type=float, default=0.5, metavar="S",
                   help="seconds they then take to ease to neutral (default 0.5)")
    p.add_argument("--seconds", type=float, default=None,
                   help="stop after this many seconds")
    p.add_argument("--frames", type=int, default=None,
                   help="stop after this many tracked frames (with --livelink-in: packets)")
    p.add_argument("--protocol", metavar="P.json", default=None,
                   help="record a training video (--save-video, no model) with this protocol's prompts "
                        "(`facemap protocol`); its protocol as it ran goes beside it")
    common.add_force(p)
    p.set_defaults(func=cmd_live)


__all__ = ["register", "cmd_live"]
