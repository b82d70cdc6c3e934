#!/usr/bin/env python
"""Benchmark: action-specific model build time and peak memory for N training frames.

Usage: .venv/bin/python scripts/bench_build.py [--sizes 200,1000,4000] [--texture-width 64]

Each size runs in its own process (so peak RSS is that build's alone). The
synthetic training take is generated first and is not timed.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def one(n: int, width: int, workdir: Path) -> dict:
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.io.labels import read_labels
    from facemap_core.model.build import load_training_data
    from facemap_core.model.storage import save_model
    from facemap_core.synth import make_take, write_take

    d = workdir / f"n{n}"
    if not (d / "video.mp4").exists():
        d.mkdir(parents=True, exist_ok=True)
        write_take(make_take(21, "training", n_frames=n), d)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    data = load_training_data(d / "video.mp4", d / "landmarks.csv", texture_width=width)
    t1 = time.perf_counter()
    model = build_tracked_model(data, labels=read_labels(d / "labels.json"))
    t2 = time.perf_counter()
    save_model(d / "model.npz", model)
    t3 = time.perf_counter()
    return {"n": n, "sample_s": t1 - t0, "pca_s": t2 - t1, "save_s": t3 - t2, "total_s": t3 - t0,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "base_rss_mb": rss0 / 1024,
            "modes": model.n_modes, "texture_modes": model.n_texture_modes,
            "model_mb": (d / "model.npz").stat().st_size / 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="200,1000,4000")
    ap.add_argument("--texture-width", type=int, default=64)
    ap.add_argument("--workdir", default=None, help="keep generated takes here (default: a temporary folder)")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    workdir = Path(args.workdir or tempfile.mkdtemp(prefix="facemap_bench_"))
    if args.one:
        print(json.dumps(one(args.one, args.texture_width, workdir)))
        return
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        env = dict(os.environ, FACEMAP_PROGRESS="0")
        out = subprocess.run([sys.executable, __file__, "--one", str(n), "--texture-width", str(args.texture_width),
                              "--workdir", str(workdir)], capture_output=True, text=True, env=env, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(f"  N={n} done", file=sys.stderr)
    print(f"\nbuild benchmark (action-specific model, texture width {args.texture_width}, colour, "
          f"{os.cpu_count()} cores)")
    print(f"{'N frames':>9} {'sample s':>9} {'model s':>8} {'save s':>7} {'total s':>8} {'peak RSS MB':>12} "
          f"{'modes':>6} {'model MB':>9}")
    for r in rows:
        print(f"{r['n']:>9} {r['sample_s']:>9.2f} {r['pca_s']:>8.2f} {r['save_s']:>7.2f} {r['total_s']:>8.2f} "
              f"{r['peak_rss_mb']:>12.0f} {r['modes']:>6} {r['model_mb']:>9.1f}")


if __name__ == "__main__":
    main()
