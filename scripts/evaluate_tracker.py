#!/usr/bin/env python
"""Frames lost and landmark error on an unseen part of a real take: standard model, action model with its
tracker, action model alone, all built from the same frames (§2, §3.2).

Usage: .venv/bin/python scripts/evaluate_tracker.py [VIDEO LANDMARKS] [--split 0.5] [--every 2]

The models are built from the first part of the take (labels proposed by ``facemap label``'s method on those
frames) and fitted to the rest; errors are against the reference landmarks over the 68 points, divided by the
distance between points 36 and 45.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from facemap_core.annotate.labelling import propose_labels  # noqa: E402
from facemap_core.fit.calibrate import build_tracked_model  # noqa: E402
from facemap_core.fit.tracking import fit_video  # noqa: E402
from facemap_core.io.landmark_formats import read_landmarks  # noqa: E402
from facemap_core.io.video import VideoReader  # noqa: E402
from facemap_core.model.build import build_model, load_training_data  # noqa: E402
from facemap_core.model.schemes import inter_ocular_distance  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video", nargs="?", default=str(DATA / "person_c_take1.mp4"))
    ap.add_argument("landmarks", nargs="?", default=str(DATA / "person_c_take1.landmarks68.csv"))
    ap.add_argument("--split", type=float, default=0.5, help="fraction of the take to build from (default 0.5)")
    ap.add_argument("--every", type=int, default=2, help="use every Nth training frame (default 2)")
    args = ap.parse_args()
    ls = read_landmarks(args.landmarks).reindex()
    n = len(ls.frames)
    cut = int(round(n * args.split))
    lines = Path(args.landmarks).read_text().splitlines()
    with tempfile.TemporaryDirectory() as tmp:
        first = Path(tmp) / "train.csv"
        first.write_text("\n".join(lines[: 1 + cut]) + "\n")
        data = load_training_data(args.video, first, "ibug68", every=args.every)
    prop = propose_labels(ls.points[:cut], "ibug68")
    labels = {a: [tuple(r) for r in rs] for a, rs in prop.labels.items()}
    frames = list(VideoReader(args.video))
    test, ref = frames[cut:], ls.points[cut:len(frames)]
    print(f"{Path(args.video).name}: models of frames 0-{cut - 1} (every {args.every}), "
          f"tracking frames {cut}-{len(frames) - 1}")
    print(f"{'model':<30} {'lost':>12} {'median NME':>11}")
    for name, model in [("standard (§2)", build_model(data, standard=True)),
                        ("action-specific + its tracker", build_tracked_model(data, labels=labels)),
                        ("action-specific alone", build_tracked_model(data, labels=labels, tracker=False))]:
        tr = fit_video(model, test, fps=25.0)
        err = np.linalg.norm(tr.landmarks[:, :68] - ref, axis=2).mean(axis=1) / inter_ocular_distance(ref, model.scheme)
        print(f"{name:<30} {tr.n_lost:>4}/{len(test)} {100 * tr.n_lost / len(test):4.1f}% {np.nanmedian(err):>11.4f}")


if __name__ == "__main__":
    main()
