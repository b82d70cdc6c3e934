"""``facemap landmarks`` and ``facemap label``: registered on the main CLI by ``register``.

Each handler takes the parsed ``argparse.Namespace`` and returns an exit code;
user errors are raised as FaceMapError (the main CLI prints them as one line).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ..annotate.clip import clip_landmarks, write_proposal
from ..annotate.rules import DEFAULT as LABELS  # the proposals' thresholds, chosen across people
from ..errors import FaceMapError
from ..io.files import check_writable
from ..io.landmark_formats import write_landmarks
from ..io.landmark_set import LandmarkSet
from ..model.schemes import Scheme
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
of its landmarks (brow height over the eyes, brow obliqueness and spacing,
mouth-corner spread, height and asymmetry, nose-to-lip distance), and write
them as a labels file for review. Landmarks may be in any format FaceMap reads
(.csv, OpenFace .csv, .json, .pts or a folder of .pts files).

Each clip gets its own neutral frame (the shape the face keeps returning to,
with the mouth closed), and every measure is taken from it (with --local-rest,
from its local rest level: the neutral stretches nearest in time). Several clips (VIDEO... with one
--landmarks file each) are labelled as one take, clip after clip, numbered as
facemap build numbers several clips. A take is also split where the face
jumps (clips joined into one video). Frames proposed for two opposing actions
(a brow raised and lowered, smile and frown) go to one of them and are listed
as flags in the labels file; a neutral frame that does not look neutral
(mouth open, brows away from the take's rest) is warned about, and so is a
take with no neutral face at all (the face never rests, or the brows never
relax), with what to record instead.
With --sheets DIR, writes a contact sheet PNG for each proposed segment, each
beside its nearest neutral frame.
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
    q.add_argument("video", metavar="VIDEO", nargs="+", help="the video (or clips) the landmarks belong to")
    q.add_argument("--landmarks", required=True, nargs="+", metavar="L.csv",
                   help="its landmarks (68 or 77 points, iBUG 68 order), one file per VIDEO")
    q.add_argument("-o", "--output", required=True, metavar="labels.json", help="labels file to write")
    q.add_argument("--neutral", type=int, nargs="+", default=None, metavar="FRAME",
                   help="the neutral frame, one per VIDEO, in its own frame numbers (default: picked per clip)")
    q.add_argument("--single-neutral", action="store_true",
                   help="one neutral frame per clip and no split at jumps (clips joined into one video)")
    q.add_argument("--local-rest", action="store_true",
                   help="measure every frame from its local rest level (the neutral stretches nearest in time), "
                        "for a take whose rest drifts; off by default: a long, subtle expression becomes part of "
                        "the rest (on person_c_take1 it cut the smile trajectory's r from 0.63 to 0.40)")
    q.add_argument("--sheets", default=None, metavar="DIR", help="write a contact sheet PNG per segment here")
    q.add_argument("--measures", default=None, metavar="M.csv",
                   help="also write the per-frame geometric measures and action scores as CSV")
    q.add_argument("--scheme", default=None, help="landmark scheme, checked against the point count as in "
                                                  "facemap build (default: ibug68 for 68 points, facemap77 for 77)")
    q.add_argument("--high", type=float, default=LABELS.high, help="score a segment must reach, in inter-ocular "
                                                                   f"distances (default {LABELS.high})")
    q.add_argument("--low", type=float, default=LABELS.low, help=f"score a segment stays above (default {LABELS.low})")
    q.add_argument("--min-length", type=int, default=LABELS.min_length, metavar="FRAMES",
                   help=f"shortest segment (default {LABELS.min_length})")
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


#: the contact sheets ``--sheets`` writes: ``<action>_<start>-<end>.png`` and ``neutral.png`` (``clip<k>_``
#: before each name when there are several clips)
SHEET_FILES = ["*_??????-??????.png", "neutral.png", "clip*_neutral.png"]


def _clips(args: argparse.Namespace, scheme: Scheme | None) -> list[tuple[str, str, LandmarkSet]]:
    """(video, landmarks, landmarks reindexed to the video's frames) per clip, checked."""
    videos, marks = list(args.video), list(args.landmarks)
    if len(videos) != len(marks):
        raise FaceMapError(f"{len(videos)} video(s) but {len(marks)} landmarks file(s): give one --landmarks "
                           "file per VIDEO, in the same order")
    if args.neutral is not None and len(args.neutral) != len(videos):
        raise FaceMapError(f"--neutral: give one frame per VIDEO ({len(videos)}), got {len(args.neutral)}")
    out = []
    for k, (v, lm) in enumerate(zip(videos, marks)):
        ls, _ = clip_landmarks(lm, v, scheme)
        if args.neutral is not None:
            f = args.neutral[k]
            where = f" (clip {k + 1}, {Path(v).name})" if len(videos) > 1 else ""
            if not 0 <= f < ls.n_frames:
                raise FaceMapError(f"--neutral {f}{where} is outside the video's frames 0..{ls.n_frames - 1}")
            if ls.missing[f]:
                path, line = ls.location(f)
                raise FaceMapError(f"--neutral {f}{where}: that frame has no landmarks", path, line)
        out.append((v, lm, ls))
    return out


def _clip_length(ls: LandmarkSet, several: bool) -> int:
    """Frames a clip takes in the joined numbering: up to its last frame with landmarks, as facemap build
    numbers several clips (one clip keeps all its video's frames)."""
    if not several:
        return ls.n_frames
    has = np.flatnonzero(~ls.missing)
    return int(has[-1]) + 1 if len(has) else ls.n_frames


def _scheme(args: argparse.Namespace) -> Scheme | None:
    """The --scheme, checked against the first clip's point count as facemap build checks it; None without."""
    from ..io.landmark_formats import read_landmarks
    from ..model.build import resolve_scheme

    if not args.scheme:
        return None
    return resolve_scheme(args.scheme, read_landmarks(args.landmarks[0]).n_points, args.landmarks[0])


def cmd_label(args: argparse.Namespace) -> int:
    from ..annotate.labelling import LabelProposal, propose_labels, write_measures_csv
    from ..annotate.sheets import write_contact_sheets

    force = getattr(args, "force", False)
    common.check_distinct(args.output, args.measures)
    common.check_outputs(force, args.output, args.measures,
                         folders={args.sheets: SHEET_FILES} if args.sheets else None)
    if not args.low < args.high:
        raise FaceMapError(f"--low ({args.low}) must be below --high ({args.high})")
    scheme = _scheme(args)
    clips = _clips(args, scheme)
    several = len(clips) > 1
    if len({ls.n_points for *_, ls in clips}) > 1:
        raise FaceMapError("every clip's landmarks need the same number of points", args.landmarks[-1])
    lengths = [_clip_length(ls, several) for *_, ls in clips]
    offsets = [int(x) for x in np.cumsum([0] + lengths[:-1])]
    points = np.concatenate([ls.points[:n] for (*_, ls), n in zip(clips, lengths)])
    neutral = None if args.neutral is None else [f + o for f, o in zip(args.neutral, offsets)]
    prop: LabelProposal = propose_labels(points, scheme, neutral, high=args.high, low=args.low,
                                         min_length=args.min_length, clips=offsets[1:],
                                         local=args.local_rest, cuts=not args.single_neutral)
    n_segments = sum(len(v) for k, v in prop.labels.items() if k != "neutral")
    if n_segments == 0:
        why = f"; {prop.no_neutral}" if prop.no_neutral else ""
        raise FaceMapError(f"no action segments found (scores never reach --high {args.high} inter-ocular "
                           f"distances for {args.min_length} frames); try a lower --high or another --neutral{why}",
                           args.landmarks[0])
    clip_meta = None
    if several:
        first = [next(n for n, (a, b) in zip(prop.neutral_frames, prop.pieces) if a <= o <= b) for o in offsets]
        clip_meta = [{"video": str(v), "landmarks": str(lm), "first_frame": o, "frames": n, "neutral_frame": f}
                     for (v, lm, _), o, n, f in zip(clips, offsets, lengths, first)]
    write_proposal(args.output, prop, str(args.video[0]), str(args.landmarks[0]), clip_meta)
    if args.measures:
        write_measures_csv(args.measures, prop)
    print(prop.summary())
    print(f"-> {args.output}")
    if prop.no_neutral:
        print(f"warning: {prop.no_neutral}")
    for w in prop.warnings:
        print(f"warning: {w}; pass --neutral FRAME to choose one")
    for f in prop.flags:
        a, b = f["frames"]
        other = [x for x in f["actions"] if x != f["kept"]][0]
        print(f"warning: frames {a}-{b} were proposed for both {f['actions'][0]} and {f['actions'][1]} "
              f"(opposing actions): kept as {f['kept']}, not {other}; check them (flags in {args.output})")
    if args.sheets:
        n_sheets = 0
        for k, ((v, _, ls), o) in enumerate(zip(clips, offsets)):
            n_sheets += len(write_contact_sheets(v, ls.points, prop.labels, args.sheets, prop.rest_frames,
                                                 frame_offset=o, prefix=f"clip{k + 1}_" if several else "",
                                                 scheme=scheme))
        print(f"{n_sheets} contact sheet(s) -> {args.sheets}")
    missing = int(np.sum(~np.isfinite(points).all(axis=(1, 2))))
    if missing:
        print(f"note: {missing} frame(s) have no landmarks and are in no segment")
    return 0
