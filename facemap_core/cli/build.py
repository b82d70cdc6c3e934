"""``facemap build``: a person's model from one or more training clips (§2, §3.1).

Each ``--video`` starts a take group; the ``--landmarks``, ``--keyframes`` and ``--labels`` after it
belong to it. A group's labels are a labels JSON or an action name (the whole clip shows that
action; its neutral frames are found automatically).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..actions import ACTIONS
from ..errors import FaceMapError
from . import common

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


def register(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser("build", help="build a person's appearance model from annotated training clips",
                       description="Build the action-specific appearance model of §3.1 (or, with --standard, the "
                       "standard model of §2) from one or more training clips of one person. Repeat "
                       "--video V [--landmarks L | --keyframes K.csv] [--labels LABELS] for each clip.")
    b.add_argument("--video", action=_GroupAction, required=True, metavar="V",
                   help="a training video; repeat for several clips (the options after it belong to it)")
    b.add_argument("--landmarks", action=_GroupAction, metavar="L",
                   help="the clip's landmarks (CSV, OpenFace CSV, JSON, .pts folder); without it, --keyframes "
                        "or the optional [landmarks] extra provide them")
    b.add_argument("--keyframes", action=_GroupAction, metavar="K.csv",
                   help="instead of --landmarks: a few annotated frames, propagated through the clip "
                        "(`facemap annotate`); the landmarks are written beside the model")
    b.add_argument("--labels", action=_GroupAction, metavar="LABELS",
                   help="the clip's labels JSON, or an action name for a clip that shows one action "
                        f"({', '.join(ACTIONS[:2])}, ...): its apex and neutral frames are found from the "
                        "landmarks. Required unless --standard")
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


def _labels_for(group: dict, landmarks: str, args: argparse.Namespace) -> dict | None:
    from ..io.labels import read_labels

    lab = group.get("labels")
    if lab is None:
        return None
    if lab in ACTIONS:
        from ..annotate.labelling import labels_for_clip
        from ..io.landmark_formats import read_landmarks

        ls = read_landmarks(landmarks).reindex()  # row i = frame i (NaN rows for missing frames)
        labels = labels_for_clip(ls.points, lab, args.scheme)
        spans = ", ".join(f"{a} {len(r)}" for a, r in labels.items())
        print(f"{group['video']}: whole-clip label {lab}: {spans} range(s) found")
        return labels
    if lab == "neutral":
        raise FaceMapError("a whole-clip label must be an action; a neutral clip needs a labels JSON", lab)
    if not Path(lab).exists() and not lab.endswith(".json"):
        raise FaceMapError(f"not a labels file or an action name (actions: {', '.join(ACTIONS)})", lab)
    return read_labels(lab, known=args.user_actions)


def cmd_build(args: argparse.Namespace) -> int:
    from ..fit.calibrate import build_tracked_model
    from ..io.labels import merge_labels, shift_labels
    from ..model.build import label_report, load_training_takes
    from ..model.storage import save_model

    takes = args.takes
    labelled = [g for g in takes if g.get("labels")]
    if not args.standard and len(labelled) < len(takes):
        missing = next(g["video"] for g in takes if not g.get("labels"))
        raise FaceMapError("an action-specific model needs --labels for every clip (or pass --standard for a "
                           "tracking model)", missing)
    from ..actions import DEFAULT_SET, read_actions_file

    user = read_actions_file(args.actions) if args.actions else None
    action_set = DEFAULT_SET.plus(user) if user else DEFAULT_SET
    args.user_actions = list(user.names) if user else []
    out = Path(args.output)
    common.check_outputs(args.force, out)
    t0 = time.perf_counter()
    pairs, skip = [], args.skip_missing
    for i, g in enumerate(takes):
        lm, gaps = _landmarks_for(g, i, out, args)
        pairs.append((g["video"], lm))
        skip = skip or gaps
    parts = [_labels_for(g, lm, args) for g, (_, lm) in zip(takes, pairs, strict=True)]
    data = load_training_takes(pairs, args.scheme, every=args.every, texture_width=args.texture_width,
                               channels=1 if args.gray else 3, skip_missing=skip)
    from ..model.regions import resolve_action_regions

    resolve_action_regions(action_set, data.scheme)  # a bad region or landmark fails before the build
    labels = None
    if any(p is not None for p in parts):
        offsets = [o for _, o in data.takes] if data.takes else [0]
        labels = merge_labels([shift_labels(p, o) for p, o in zip(parts, offsets, strict=True) if p is not None])
    model = build_tracked_model(data, labels=labels, standard=args.standard, variance=args.variance,
                                signed=args.signed, tracker=not args.no_tracker, note=common.note,
                                actions=action_set)
    save_model(out, model)
    kind = model.kind.replace("_", "-")
    clips = f" from {len(takes)} clips" if len(takes) > 1 else ""
    print(f"{kind} model of {len(data.frames)} frames{clips} ({data.scheme.name}, reference {model.frame.size[0]}x"
          f"{model.frame.size[1]} px): {model.n_shape_modes} shape, {model.n_texture_modes} texture, "
          f"{model.n_modes} appearance modes{', with a standard-model tracker' if model.tracker else ''}, "
          f"{time.perf_counter() - t0:.1f} s -> {out}")
    if labels:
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
        from ..model.action_modes import readout_noise

        counts = model.actions.labelled_frames
        for a, noise in readout_noise(model.actions).items():
            if noise > NOISY_READOUT or counts.get(a, MIN_FRAMES) < MIN_FRAMES:
                print(f"warning: {a} will read poorly (noise {noise:.0%} of its full strength on a neutral frame, "
                      f"{counts.get(a, '?')} labelled frames): label more of its frames, or cleaner ones (its "
                      "apex, without other actions)", file=sys.stderr)
    return 0
