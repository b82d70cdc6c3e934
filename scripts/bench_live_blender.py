#!/usr/bin/env python
"""Benchmark of Live in Blender: latency from a frame's grab to its shape-key values set by the add-on's timer.

    .venv/bin/python scripts/bench_live_blender.py [--model M.npz] [--video V] [--fps 30] [--head dense-arkit]

The add-on's Live session (``blender_addon/live.py``, in the ``bpy`` module) on a video played in real time at
``--fps`` (default 30) as the camera, with person C's action model (``bench_live.py``'s, built once into
``out/bench_live/``), drives FaceMap's default head (``--head``; default the 25,000-vertex ARKit head,
auto-mapped by name). The ``bpy`` module has no event loop, so this script is Blender's timer: every
``live.TIMER_STEP`` seconds (1/120 s, the interval the add-on registers) after the last tick returned, it
calls the session's tick, which reads the newest sample and sets the values and the head rotation. Prints,
median and 95th percentile:

* grab -> sample ready in the core (the pipeline's own latency, as ``bench_live.py`` measures it);
* grab -> values set in Blender (the tick's latency: the core's, the wait for the next tick, the setting),
  and sample ready -> values set (the timer's share alone);
* grab -> mesh evaluated (a depsgraph update after each tick that set values: what a redraw costs);

and the frames grabbed, tracked and dropped, the ticks, and the load average before and after: timings
mean something only on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "scripts")]
DATA = REPO.parent / "shared" / "data"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=None, help="a person's model (default: person C's, built once)")
    ap.add_argument("--video", type=Path, default=DATA / "person_c_take1.mp4")
    ap.add_argument("--fps", type=float, default=30.0, help="the rate the video is played at (default 30)")
    ap.add_argument("--head", choices=("default", "dense", "arkit", "dense-arkit"), default="dense-arkit")
    ap.add_argument("--work", type=Path, default=REPO / "out" / "bench_live")
    args = ap.parse_args()
    if args.model is None:
        landmarks = args.video.with_suffix(".landmarks68.csv")
        if not (args.video.exists() and landmarks.exists()):
            print(f"bench_live_blender.py: error: {args.video} and {landmarks} are needed (or --model)",
                  file=sys.stderr)
            return 2
        from bench_live import build_model

        args.model = build_model(args.video, landmarks, args.work)

    import bpy

    import blender_addon
    from blender_addon import headless, live

    print(f"load average before: {os.getloadavg()[0]:.2f}")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    blender_addon.register()
    head = headless.make_default_head("Head", arkit="arkit" in args.head, dense="dense" in args.head)
    bpy.context.view_layer.objects.active = head
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = round(args.fps), 1.0
    s = head.facemap
    s.live_source, s.capture_video, s.capture_model = "video", str(args.video), str(args.model)
    sess = live.start_session(bpy.context, head, video_fps=args.fps)
    evaluated: list[float] = []
    waited: list[float] = []
    ticks = 0
    t_run = time.perf_counter()
    while not sess.ended:
        ticks += 1
        if sess.tick():
            waited.append(sess.last.grabbed + sess.latencies[-1] - sess.last.ready)  # ready -> set
            bpy.context.evaluated_depsgraph_get().update()
            evaluated.append(time.perf_counter() - sess.last.grabbed)
        time.sleep(live.TIMER_STEP)  # Blender runs a timer again this long after it returned
    t_run = time.perf_counter() - t_run
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    if sess.feed.error:
        print(f"bench_live_blender.py: error: {sess.feed.error}", file=sys.stderr)
        return 1
    stats = sess.feed.pipe.stats
    n_vertices = len(head.data.vertices)
    blender_addon.unregister()

    def ms(a: object, q: float) -> float:
        return 1000.0 * float(np.percentile(np.asarray(a, dtype=np.float64), q))

    print(f"\n{args.video.name} played at {args.fps:g} fps as the camera, {t_run:.1f} s, head '{args.head}' "
          f"({n_vertices} vertices); {stats.grabbed} frames grabbed, {stats.samples} tracked, {stats.dropped} "
          f"dropped ({100 * stats.dropped / max(stats.grabbed, 1):.1f} %); {ticks} timer ticks, {sess.applied} set "
          f"values (a tick every {1000 * live.TIMER_STEP:.1f} ms)")
    print("\n| latency | median | 95th percentile |")
    print("|---|---|---|")
    print(f"| grab -> sample ready (core) | {stats.latency_ms(50):.1f} ms | {stats.latency_ms(95):.1f} ms |")
    print(f"| grab -> values set in Blender (timer tick) | {sess.latency_ms(50):.1f} ms | "
          f"{sess.latency_ms(95):.1f} ms |")
    print(f"| sample ready -> values set (the timer's share) | {ms(waited, 50):.1f} ms | {ms(waited, 95):.1f} ms |")
    print(f"| grab -> mesh evaluated (depsgraph update) | {ms(evaluated, 50):.1f} ms | {ms(evaluated, 95):.1f} ms |")
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
