"""``facemap build``: a person's model from one or more training clips (§2, §3.1).

Each ``--video`` starts a take group; the ``--landmarks``, ``--keyframes``, ``--labels`` and ``--protocol``
after it belong to it. A group's labels are a labels JSON (one with a clips block, given once, labels every
clip), a name (an action, an expression or ``neutral``: the whole clip shows it), a recording protocol, or none
(the clip is appearance variation only: ``annotate.training_labels``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..actions import ACTIONS, ActionSet
from ..errors import FaceMapError
from . import common

if TYPE_CHECKING:
    from ..annotate.training_labels import BuildLabels, LabelSource
    from ..io.protocol import Protocol
    from ..model.appearance import AppearanceModel
    from ..model.build import TrainingData

#: An action whose read-out noise exceeds this fraction of its full strength, or with fewer labelled
#: frames than MIN_FRAMES, reads poorly (§3.2): the build says so.
NOISY_READOUT = 0.15
MIN_FRAMES = 5


class _GroupAction(argparse.Action):
    """Collect ``--video`` groups in command-line order: the other options attach to the last video."""

    def __call__(self, parser: argparse.ArgumentParser, ns: argparse.Namespace, value: object,
                 option: str | None = None) -> None:
        groups = getattr(ns, "takes", None) or []
        if self.dest == "video":
            groups.append({"video": value})
        elif not groups:
            parser.error(f"{option} must follow the --video it belongs to")
        elif self.dest in groups[-1]:
            parser.error(f"{option} given twice for --video {groups[-1]['video']}")
        else:
            groups[-1][self.dest] = value
        ns.takes = groups


LABELS_HELP = ("the clip's labels: a labels JSON (docs/formats.md#labels); or a name saying what the whole clip "
               "shows, an action ({actions}, ...), an expression ({expressions}, or one of your --actions file's) or "
               "'neutral' (the whole clip is neutral): its apex and neutral frames are found from the appearance of "
               "the actions' regions. A labels JSON with a clips block (facemap label of several clips) given once "
               "labels every clip, numbered one after another. A clip without --labels or --protocol joins the model "
               "as appearance and shape variation (a later session's few annotated frames) and counts for no action")


def register(sub: argparse._SubParsersAction) -> None:
    from ..actions import EXPRESSIONS

    b = sub.add_parser("build", help="build a person's appearance model from annotated training clips",
                       description="Build the action-specific appearance model of §3.1 (or, with --standard, the "
                       "standard model of §2) from one or more training clips of one person. Repeat "
                       "--video V [--landmarks L | --keyframes K.csv] [--labels LABELS | --protocol P.json] for "
                       "each clip. Labels FaceMap finds itself (from a protocol or a name) are written beside the "
                       "model as MODEL.labels.json, to review and give back with --labels.")
    b.add_argument("--video", action=_GroupAction, required=True, metavar="V",
                   help="a training video; repeat for several clips (the options after it belong to it)")
    b.add_argument("--landmarks", action=_GroupAction, metavar="L",
                   help="the clip's landmarks (CSV, OpenFace CSV, JSON, .pts folder); without it, --keyframes "
                        "or the optional [landmarks] extra provide them")
    b.add_argument("--keyframes", action=_GroupAction, metavar="K.csv",
                   help="instead of --landmarks: a few annotated frames, propagated through the clip "
                        "(`facemap annotate`); the landmarks are written beside the model")
    b.add_argument("--labels", action=_GroupAction, metavar="LABELS",
                   help=LABELS_HELP.format(actions=", ".join(ACTIONS[:2]), expressions=", ".join(EXPRESSIONS)))
    b.add_argument("--protocol", action=_GroupAction, metavar="P.json",
                   help="the recording protocol the clip followed (`facemap protocol`, docs/recording.md): the "
                        "recording is aligned to it and each prompt's window labels its actions, at the frames "
                        "where their regions move most; the neutral windows give the neutral frames")
    b.add_argument("--scheme", default=None, help="landmark scheme name or JSON (default: from the point count)")
    b.add_argument("--actions", default=None, metavar="FILE",
                   help="an actions file (JSON, format facemap-actions) adding your own actions to FaceMap's: each "
                        "a name, a region (a named region of the scheme or landmark indices) and optionally an "
                        "expression; each labelled one gets its region's samples and a mode (§3.1). See "
                        "docs/formats.md")
    b.add_argument("--standard", action="store_true", help="the standard model of §2 (no region construction)")
    b.add_argument("--every", type=int, default=1, help="use every Nth frame (default 1)")
    b.add_argument("--variance", type=float, default=None,
                   help="fraction of variance kept (default 0.95; 0.97 for a model with the jaw, the blinks or "
                        "your own regions beyond R1-R4)")
    b.add_argument("--texture-width", type=int, default=64, help="reference frame width in pixels (default 64)")
    b.add_argument("--gray", action="store_true", help="grey-level texture instead of colour")
    b.add_argument("--signed", action="store_true",
                   help="signed trajectories in [-1, 1]: below 0, how far a frame lies on an action's opposite "
                        "side (a mouth narrower than neutral: a negative smile); default: in [0, 1]")
    b.add_argument("--skip-missing", action="store_true",
                   help="leave out frames without landmarks (empty rows, e.g. lost frames of `facemap annotate`)")
    b.add_argument("--no-tracker", action="store_true",
                   help="do not embed a standard model of the same frames as the tracker (an action-specific "
                        "model then tracks for itself, and loses head turns its region samples never show)")
    b.add_argument("-o", "--output", required=True, help="model file (.npz)")
    common.add_force(b)
    b.set_defaults(func=cmd_build)


def _landmarks_for(group: dict, i: int, out: Path, args: argparse.Namespace) -> tuple[str, bool]:
    """The group's landmarks file (made from keyframes or by the extra if needed) and whether it has gaps."""
    video = group["video"]
    if not Path(video).is_file():
        raise FaceMapError("no such video file", video)
    if group.get("landmarks") and group.get("keyframes"):
        raise FaceMapError("give --landmarks or --keyframes for a clip, not both", video)
    if group.get("landmarks"):
        return group["landmarks"], args.skip_missing
    made = out.with_name(f"{out.stem}.take{i + 1}.landmarks.csv")
    common.check_outputs(args.force, made)
    if group.get("keyframes"):
        from ..annotate.annotation import annotate_video
        from ..annotate.review import write_annotation

        ann = annotate_video(video, group["keyframes"], args.scheme, progress=True, log=print)
        write_annotation(made, ann, omit_lost=True)
        print(f"landmarks of {video} from {len(ann.keyframes)} keyframe(s) -> {made}")
        return str(made), True
    from ..annotate.autolandmarks import detect_landmarks_video, extra_available
    from ..io.landmark_formats import write_landmarks

    if not extra_available():
        raise FaceMapError("no landmarks for this clip: give --landmarks L, or --keyframes K.csv (a few annotated "
                           "frames), or install the optional extra for automatic ones (pip install "
                           "'facemap[landmarks]')", video)
    write_landmarks(made, detect_landmarks_video(video, progress=True))
    print(f"automatic landmarks of {video} -> {made}")
    return str(made), True


def _sources(takes: list[dict], pairs: list[tuple[str, str]], action_set: ActionSet, protocols: dict[int, Protocol],
             args: argparse.Namespace) -> list[LabelSource]:
    """What each clip's labels come from, every file read and checked before the build's work."""
    from ..annotate.training_labels import LabelSource, check_clips_block, named_actions
    from ..io.labels import read_labels_document, split_labels
    from ..io.landmark_formats import read_landmarks
    from ..io.video import VideoReader

    several = len(takes) > 1
    names = [Path(v).name for v, _ in pairs]
    sources: list[LabelSource] = []
    shared: list[tuple[int, str, dict, list[dict]]] = []
    for k, (g, (video, lm)) in enumerate(zip(takes, pairs, strict=True)):
        where = (f"{names[k] if names.count(names[k]) == 1 else video}: ") if several else ""
        lab = g.get("labels")
        if k in protocols:
            reader = VideoReader(video)
            fps = reader.fps
            reader.close()
            pts = read_landmarks(lm).reindex().points
            sources.append(LabelSource("protocol", protocol=protocols[k], points=pts, fps=fps, where=where))
        elif lab is None:
            sources.append(LabelSource("none", where=where))
        elif (acts := named_actions(lab, action_set)) is not None:
            pts = read_landmarks(lm).reindex().points
            sources.append(LabelSource("name", name=lab, actions=acts, points=pts, where=where))
        elif not Path(lab).exists() and not lab.endswith(".json"):
            from ..actions import expressions

            raise FaceMapError(f"not a labels file, an action ({', '.join(action_set.names)}), an expression "
                               f"({', '.join(expressions(action_set))}) or 'neutral'", lab)
        else:
            labels, clips = read_labels_document(lab, known=args.user_actions, require_action=False)
            if clips is not None and len(clips) > 1:
                shared.append((k, lab, labels, clips))
            sources.append(LabelSource("file", labels=labels, where=where))
    if shared:
        k, lab, labels, clips = shared[0]
        others = [i for i, g in enumerate(takes) if i != k and (g.get("labels") or i in protocols)]
        if others:
            i = others[0]
            raise FaceMapError(f"it labels {len(clips)} clips (its clips block), so give it once for all of them; "
                               f"clip {i + 1} ({Path(pairs[i][0]).name}) has its own --labels or --protocol", lab)
        lengths = [_clip_length(lm) for _, lm in pairs]
        check_clips_block(clips, lengths, lab, [lm for _, lm in pairs])
        for i, (part, c) in enumerate(zip(split_labels(labels, clips), clips, strict=True)):
            named = c.get("video")
            if isinstance(named, str) and Path(named).name != Path(pairs[i][0]).name:
                print(f"note: {lab}: clip {i + 1} was labelled as {Path(named).name}, given as "
                      f"{Path(pairs[i][0]).name}", file=sys.stderr)
            where = sources[i].where
            sources[i] = LabelSource("file", labels=part, where=where) if part else LabelSource("none", where=where)
    return sources


def _clip_length(landmarks: str) -> int:
    """A clip's frames in the joined numbering: up to its last frame with landmarks, + 1."""
    from ..model.build import read_any_landmarks

    frames, _ = read_any_landmarks(landmarks, True)
    return int(frames.max()) + 1 if len(frames) else 0


def _write_found(path: Path, found: BuildLabels, takes: list[dict], pairs: list[tuple[str, str]],
                 sources: list[LabelSource], data: TrainingData) -> None:
    """The labels FaceMap found, beside the model: the joined labels, and for several clips a clips block."""
    from ..annotate.training_labels import clip_rows
    from ..io.labels import write_labels

    meta: dict[str, object] = {"made_by": "facemap build", "note": "labels found from a protocol or a whole-clip "
                               "name: review, edit, and give back with --labels (once, for every clip)"}
    clips = []
    for k, ((video, lm), src) in enumerate(zip(pairs, sources, strict=True)):
        _, offset, n = clip_rows(data, k)
        c: dict[str, object] = {"video": str(video), "landmarks": str(lm), "first_frame": offset, "frames": n,
                                "labels": src.kind if src.kind != "name" else f"name {src.name}"}
        if k in found.alignments:
            al = found.alignments[k]
            c["alignment"] = {"offset_s": round(al.offset_s, 4), "rate": round(al.rate, 6),
                              "r": round(al.quality.r, 3), "verdict": al.quality.verdict}
        clips.append(c)
    if len(clips) > 1:
        meta["clips"] = clips
    else:
        meta.update({k: v for k, v in clips[0].items() if k in ("video", "landmarks", "alignment")})
    write_labels(path, found.labels or {}, **meta)


def cmd_build(args: argparse.Namespace) -> int:
    from ..actions import DEFAULT_SET, read_actions_file
    from ..annotate.training_labels import build_labels
    from ..fit.calibrate import build_tracked_model
    from ..io.protocol import read_protocol
    from ..model.build import load_training_takes
    from ..model.regions import resolve_action_regions
    from ..model.storage import save_model

    takes = args.takes
    protocols: dict[int, Protocol] = {}
    for k, g in enumerate(takes):
        if g.get("protocol"):
            if g.get("labels"):
                raise FaceMapError("give --labels or --protocol for a clip, not both", g["video"])
            protocols[k] = read_protocol(g["protocol"])
    if not args.standard and not any(g.get("labels") or g.get("protocol") for g in takes):
        raise FaceMapError("an action-specific model needs labels: give --labels or --protocol for at least one "
                           "clip (or pass --standard for a tracking model)", takes[0]["video"])
    user = read_actions_file(args.actions) if args.actions else None
    action_set = DEFAULT_SET.plus(user) if user else DEFAULT_SET
    for pr in protocols.values():
        extra = tuple(a for a in pr.user_actions.actions if a.name not in action_set)
        if extra:
            action_set = action_set.plus(ActionSet(extra, pr.user_actions.source))
    args.user_actions = [a for a in action_set.names if a not in DEFAULT_SET]
    out = Path(args.output)
    found_path = out.with_name(f"{out.stem}.labels.json")
    files = {g["labels"] for g in takes if g.get("labels") and (Path(g["labels"]).exists()
                                                                or g["labels"].endswith(".json"))}
    derives = bool(protocols) or any(g.get("labels") and g["labels"] not in files for g in takes)
    common.check_outputs(args.force, out, found_path if derives else None)
    if derives:
        common.check_distinct(out, found_path, *sorted(files))
    t0 = time.perf_counter()
    pairs, skip = [], args.skip_missing
    for i, g in enumerate(takes):
        lm, gaps = _landmarks_for(g, i, out, args)
        pairs.append((g["video"], lm))
        skip = skip or gaps
    sources = _sources(takes, pairs, action_set, protocols, args)
    data = load_training_takes(pairs, args.scheme, every=args.every, texture_width=args.texture_width,
                               channels=1 if args.gray else 3, skip_missing=skip)
    resolve_action_regions(action_set, data.scheme)  # a bad region or landmark fails before the build
    found = build_labels(data, sources, action_set)
    for c in found.clips:
        for line in c.notes:
            print(line)
        for w in c.warnings:
            print(f"warning: {w}", file=sys.stderr)
    labels = found.labels
    if not args.standard and not any(rs for a, rs in (labels or {}).items() if a != "neutral"):
        raise FaceMapError("no clip labels an action (their labels are neutral only): label an action, or pass "
                           "--standard for a tracking model", takes[0].get("labels") or takes[0]["video"])
    model = build_tracked_model(data, labels=labels, standard=args.standard, variance=args.variance,
                                signed=args.signed, tracker=not args.no_tracker, note=common.note,
                                actions=action_set, sessions=found.sessions)
    save_model(out, model)
    if found.derived:
        _write_found(found_path, found, takes, pairs, sources, data)
    kind = model.kind.replace("_", "-")
    clips = f" from {len(takes)} clips" if len(takes) > 1 else ""
    print(f"{kind} model of {len(data.frames)} frames{clips} ({data.scheme.name}, reference {model.frame.size[0]}x"
          f"{model.frame.size[1]} px): {model.n_shape_modes} shape, {model.n_texture_modes} texture, "
          f"{model.n_modes} appearance modes{', with a standard-model tracker' if model.tracker else ''}, "
          f"{time.perf_counter() - t0:.1f} s -> {out}")
    unlabelled = [Path(v).name for (v, _), s in zip(pairs, sources, strict=True) if s.kind == "none"]
    if unlabelled and labels:
        print(f"clip(s) without labels ({', '.join(unlabelled)}): appearance and shape variation of the model and "
              "its tracker, in no action")
    if found.derived:
        print(f"labels found -> {found_path} (review it; edit and give it back with --labels)")
    if labels and not args.standard:
        _report_actions(model, args)
    return 0


def _report_actions(model: AppearanceModel, args: argparse.Namespace) -> None:
    from ..model.action_modes import readout_noise
    from ..model.build import label_report

    print("action modes (mode 1 = the first mode, as in modes*.png):")
    print("\n".join(label_report(model)))
    assert model.actions is not None  # a model built with labels has its action table
    missing = model.actions.missing
    if missing:
        print(f"warning: no labelled frames for {', '.join(missing)}: left out of the model's actions",
              file=sys.stderr)
    left_user = [a for a in model.actions.left_out if a in args.user_actions]
    if left_user:
        print(f"warning: no labelled frames for {', '.join(left_user)} (from {args.actions}): left out of the "
              "model's actions", file=sys.stderr)
    counts = model.actions.labelled_frames
    for a, noise in readout_noise(model.actions).items():
        if noise > NOISY_READOUT or counts.get(a, MIN_FRAMES) < MIN_FRAMES:
            print(f"warning: {a} will read poorly (noise {noise:.0%} of its full strength on a neutral frame, "
                  f"{counts.get(a, '?')} labelled frames): label more of its frames, or cleaner ones (its "
                  "apex, without other actions)", file=sys.stderr)
