"""``facemap annotate``: registered on the main CLI by ``register``.

The handler takes the parsed ``argparse.Namespace`` and returns an exit code;
user errors are raised as FaceMapError (the main CLI prints them as one line).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import FaceMapError
from ..io.files import check_writable
from . import common

ANNOTATE_HELP = """\
Semi-automatic annotation (§2): propagate the landmarks of a few keyframes of
VIDEO to every frame.

K.csv holds the keyframes' rows only, in the landmarks CSV layout
(frame,x_0..x_{n-1},y_0..y_{n-1}; any format FaceMap reads will do). A
standard model is built from the keyframes (grey-level, its shapes augmented
with small generic face movements so that even one keyframe gives a usable
model), tracked forwards and backwards from every keyframe, then rebuilt from
the well-fitted frames and tracked again (--rounds). The keyframes' own
landmarks are written unchanged; frames where the face was lost are written as
missing (empty rows), or left out with --omit-lost (for facemap build).

With --report DIR: review.csv (every frame ranked worst first by fit
quality), review.png (contact sheet of the worst frames with their
landmarks), quality.png and annotate.json. To correct the annotation, add the
worst frames' landmarks to K.csv as keyframes and run again.
"""


def register(subparsers: Any) -> None:
    """Add the ``annotate`` command to an argparse subparsers object."""
    p = subparsers.add_parser("annotate", help="propagate keyframe landmarks through a video (semi-automatic)",
                              description=ANNOTATE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("video", metavar="VIDEO", help="the video file")
    p.add_argument("--keyframes", required=True, metavar="K.csv",
                   help="landmarks of the keyframes only (landmarks CSV layout, or .json / .pts)")
    p.add_argument("-o", "--output", required=True, metavar="L.csv",
                   help="landmarks of every frame to write (.csv, .json, or a folder for .pts files)")
    p.add_argument("--scheme", default=None, help="landmark scheme (default: ibug68 for 68 points, facemap77 "
                                                  "for 77, or a scheme JSON file)")
    p.add_argument("--rounds", type=int, default=2, metavar="N",
                   help="model-building and tracking rounds (default 2)")
    p.add_argument("--augment", type=int, default=None, metavar="N",
                   help="augmented shapes per keyframe in round 1 (default 12; 0 = keyframes only)")
    p.add_argument("--omit-lost", action="store_true",
                   help="leave lost frames out of the output instead of writing them as missing (empty rows): "
                        "facemap build needs landmarks on every frame it is given")
    p.add_argument("--lost-residual", type=float, default=None, metavar="R",
                   help="a fit is lost when its texture residual is over max(R, 5 x the median) (default 0.15, "
                        "as facemap fit); a larger R keeps fits through partial occlusion, to check in the review")
    p.add_argument("--deinterlace", action="store_true",
                   help="track on each frame's first field, line-doubled (interlaced video: no combing)")
    p.add_argument("--report", default=None, metavar="DIR", help="write the review files here")
    p.add_argument("--sheet-frames", type=int, default=24, metavar="N",
                   help="frames on the contact sheet (default 24)")
    p.add_argument("--show", type=int, default=10, metavar="N", help="worst frames to list on the terminal "
                                                                     "(default 10)")
    common.add_force(p)
    p.set_defaults(func=cmd_annotate)


REVIEW_FILES = ["review.csv", "review.png", "quality.png", "annotate.json"]


def _check_output(path: str | Path) -> Path:
    out = Path(path)
    ext = out.suffix.lower()
    if ext in (".csv", ".json"):
        check_writable(out)
    elif ext:
        raise FaceMapError("unknown landmarks format: use .csv, .json, or a folder (no extension) for .pts files",
                           out)
    return out


def cmd_annotate(args: argparse.Namespace) -> int:
    from ..annotate.annotation import annotate_video
    from ..annotate.propagate import LOST
    from ..annotate.review import summary, write_annotation, write_review
    from ..fit.tracking import DEFAULT_MAX_RESIDUAL

    out = _check_output(args.output)
    if args.rounds < 1:
        raise FaceMapError(f"--rounds must be at least 1, got {args.rounds}")
    if args.augment is not None and args.augment < 0:
        raise FaceMapError(f"--augment must be 0 or more, got {args.augment}")
    if args.report and Path(args.report).exists() and not Path(args.report).is_dir():
        raise FaceMapError("report path exists and is not a folder", args.report)
    if not Path(args.keyframes).exists():
        raise FaceMapError("no such keyframes file", args.keyframes)
    common.check_output_path(args.force, out, ["*.pts"])
    if args.report:
        common.check_outputs(args.force, folders={args.report: REVIEW_FILES})
    options = {}
    if args.lost_residual is not None:
        if not 0.0 < args.lost_residual < 1.0:
            raise FaceMapError(f"--lost-residual must be between 0 and 1, got {args.lost_residual}")
        options = {"lost_residual": args.lost_residual,
                   "max_residual": max(DEFAULT_MAX_RESIDUAL, args.lost_residual)}

    ann = annotate_video(args.video, args.keyframes, args.scheme, rounds=args.rounds, augment=args.augment,
                         progress=True, log=print, deinterlace=args.deinterlace, **options)
    write_annotation(out, ann, omit_lost=args.omit_lost)
    s = summary(ann)
    print(f"{args.video}: {s['frames']} frames from {len(ann.keyframes)} keyframe(s): {s['tracked']} tracked, "
          f"{s['lost']} lost ({'left out' if args.omit_lost else 'written as missing'}), {s['flagged']} flagged for review -> {out}")
    worst = ann.review_order()[:max(args.show, 0)]
    if len(worst):
        q = ann.quality
        shown = ", ".join(f"{int(f)} ({'lost' if ann.status[f] == LOST else f'q {q[f]:.3f}'})" for f in worst)
        print(f"frames worth checking, worst first: {shown}")
    if args.report:
        paths = write_review(args.report, ann, args.video, n_sheet=args.sheet_frames)
        print(f"review written to {args.report}/ ({', '.join(p.name for p in paths.values())})")
    if ann.n_lost:
        print("note: to fix lost or poor frames, add their landmarks to the keyframes file and run again")
    return 0
