"""Per-expression clips cut from the shared real clips at their hand segments, as a user records one clip per
expression, and how ``facemap build --labels NAME`` labels each (the apex and neutral frames by appearance).

    .venv/bin/python scripts/hand_clips.py [--clips posed_man,posed_woman] [--out DIR]

Each scored hand segment with a name a user would give it (its ``say``: scripts/hand_labels/) becomes a clip:
the segment and ``WINDOW_MARGIN_S`` either side (the person starts at rest and relaxes after), written with
OpenCV beside its landmarks (rows renumbered from 0) into DIR (default: a temporary folder). For each clip and
name the labels are found as ``facemap build`` finds them (``annotate.named_labels``) and compared with the hand
segments: the share of the found apex frames inside a hand segment of the action (precision) and of the hand
apex frames found (recall), and the share of the found neutral frames that lie in no action's hand segment.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from people_labels import WINDOW_MARGIN_S, Clip, Segment, load_clip, mask  # noqa: E402

from facemap_core.actions import DEFAULT_SET, EXPRESSIONS  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
POSED = ("posed_man", "posed_woman")


@dataclass(frozen=True)
class CutClip:
    """A per-expression clip cut from ``source`` frames ``first``..``last`` around hand segment ``segment``."""

    source: str
    segment: Segment
    name: str  # the name a user gives it (one of the segment's ``say``)
    first: int
    last: int
    video: Path
    landmarks: Path


def write_cut(source: str, first: int, last: int, video: Path, landmarks: Path, data: Path = DATA) -> None:
    """Frames ``first``..``last`` of ``data/<source>.mp4`` and their landmarks, renumbered from 0."""
    import cv2

    cap = cv2.VideoCapture(str(data / f"{source}.mp4"))
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    cap.set(cv2.CAP_PROP_POS_FRAMES, first)
    out = None
    for _ in range(first, last + 1):
        ok, img = cap.read()
        if not ok:
            break
        if out is None:
            out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), fps, (img.shape[1], img.shape[0]))
        out.write(img)
    cap.release()
    if out is not None:
        out.release()
    lines = (data / f"{source}.landmarks68.csv").read_text().splitlines()
    rows = []
    for line in lines[1:]:
        f, _, rest = line.partition(",")
        if first <= int(f) <= last:
            rows.append(f"{int(f) - first},{rest}")
    landmarks.write_text("\n".join([lines[0], *rows]) + "\n")


def cut_clips(source: str, out: Path, data: Path = DATA) -> list[CutClip]:
    """One clip per scored segment of ``source`` and per name a user would give it (expressions as such)."""
    clip = load_clip(source)
    margin = int(round(WINDOW_MARGIN_S * clip.fps))
    made = []
    for k, s in enumerate(clip.scored()):
        if s.is_neutral or not s.say:
            continue
        first, last = max(s.frames[0] - margin, 0), min(s.frames[1] + margin, clip.frame_count - 1)
        video, lm = out / f"{source}_{k:02d}.mp4", out / f"{source}_{k:02d}.landmarks68.csv"
        if not video.exists():
            write_cut(source, first, last, video, lm, data)
        names = list(s.say)
        exprs = [e for e, acts in EXPRESSIONS.items() if set(acts) <= set(s.actions)]
        made += [CutClip(source, s, n, first, last, video, lm) for n in names + exprs]
    return made


def named_actions(name: str) -> tuple[str, ...]:
    return EXPRESSIONS.get(name, (name,))


def score(cut: CutClip, labels: dict[str, list[tuple[int, int]]], clip: Clip) -> dict:
    """Apex precision and recall per named action and the neutral frames' share outside every action segment,
    the cut's labels being in its own numbering."""
    n = clip.frame_count
    shifted = {a: [(x + cut.first, y + cut.first) for x, y in rs] for a, rs in labels.items()}
    busy = mask([s.frames for s in clip.segments if s.scored and not s.is_neutral] +
                [s.frames for s in clip.segments if s.unscored or not s.sure], n)
    out = {}
    for a in named_actions(cut.name):
        mine = mask(shifted.get(a, []), n)
        inside = mask([s.frames for s in clip.scored(a)], n)
        apex = mask([cut.segment.apex_of(a)], n) if a in cut.segment.actions else np.zeros(n, bool)
        out[a] = {"apex_frames": int(mine.sum()),
                  "precision": float((mine & inside).sum() / max(mine.sum(), 1)),
                  "recall": float((mine & apex).sum() / apex.sum()) if apex.any() else float("nan")}
    neu = mask(shifted.get("neutral", []), n)
    out["neutral"] = {"frames": int(neu.sum()), "clean": float((neu & ~busy).sum() / max(neu.sum(), 1))}
    return out


def evaluate(cuts: list[CutClip]) -> list[tuple[CutClip, dict, list[str]]]:
    """Each cut clip's labels by name, as ``facemap build --video CUT --labels NAME`` finds them, scored."""
    from facemap_core.annotate.named_labels import landmark_rest_row, named_labels
    from facemap_core.io.landmark_formats import read_landmarks
    from facemap_core.model.build import load_training_data

    results = []
    cache: dict[Path, object] = {}
    for c in cuts:
        if c.video not in cache:
            cache.clear()
            cache[c.video] = load_training_data(c.video, c.landmarks, "ibug68", skip_missing=True)
        data = cache[c.video]
        points = read_landmarks(c.landmarks).reindex().points
        hint = landmark_rest_row(points, data.frames, "ibug68")
        got = named_labels(data, np.arange(len(data.frames)), 0, c.name, named_actions(c.name), DEFAULT_SET,
                           hint=hint)
        results.append((c, score(c, got.labels, load_clip(c.source)), got.notes + got.warnings))
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", default=",".join(POSED))
    ap.add_argument("--out", default=None, help="folder for the cut clips (default: a temporary one)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out or tmp)
        out.mkdir(parents=True, exist_ok=True)
        cuts = [c for src in args.clips.split(",") for c in cut_clips(src, out)]
        print("| clip | segment | name | apex frames: precision, recall | neutral frames: in no action segment |")
        print("|---|---|---|---|---|")
        for c, s, _ in evaluate(cuts):
            acts = "; ".join(f"{a} {v['apex_frames']}: {v['precision']:.2f}, {v['recall']:.2f}"
                             for a, v in s.items() if a != "neutral")
            print(f"| {c.source} {c.first}-{c.last} | {c.segment.label()} | {c.name} | {acts} | "
                  f"{s['neutral']['frames']}: {s['neutral']['clean']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
