#!/usr/bin/env python
"""Benchmark: the synthetic actor's render time per frame (lighting drift and sensor noise on).

Usage: .venv/bin/python scripts/bench_synth.py [--frames 50] [--size 256] [--session 1|2]

Prints the median and best milliseconds per frame over ``--frames`` renders of
identity 0 (typically ~6 ms at 256 x 256); the first render, which builds the
actor (and a second session's layers), is not timed. ``--session 2`` renders the
second session (glasses, another light and room).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    from facemap_core.synth import SESSIONS, get_actor

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--session", type=int, choices=[1, 2], default=1)
    args = ap.parse_args()
    look = SESSIONS[args.session]
    actor = get_actor(0, (args.size, args.size))
    v = np.full(10, 0.3)
    pose, light = (1, 1, 0.01, 0.01), (1.0, 2.0, 0.02, 0.02)
    actor.render(v, pose, light, (0, 0, 7), session=look)
    times = []
    for i in range(args.frames):
        t = time.perf_counter()
        actor.render(v, pose, light, (0, i, 7), session=look)
        times.append(time.perf_counter() - t)
    ms = 1000 * np.asarray(times)
    print(f"render {args.size}x{args.size}, session {args.session}: median {np.median(ms):.1f} ms/frame, best {ms.min():.1f} ms "
          f"({args.frames} frames)")


if __name__ == "__main__":
    main()
