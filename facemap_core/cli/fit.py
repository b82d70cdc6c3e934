"""``facemap fit``: track a face through a video with its person's model, no landmarks needed (§3.2)."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from ..errors import FaceMapError
from . import common

FIT_HELP = """\
Track the face through VIDEO with the person's model and write its action
trajectories (frame, time_s, the ten actions of Table 1, then the extended and
your own actions the model was built with, quality, lost, and the head pose:
head_roll, head_yaw, head_pitch in degrees, head_x, head_y, head_scale in
pixels; NaN on lost frames; docs/formats.md says how). The blinks are read from
the model and from the fitted lids (docs/method.md).

The face is found with OpenCV's Haar cascade, the model's mean shape is
placed in the box, and the model is fitted by a project-out inverse
compositional AAM search over two resolutions (pose, shape, appearance).
Each frame starts from the previous frame's fit; a fit is scored by its
texture residual (quality = 1 - residual), and a lost face is detected again.

Lost frames have lost=1 and quality 0. Their values are never invented:
--lost nan (default) writes NaN, --lost hold repeats the last tracked frame's
values (NaN before the first tracked frame).

A model built with no labels (--standard) tracks as well, but has no action
modes: its action columns are NaN (use --landmarks-out / --params-out).

A video that stops at a decoding fault keeps every frame read before it: the
outputs are written, then the fault is reported and the exit status is 2.
"""


def cmd_fit(args: argparse.Namespace) -> int:
    from ..fit.threads import set_threads
    from ..fit.track import PARAMS_SUFFIXES, TrackWriter
    from ..fit.tracking import fit_video
    from ..io.video import VideoReader
    from ..model.storage import load_model

    if args.threads is not None:
        if args.threads < 1:
            raise FaceMapError(f"--threads must be at least 1, got {args.threads}")
        set_threads(args.threads)
    model = load_model(args.model)
    out = common.check_suffix(args.output, (".csv",), "the trajectories file (-o)")
    lm = common.check_suffix(args.landmarks_out, (".csv",), "--landmarks-out") if args.landmarks_out else None
    pc = common.check_suffix(args.params_out, PARAMS_SUFFIXES, "--params-out") if args.params_out else None
    common.check_distinct(out, lm, pc)
    common.check_outputs(args.force, out, lm, pc)
    reader = VideoReader(args.video)
    no_actions = not model.has_action_modes
    writer = TrackWriter.for_model(out, model, reader.size, landmarks=lm, params=pc)
    t0 = time.perf_counter()
    try:
        track = fit_video(model, reader, lost=args.lost, smooth=args.smooth, keep=False, sink=writer,
                          progress=True, threads=args.threads)
    except BaseException:
        writer.abort()
        raise
    writer.close()
    dt = time.perf_counter() - t0
    n = track.frames_read
    lost = track.stats.get("lost", 0)
    print(f"tracked {n - lost} of {n} frames ({lost} lost, {100.0 * lost / max(n, 1):.1f}%), "
          f"{track.detections} detection(s), {n / max(dt, 1e-9):.0f} frames/s -> {out}")
    if no_actions:
        print("  note: the model has no action modes (built without labels): its action columns are NaN")
    for p, what in ((lm, "landmarks"), (pc, "parameters")):
        if p is not None:
            print(f"  {what:<10} {p}")
    span = _outside_span(model, track)
    if span is not None:
        print(f"warning: {args.video}: {span}", file=sys.stderr)
    if track.truncated:
        expected = f" of the {reader.frame_count} the file declares" if reader.frame_count else ""
        raise FaceMapError(f"the video is corrupt or truncated: decoding stopped after {n} frames{expected}; "
                           f"those {n} frames were fitted and written", args.video)
    return 0


def _outside_span(model: Any, track: Any) -> str | None:
    """The warning's text where the take lies outside what the model spans (``model.fit_quality``), else None."""
    from ..model.fit_quality import outside_span

    found = None if track.fit_quality is None else outside_span(model, track.fit_quality)
    return None if found is None else found.message()


def register(subparsers: Any) -> None:
    """Add the ``fit`` command to an argparse subparsers object."""
    p = subparsers.add_parser("fit", help="track a face in a video with its model (no landmarks needed)",
                              description=FIT_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", metavar="MODEL.npz", help="the person's model (facemap build)")
    p.add_argument("video", metavar="VIDEO", help="the video to track")
    p.add_argument("-o", "--output", required=True, metavar="TRAJ.csv", help="trajectories CSV to write")
    p.add_argument("--landmarks-out", default=None, metavar="L.csv",
                   help="also write the fitted landmarks (landmarks CSV layout; empty cells on lost frames)")
    p.add_argument("--params-out", default=None, metavar="C.npz|C.csv",
                   help=common.PARAMS_HELP)
    p.add_argument("--lost", choices=("nan", "hold"), default="nan",
                   help="values on lost frames: NaN (default) or the last tracked frame's, held")
    p.add_argument("--smooth", action="store_true",
                   help="One Euro filter over c and the landmarks (off by default: raw trajectories are better)")
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="threads: OpenCV's thread count, and with 2 or more, video decoding runs in its own "
                        "thread beside the fitting (default: OpenCV's default, decoding in line)")
    common.add_force(p)
    p.set_defaults(func=cmd_fit)


__all__ = ["register", "cmd_fit"]
