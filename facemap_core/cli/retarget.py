"""The ``facemap retarget`` and ``facemap montage`` commands (§3.2, Fig. 9).

``register(subparsers)`` adds both; ``cli.main`` prints a ``FaceMapError`` as
one line and exits with status 2.
"""

from __future__ import annotations

import argparse

from ..errors import FaceMapError
from . import common


def cmd_retarget(args: argparse.Namespace) -> int:
    from ..targets.retarget import retarget_video

    size = common.parse_size(args.size, "size", "256x256", (64, 64), (8192, 8192)) if args.size else None
    if args.background_landmarks and not args.background:
        raise FaceMapError("--background-landmarks needs --background")
    common.check_outputs(args.force, args.output, args.landmarks_out,
                         folders={args.png_dir: ["frame_*.png"]} if args.png_dir else None)
    summary = retarget_video(args.traj, args.model, args.output, background=args.background, size=size,
                             png_dir=args.png_dir, landmarks_out=args.landmarks_out, readout=args.readout,
                             background_landmarks=args.background_landmarks, background_frame=args.background_frame,
                             offset=args.brightness, gain=args.contrast, source_model=args.source_model,
                             fps=args.fps, refine=args.refine)
    print("\n".join(summary.lines()))
    return 0


def cmd_montage(args: argparse.Namespace) -> int:
    from ..targets.montage import montage, parse_frames

    frames = parse_frames(args.frames) if args.frames else None
    titles = [t.strip() for t in args.titles.split(",")] if args.titles else None
    common.check_outputs(args.force, args.output,
                         folders={args.png_dir: ["montage_*.png", "fig9_montage.png"]} if args.png_dir else None)
    summary = montage(args.source, args.target, args.head, args.output, args.png_dir, frames=frames, titles=titles,
                      head_start=args.head_start, head_fps=args.head_fps)
    print("\n".join(summary.lines()))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    r = subparsers.add_parser(
        "retarget", help="drive another person's appearance model with a performance's trajectories (§3.2)",
        description="Apply action trajectories (from `facemap project` or `facemap fit` on the source person) to "
                    "the target person's action modes, within the target's own training limits, and render each "
                    "frame: shape and texture from the target model, warped from its mean shape and composited "
                    "onto a plain backdrop or a background image.")
    r.add_argument("traj", metavar="TRAJ.csv", help="trajectories file (CSV or JSON)")
    r.add_argument("--model", required=True, metavar="TARGET.npz", help="the target person's action-specific model")
    r.add_argument("-o", "--output", required=True, metavar="OUT.mp4", help="video to write")
    r.add_argument("--png-dir", metavar="DIR", help="also write each frame as DIR/frame_0000.png ..")
    r.add_argument("--landmarks-out", metavar="L.csv",
                   help="also write the synthesised landmarks (image pixels, one row per video frame)")
    r.add_argument("--readout", choices=["directions", "mode"], default=None,
                   help="inverse of which read-out: 'directions' (FaceMap's default) or 'mode' (the paper's one "
                        "mode per action); default: the target model's own")
    r.add_argument("--source-model", metavar="SOURCE.npz",
                   help="the model the trajectories came from: checks that both use the same landmark scheme")
    r.add_argument("--background", metavar="IMG_OR_VIDEO",
                   help="composite onto this image (or a frame of this video, see --background-frame) instead of "
                        "a plain backdrop")
    r.add_argument("--background-frame", type=int, default=0, metavar="N",
                   help="with a video --background: which frame (default 0); also the row of --background-landmarks")
    r.add_argument("--background-landmarks", metavar="L.csv",
                   help="landmarks of the face in the background (e.g. the target's training landmarks): the face "
                        "is placed over it and takes its brightness and contrast")
    r.add_argument("--size", metavar="WxH", default=None,
                   help="output size (default: the background's, else 256x256, the face centred upright)")
    r.add_argument("--fps", type=float, default=None, help="frame rate (default: the trajectories')")
    r.add_argument("--brightness", type=float, default=None, metavar="MEAN",
                   help="texture mean in [0, 1] (default: from the background's face, else 0.45)")
    r.add_argument("--contrast", type=float, default=None, metavar="SD",
                   help="texture standard deviation in [0, 1] units (default: from the background's face, else 0.13)")
    r.add_argument("--refine", type=int, default=2, metavar="N",
                   help="closed-loop texture corrections per frame, undoing resampling blur (default 2; 0 = off)")
    common.add_force(r)
    r.set_defaults(func=cmd_retarget)

    m = subparsers.add_parser(
        "montage", help="side-by-side video and PNGs: source | target model | 3D head (Fig. 9)",
        description="Put the source video, the retargeted target video and (optionally) the Blender head render "
                    "side by side, with titles, as a video; with --png-dir also write chosen frames as PNG and the "
                    "Fig. 9 sheet (one row per face, one column per frame).")
    m.add_argument("source", metavar="SOURCE.mp4", help="the performer's video")
    m.add_argument("target", metavar="TARGET.mp4", help="the retargeted video (`facemap retarget`)")
    m.add_argument("--head", metavar="DIR_OR_VIDEO",
                   help="head render frames: a folder of numbered PNGs (`facemap keyframe --render`) or a video; "
                        "omit for two columns")
    m.add_argument("-o", "--output", required=True, metavar="MONTAGE.mp4", help="video to write")
    m.add_argument("--png-dir", metavar="DIR", help="write montage_NNNN.png for --frames and fig9_montage.png here")
    m.add_argument("--frames", metavar="LIST",
                   help="frames for the PNGs and the sheet, e.g. 0,40,80 or 0:149:30 (default: 6 evenly spaced)")
    m.add_argument("--titles", metavar="A,B[,C]", help="panel titles, comma-separated")
    m.add_argument("--head-start", type=int, default=None, metavar="N",
                   help="head PNG number of source frame 0 (default 1, Blender's first frame; 0 if there is a "
                        "frame 0)")
    m.add_argument("--head-fps", type=float, default=None,
                   help="frame rate of the head PNGs if they were retimed (e.g. 24); default: one per source frame")
    common.add_force(m)
    m.set_defaults(func=cmd_montage)
