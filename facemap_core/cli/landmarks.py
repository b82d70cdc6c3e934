"""``facemap landmarks`` and ``facemap label``: registered on the main CLI by ``register``.

Each handler takes the parsed ``argparse.Namespace`` and returns an exit code;
user errors are raised as FaceMapError (the main CLI prints them as one line).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FaceMapError
from ..io.files import check_writable
from ..io.landmark_formats import read_landmarks, write_landmarks
from ..io.landmark_set import LandmarkSet, check_in_image
from . import common

LANDMARKS_HELP = """\
Find 68 iBUG landmarks in every frame of VIDEO with dlib (the optional
'landmarks' extra: .venv/bin/pip install '.[landmarks]'). Frames with no face
are written as missing (an empty row in a CSV, "points": null in JSON, no file
in a .pts folder). The output format follows -o's extension: .csv (FaceMap
layout: frame,x_0..x_67,y_0..y_67), .json, or a folder of .pts files.
Licence: dlib's 68-point model is for research use only (trained on iBUG 300-W).
"""

LABEL_HELP = """\
Propose which frames of VIDEO show which action of Table 1, from the geometry
of its landmarks relative to a neutral frame (brow height over the eyes, brow
obliqueness and spacing, mouth-corner spread and height, nose-to-lip distance),
and write them as a labels file for review. Landmarks may be in any format
FaceMap reads (.csv, OpenFace .csv, .json, .pts or a folder of .pts files).
With --sheets DIR, writes a contact sheet PNG for each proposed segment.
"""


def register(subparsers: Any) -> None:
    """Add the ``landmarks`` and ``label`` commands to an argparse subparsers object."""
    p = subparsers.add_parser("landmarks", help="automatic 68-point landmarks (optional 'landmarks' extra)",
                              description=LANDMARKS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("video", metavar="VIDEO", help="the video file")
    p.add_argument("-o", "--output", required=True, metavar="L.csv",
                   help="landmarks file to write (.csv, .json, or a folder for .pts files)")
    p.add_argument("--max-frames", type=int, default=None, metavar="N", help="stop after N frames")
    common.add_force(p)
    p.set_defaults(func=cmd_landmarks)

    q = subparsers.add_parser("label", help="propose action labels from landmark geometry",
                              description=LABEL_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("video", metavar="VIDEO", help="the video the landmarks belong to")
    q.add_argument("--landmarks", required=True, metavar="L.csv", help="its landmarks (68 or 77 points, "
                                                                         "iBUG 68 order)")
    q.add_argument("-o", "--output", required=True, metavar="labels.json", help="labels file to write")
    q.add_argument("--neutral", type=int, default=None, metavar="FRAME",
                   help="the neutral frame (default: the frame nearest the take's median shape)")
    q.add_argument("--sheets", default=None, metavar="DIR", help="write a contact sheet PNG per segment here")
    q.add_argument("--measures", default=None, metavar="M.csv",
                   help="also write the per-frame geometric measures and action scores as CSV")
    q.add_argument("--scheme", default=None, help="landmark scheme, checked against the point count as in "
                                                  "facemap build (default: ibug68 for 68 points, facemap77 for 77)")
    q.add_argument("--high", type=float, default=0.04, help="score a segment must reach, in inter-ocular "
                                                            "distances (default 0.04)")
    q.add_argument("--low", type=float, default=0.02, help="score a segment stays above (default 0.02)")
    q.add_argument("--min-length", type=int, default=6, metavar="FRAMES", help="shortest segment (default 6)")
    common.add_force(q)
    q.set_defaults(func=cmd_label)


def cmd_landmarks(args: argparse.Namespace) -> int:
    from ..annotate.autolandmarks import LICENCE_NOTE, detect_landmarks_video, load_dlib, predictor_model_path

    out = Path(args.output)
    if out.suffix.lower() in (".csv", ".json"):
        check_writable(out)
    elif out.suffix:
        raise FaceMapError("unknown landmarks format: use .csv, .json, or a folder (no extension) for .pts files",
                           out)
    common.check_output_path(getattr(args, "force", False), out, ["*.pts"])
    load_dlib()
    predictor_model_path()
    ls = detect_landmarks_video(args.video, progress=True, max_frames=args.max_frames)
    write_landmarks(out, ls)
    n_missing = int(ls.missing.sum())
    print(f"{args.video}: {ls.n_frames} frames, {ls.n_frames - n_missing} with a face, {n_missing} without "
          f"(missing) -> {out}")
    print(LICENCE_NOTE)
    return 0


def _load_for_video(landmarks_path: str | Path, video_path: str | Path) -> tuple[LandmarkSet, tuple[int, int]]:
    from ..io.video import VideoReader, count_frames

    ls = read_landmarks(landmarks_path)
    if ls.n_points < 68:
        path, _ = ls.location(0)
        raise FaceMapError(f"labelling needs 68 (or 77) landmarks in iBUG 68 order; the file has {ls.n_points}",
                           path)
    reader = VideoReader(video_path)
    size = reader.size
    count = reader.frame_count
    reader.close()
    check_in_image(ls, size[0], size[1])
    if count <= 0 or int(ls.frames[-1]) >= count:
        count = count_frames(video_path)  # the container's count is missing or short: decode to be sure
    full = ls.reindex(count)
    return full, size


#: the contact sheets ``--sheets`` writes: ``<action>_<start>-<end>.png`` and ``neutral.png``
SHEET_FILES = ["*_??????-??????.png", "neutral.png"]


def cmd_label(args: argparse.Namespace) -> int:
    from ..annotate.labelling import LabelProposal, propose_labels, write_measures_csv
    from ..annotate.sheets import write_contact_sheets
    from ..io.labels import validate_labels, write_labels
    from ..model.build import resolve_scheme

    force = getattr(args, "force", False)
    common.check_distinct(args.output, args.measures)
    common.check_outputs(force, args.output, args.measures,
                         folders={args.sheets: SHEET_FILES} if args.sheets else None)
    if not args.low < args.high:
        raise FaceMapError(f"--low ({args.low}) must be below --high ({args.high})")
    ls, _ = _load_for_video(args.landmarks, args.video)
    scheme = resolve_scheme(args.scheme, ls.n_points, args.landmarks) if args.scheme else None
    if args.neutral is not None:
        if not 0 <= args.neutral < ls.n_frames:
            raise FaceMapError(f"--neutral {args.neutral} is outside the video's frames 0..{ls.n_frames - 1}")
        if ls.missing[args.neutral]:
            path, line = ls.location(args.neutral)
            raise FaceMapError(f"--neutral {args.neutral}: that frame has no landmarks", path, line)
    prop: LabelProposal = propose_labels(ls.points, scheme, args.neutral, high=args.high, low=args.low,
                                         min_length=args.min_length)
    n_segments = sum(len(v) for k, v in prop.labels.items() if k != "neutral")
    if n_segments == 0:
        raise FaceMapError(f"no action segments found (scores never reach --high {args.high} inter-ocular "
                           f"distances for {args.min_length} frames); try a lower --high or another --neutral",
                           args.landmarks)
    meta = {"proposed_by": "facemap label", "video": str(args.video), "landmarks": str(args.landmarks),
            "neutral_frame": prop.neutral_frame, "note": "automatic proposals: review before building a model"}
    labels = {k: [(int(a), int(b)) for a, b in v] for k, v in prop.labels.items()}
    validate_labels({"format": "facemap-labels", "version": 1,
                     "actions": {k: [list(r) for r in v] for k, v in labels.items()}}, args.output)
    write_labels(args.output, labels, **meta)
    if args.measures:
        write_measures_csv(args.measures, prop)
    print(prop.summary())
    print(f"-> {args.output}")
    if args.sheets:
        sheets = write_contact_sheets(args.video, ls.points, prop.labels, args.sheets, prop.neutral_frame)
        print(f"{len(sheets)} contact sheet(s) -> {args.sheets}")
    missing = int(np.sum(ls.missing))
    if missing:
        print(f"note: {missing} frame(s) have no landmarks and are in no segment")
    return 0
