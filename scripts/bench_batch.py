"""Benchmark of ``facemap batch``: the same takes on a LocalCluster of 1 worker and of 2 workers.

    python scripts/bench_batch.py [--takes 8] [--frames 300] [--size 256x256] [--repeat 3]

Makes a synthetic actor's model and ``--takes`` short performances in a temporary folder, then runs
``facemap batch`` on them (in a fresh subprocess each time, cluster start-up included) with
``--workers 1`` and ``--workers 2``, and prints a table: wall time, takes per second and the
throughput ratio. The machine may be shared: the two are run in turn ``--repeat`` times (1, 2, 1,
2, ...), and the ratio is taken pair by pair; the table gives each run and the median ratio.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _facemap(*argv: str) -> None:
    env = {**os.environ, "FACEMAP_PROGRESS": "0"}
    subprocess.run([sys.executable, "-m", "facemap_core.cli", "--quiet", *argv], check=True, cwd=REPO, env=env,
                   stdout=subprocess.DEVNULL)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--takes", type=int, default=8)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", default="256x256")
    ap.add_argument("--repeat", type=int, default=3, help="pairs of runs (1 worker, then 2), in turn")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        d = Path(tmp)
        _facemap("synth", "--identity", "1", "--take", "training", "--frames", "60", "--size", args.size,
                 "-o", str(d / "training"))
        _facemap("build", "--video", str(d / "training/video.mp4"), "--landmarks", str(d / "training/landmarks.csv"),
                 "--labels", str(d / "training/labels.json"), "-o", str(d / "model.npz"))
        rows = []
        for i in range(args.takes):
            _facemap("synth", "--identity", "1", "--take", "performance", "--seed", str(100 + i), "--frames",
                     str(args.frames), "--size", args.size, "-o", str(d / f"take{i}"))
            rows.append(f"take{i}/video.mp4,model.npz,take{i}")
        (d / "takes.csv").write_text("video,model,take\n" + "\n".join(rows) + "\n")
        results = []
        for rep in range(args.repeat):
            for n in (1, 2):
                out = d / f"out{n}_{rep}"
                t0 = time.perf_counter()
                code = subprocess.run([sys.executable, "-m", "facemap_core.cli", "--quiet", "batch",
                                       str(d / "takes.csv"), "-o", str(out), "--workers", str(n)], cwd=REPO,
                                      env={**os.environ, "FACEMAP_PROGRESS": "0"},
                                      stdout=subprocess.DEVNULL).returncode
                dt = time.perf_counter() - t0
                done = sum(1 for p in out.iterdir() if (p / "take.json").is_file())
                results.append((rep, n, dt, done, code))
    print(f"{args.takes} takes of {args.frames} frames at {args.size} (fit + bake + .blend/.glb/.fbx/CSV each)\n")
    print(f"{'pair':>4}  {'workers':>7}  {'seconds':>7}  {'takes/s':>7}  {'done':>4}  exit")
    for rep, n, dt, done, code in results:
        print(f"{rep + 1:>4}  {n:>7}  {dt:>7.1f}  {done / dt:>7.2f}  {done:>4}  {code}")
    ratios = sorted(results[2 * i][2] / results[2 * i + 1][2] for i in range(args.repeat))
    print(f"\nthroughput ratio, 2 workers / 1 worker, pair by pair: {' '.join(f'{r:.2f}x' for r in ratios)}; "
          f"median {ratios[len(ratios) // 2]:.2f}x ({os.cpu_count()} cores on this machine)")


if __name__ == "__main__":
    main()
