#!/usr/bin/env python
"""Posed clips: a model built from an expression's first performance, fitted to its second (§3.2).

Usage: .venv/bin/python scripts/evaluate_posed.py [--labels proposed|hand|both]

For each clip the first part (with the first performance) is labelled, by ``facemap label``'s
proposals or by the hand labels below, and built into an action-specific model; the rest is tracked.
In the second performance's stretch the script reports each action's rise over the neutral stretch
(mean value there minus mean over neutral) and whether the expected action has the largest rise among
all the model's actions (the extended ones too: a jaw or blink label must not take the expression).
The stretches were read by eye from contact sheets of the clips (see ../shared/data/README.md).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from facemap_core.annotate.labelling import propose_labels  # noqa: E402
from facemap_core.fit.calibrate import build_tracked_model  # noqa: E402
from facemap_core.fit.tracking import fit_video  # noqa: E402
from facemap_core.io.landmark_formats import read_landmarks  # noqa: E402
from facemap_core.io.video import VideoReader  # noqa: E402
from facemap_core.model.build import load_training_data  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

#: clip -> (training frames end, hand labels of the training part, test stretches: (name, expected, a, b),
#:          neutral stretch of the test part)
CLIPS = {
    "posed_woman": (200, {"neutral": [(180, 199)], "annoyed_forehead": [(125, 165)]},
                    [("frown, second time (brows down and knitted)", "annoyed_forehead", 240, 285)], (200, 230)),
    "posed_man": (112, {"neutral": [(0, 14), (100, 111)], "frown": [(24, 48)]},
                  [("mouth corners down, second time", "frown", 165, 205)], (112, 118)),
}


def evaluate(clip: str, mode: str) -> list[str]:
    end, hand, stretches, (na, nb) = CLIPS[clip]
    video, lm_path = DATA / f"{clip}.mp4", DATA / f"{clip}.landmarks68.csv"
    ls = read_landmarks(lm_path).reindex()
    lines = lm_path.read_text().splitlines()
    with tempfile.TemporaryDirectory() as tmp:
        first = Path(tmp) / "train.csv"
        first.write_text("\n".join(lines[: 1 + end]) + "\n")
        data = load_training_data(video, first, "ibug68", every=1, skip_missing=True)
    if mode == "proposed":
        labels = {a: [tuple(r) for r in rs] for a, rs in propose_labels(ls.points[:end], "ibug68").labels.items()}
    else:
        labels = hand
    model = build_tracked_model(data, labels=labels)
    reader = VideoReader(video)
    frames = list(reader)
    track = fit_video(model, frames[end:], fps=reader.fps)
    v = track.values
    out = []
    base = np.nanmean(v[na - end:nb - end], axis=0)
    for name, expected, a, b in stretches:
        rise = np.nanmean(v[a - end:b - end], axis=0) - base
        have = {a: float(rise[j]) for j, a in enumerate(model.action_names) if np.isfinite(rise[j])}
        best = max(have, key=have.get) if have else "(none)"
        ok = "yes" if best == expected else "NO"
        top = ", ".join(f"{k} {x:+.2f}" for k, x in sorted(have.items(), key=lambda kv: -kv[1])[:3])
        labelled = ", ".join(f"{k} {len(r)}" for k, r in labels.items() if k != "neutral" and r) or "none"
        out.append(f"{clip:<12} {mode:<9} {name:<44} expected {expected:<17} largest {best:<17} {ok:<4} "
                   f"[{top}]  lost {track.n_lost}/{len(v)}  labels: {labelled}")
    return out


def main() -> None:
    warnings.filterwarnings("ignore", "Mean of empty slice")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--labels", choices=["proposed", "hand", "both"], default="both")
    args = ap.parse_args()
    modes = ["proposed", "hand"] if args.labels == "both" else [args.labels]
    for clip in CLIPS:
        for mode in modes:
            for line in evaluate(clip, mode):
                print(line, flush=True)


if __name__ == "__main__":
    main()
