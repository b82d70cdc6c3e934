#!/usr/bin/env python
"""Real actions: a model of one part of a real take, fitted to the rest, against landmark geometry.

Usage: .venv/bin/python scripts/evaluate_real.py [VIDEO LANDMARKS] [--splits 0.5:fwd,0.5:rev,0.4:fwd]
                                                 [--every 2] [--workdir DIR] [--label ACTION=A-B ...]

With no VIDEO, ``../shared/data/person_c_take1.mp4`` and its reference landmarks.
Each split ``S:fwd`` builds the model from the frames before S (a fraction of
the take) and fits the frames after it; ``S:rev`` the other way round. As a new
user would (and as ``tests/test_real_footage.py`` does for 0.5:fwd): the labels
are ``facemap label``'s proposals on the training part's landmarks, the
action-specific model is built from every ``--every``-th training frame, and the
other part is tracked from detection alone. Prints, per split, Pearson r of the
smile trajectory with the reference landmarks' mouth-corner spread and of the
surprised-forehead trajectory with their brow height (``geometric_measures``),
over the tracked frames, and the frames lost. The actions beyond Table 1 against geometry:
``jaw_open`` with the inner-lip gap, each blink with its eye's closing (minus the lid gap, and minus
the eye aspect ratio), and ``head_yaw`` with the nose tip's offset from the jaw's centre line.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from facemap_core.annotate.labelling import propose_labels  # noqa: E402
from facemap_core.annotate.measures import geometric_measures  # noqa: E402
from facemap_core.errors import FaceMapError  # noqa: E402
from facemap_core.fit.calibrate import build_tracked_model  # noqa: E402
from facemap_core.fit.headpose import HeadPose  # noqa: E402
from facemap_core.fit.tracking import fit_video  # noqa: E402
from facemap_core.io.labels import read_labels, write_labels  # noqa: E402
from facemap_core.io.landmark_formats import write_landmarks  # noqa: E402
from facemap_core.io.landmark_set import LandmarkSet  # noqa: E402
from facemap_core.io.video import VideoReader  # noqa: E402
from facemap_core.model.build import load_training_data, read_any_landmarks  # noqa: E402
from facemap_core.model.lids import aspect_ratio  # noqa: E402

DATA = REPO.parent / "shared" / "data"
PAIRS = (("smile", "mouth_corner_spread"), ("surprised_forehead", "brow_height"))
#: The extended actions against landmark geometry: the inner-lip gap, and each eye's closing (minus its opening).
EXTENDED_PAIRS = (("jaw_open", "inner_lip_gap", 1.0), ("left_eye_blink", "left_eye_opening", -1.0),
                  ("right_eye_blink", "right_eye_opening", -1.0))


def eye_aspect_ratio(points: np.ndarray, first: int) -> np.ndarray:
    """The eye aspect ratio (the lids' two gaps over the eye's width) of the iBUG eye at points first..first+5."""
    return aspect_ratio(points, list(range(first, first + 6)))


def _frames(video: Path, lo: int, hi: int) -> Iterator[np.ndarray]:
    reader = VideoReader(video)
    for i, frame in enumerate(reader):
        if i >= hi:
            break
        if i >= lo:
            yield frame
    reader.close()


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 10 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def parse_label(text: str) -> tuple[str, list[tuple[int, int]]]:
    """``ACTION=A-B[,A-B...]`` (inclusive take frames) as (action, ranges); a ValueError otherwise."""
    action, _, spans = text.partition("=")
    try:
        ranges = [(int(a), int(b)) for a, _, b in (x.partition("-") for x in spans.split(","))]
    except ValueError:
        raise ValueError(f"--label {text!r}: want ACTION=START-END[,START-END...]") from None
    if not action or not ranges or any(a > b for a, b in ranges):
        raise ValueError(f"--label {text!r}: want ACTION=START-END[,START-END...] with START <= END")
    return action, ranges


def evaluate(video: Path, landmarks: Path, split: float, direction: str, every: int, work: Path,
             extra: dict[str, list[tuple[int, int]]] | None = None) -> dict:
    frames, points = read_any_landmarks(landmarks)
    n = len(frames)
    cut = int(round(n * split))
    train, test = ((0, cut), (cut, n)) if direction == "fwd" else ((cut, n), (0, cut))
    t0, t1 = train
    part = work / f"{split}_{direction}"
    part.mkdir(parents=True, exist_ok=True)
    write_landmarks(part / "train.csv", LandmarkSet(frames[t0:t1], points[t0:t1]))
    proposal = propose_labels(points[t0:t1], "ibug68")
    labels = {a: [(int(s) + t0, int(e) + t0) for s, e in v] for a, v in proposal.labels.items()}
    for a, ranges in (extra or {}).items():  # a user's own labels, where they fall in the training part
        mine = [(max(s, t0), min(e, t1 - 1)) for s, e in ranges if s < t1 and e >= t0]
        labels[a] = sorted(set(labels.get(a, [])) | set(mine))
        labels["neutral"] = [r for r in labels.get("neutral", []) if not any(s <= r[1] and r[0] <= e for s, e in mine)]
    write_labels(part / "labels.json", labels)
    model = build_tracked_model(load_training_data(video, part / "train.csv", "ibug68", every=every),
                        labels=read_labels(part / "labels.json"))
    track = fit_video(model, _frames(video, *test), fps=VideoReader(video).fps)
    names = model.action_names
    np.savez(part / "track.npz", values=track.values, lost=track.lost, landmarks=track.landmarks,
             names=np.array(names), test=np.array(test))
    measures = geometric_measures(points, "ibug68", points[proposal.neutral_frame + t0])
    row = {"split": f"{split}:{direction}", "train": f"{t0}-{t1 - 1}", "test": f"{test[0]}-{test[1] - 1}",
           "lost": f"{track.n_lost}/{len(track)}",
           "labels": ", ".join(f"{a} {len(v)}" for a, v in labels.items() if v and a != "neutral")}
    for action, measure, sign in (*((a, m, 1.0) for a, m in PAIRS), *EXTENDED_PAIRS):
        if action not in names:
            row[action] = float("nan")
            continue
        v = track.values[:, names.index(action)].copy()
        v[track.lost] = np.nan
        row[action] = _pearson(v, sign * measures[measure][test[0]:test[1]])
    for action, first in (("left_eye_blink", 42), ("right_eye_blink", 36)):  # the subject's own left: 42-47
        v = track.values[:, names.index(action)].copy() if action in names else np.full(len(track), np.nan)
        v[track.lost] = np.nan
        row[action + "_ear"] = _pearson(v, -eye_aspect_ratio(points[test[0]:test[1]], first))
    ref = points[test[0]:test[1]]  # yaw against the nose tip's offset from the jaw's centre line, per face width
    jaw = ref[:, 16] - ref[:, 0]
    width = np.linalg.norm(jaw, axis=1)
    nose = np.einsum("fd,fd->f", ref[:, 30] - 0.5 * (ref[:, 0] + ref[:, 16]), jaw / width[:, None]) / width
    pose = HeadPose.from_model(model, VideoReader(video).size).columns(track.landmarks)
    row["head_yaw"] = _pearson(pose["head_yaw"], nose)
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("video", nargs="?", default=str(DATA / "person_c_take1.mp4"))
    ap.add_argument("landmarks", nargs="?", default=None,
                    help="68 iBUG landmarks per frame (default: VIDEO's .landmarks68.csv)")
    ap.add_argument("--splits", default="0.5:fwd,0.5:rev,0.4:fwd,0.6:fwd")
    ap.add_argument("--every", type=int, default=2)
    ap.add_argument("--workdir", default=None,
                    help="keep each split's labels, training landmarks and track (track.npz) here")
    ap.add_argument("--label", action="append", default=[], metavar="ACTION=A-B[,A-B]",
                    help="add these frames (the take's numbering) to ACTION's proposed labels, as a user "
                         "editing labels.json would; repeatable")
    args = ap.parse_args()
    try:
        extra = dict(parse_label(t) for t in args.label)
    except ValueError as e:
        print(f"evaluate_real.py: error: {e}", file=sys.stderr)
        return 2
    video = Path(args.video)
    landmarks = Path(args.landmarks) if args.landmarks else video.with_suffix(".landmarks68.csv")
    for p in (video, landmarks):
        if not p.exists():
            print(f"evaluate_real.py: error: {p}: no such file", file=sys.stderr)
            return 2
    splits = []
    for item in args.splits.split(","):
        s, _, d = item.partition(":")
        if d not in ("fwd", "rev"):
            print(f"evaluate_real.py: error: split {item!r}: want FRACTION:fwd or FRACTION:rev", file=sys.stderr)
            return 2
        splits.append((float(s), d))
    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="facemap_real_"))
    rows = []
    try:
        for s, d in splits:
            print(f"  {video.name} {s}:{d} ...", file=sys.stderr, flush=True)
            rows.append(evaluate(video, landmarks, s, d, args.every, work, extra))
    except FaceMapError as e:
        print(f"evaluate_real.py: error: {e}", file=sys.stderr)
        return 2
    print(f"\n{video.name}: model of the train frames (--every {args.every}, proposed labels), "
          "tracking the test frames; r over tracked frames")
    print(f"{'split':>9} {'train':>9} {'test':>9} {'smile~spread':>13} {'brow~height':>12} {'jaw~gap':>8} "
          f"{'blinkL~eye':>10} {'blinkR~eye':>10} {'blinkL~EAR':>10} {'blinkR~EAR':>10} {'yaw~nose':>8} {'lost':>9}  labels")
    for r in rows:
        print(f"{r['split']:>9} {r['train']:>9} {r['test']:>9} {r['smile']:13.3f} {r['surprised_forehead']:12.3f} "
              f"{r['jaw_open']:8.3f} {r['left_eye_blink']:10.3f} {r['right_eye_blink']:10.3f} "
              f"{r['left_eye_blink_ear']:10.3f} {r['right_eye_blink_ear']:10.3f} {r['head_yaw']:8.3f} "
              f"{r['lost']:>9}  {r['labels']}")
    print("(nan: the proposals labelled no such action in the training part, so the model has none)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
