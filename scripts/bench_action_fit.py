#!/usr/bin/env python
"""Benchmark of ``facemap fit`` with an action-specific model at two variance shares (§2, §3.1).

    .venv/bin/python scripts/bench_action_fit.py [--repeat 5] [--variances 0.95,0.97]

Builds person C's model from the first half of ``../shared/data/person_c_take1.mp4`` as a new user would
(``facemap label`` on its reference landmarks, then ``facemap build --every 2 --variance V``: the
proposals give the jaw and both blinks, so FaceMap's default share for it is 0.97), then times the
plain ``facemap fit MODEL VIDEO`` over all 765 frames, the models in turn (pairing keeps the ratio
meaningful when the machine's speed drifts), pinned to one processor on Linux. Prints one row per
model: its modes, its file size, the median and fastest whole-process seconds, frames/s, and the
median ratio to the first model pair by pair.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
FACEMAP = [sys.executable, "-m", "facemap_core.cli"]


def _run(args: list, pin: bool) -> float:
    def one_core() -> None:
        if pin and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

    t = time.perf_counter()
    proc = subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True, preexec_fn=one_core,
                          cwd=REPO)
    if proc.returncode != 0:
        raise SystemExit(f"bench_action_fit.py: error: facemap {args[0]} failed: {proc.stderr.strip()}")
    return time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--variances", default="0.95,0.97")
    ap.add_argument("--no-pin", action="store_true", help="do not pin the fits to one processor")
    args = ap.parse_args()
    video, landmarks = DATA / "person_c_take1.mp4", DATA / "person_c_take1.landmarks68.csv"
    if not (video.exists() and landmarks.exists()):
        print(f"bench_action_fit.py: error: {video} and its landmarks are needed", file=sys.stderr)
        return 2
    from facemap_core.io.landmark_formats import read_landmarks, write_landmarks
    from facemap_core.io.landmark_set import LandmarkSet
    from facemap_core.model.storage import load_model

    work = Path(tempfile.mkdtemp(prefix="facemap_bench_action_"))
    ref = read_landmarks(landmarks)
    half = ref.n_frames // 2
    write_landmarks(work / "train.csv", LandmarkSet(ref.frames[:half], ref.points[:half]))
    _run(["label", video, "--landmarks", work / "train.csv", "-o", work / "labels.json"], False)
    models = []
    for v in args.variances.split(","):
        path = work / f"model_{v}.npz"
        print(f"  building at {v} ...", file=sys.stderr, flush=True)
        _run(["build", "--video", video, "--landmarks", work / "train.csv", "--labels", work / "labels.json",
              "--every", "2", "--variance", v, "-o", path], False)
        models.append((v, path))
    times: dict[str, list[float]] = {v: [] for v, _ in models}
    for i in range(args.repeat):
        print(f"  round {i + 1} of {args.repeat} ...", file=sys.stderr, flush=True)
        for v, path in models:
            times[v].append(_run(["fit", path, video, "-o", work / f"t_{v}.csv", "--force", "--quiet"],
                                 not args.no_pin))
    base = np.array(times[models[0][0]])
    print(f"\nfacemap fit, person_c_take1 (765 frames), model of its first half; "
          f"{'one processor' if not args.no_pin else 'unpinned'}, {args.repeat} rounds")
    print(f"{'variance':>8} {'shape':>6} {'texture':>8} {'combined':>9} {'MB':>6} {'median s':>9} {'fastest s':>10} "
          f"{'frames/s':>9} {'ratio':>6}")
    for v, path in models:
        m = load_model(path)
        t = np.array(times[v])
        print(f"{v:>8} {m.shape_pca.n_modes:>6} {m.texture_pca.n_modes:>8} {m.combined_pca.n_modes:>9} "
              f"{path.stat().st_size / 1e6:6.1f} {np.median(t):9.2f} {t.min():10.2f} {765 / np.median(t):9.1f} "
              f"{np.median(t / base):6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
