"""Bake speed: FaceMap's bulk F-curve writing (keyframe_points.add + foreach_set) beside a keyframe_insert loop.

    .venv/bin/python scripts/bench_keyframe.py [--limit 60] [--sizes 1000 10000 100000]

For 10 shape keys x each size it prints the seconds of ``blender_addon.bake.bake_weights``
(the add-on's path: a new slotted Action on the Key datablock, one F-curve per key) and of
the naive ``key_block.keyframe_insert("value", frame=f)`` loop. The loop's cost is first
measured on small runs and extrapolated (it grows faster than linearly); sizes whose
estimate exceeds ``--limit`` seconds are skipped and their estimate is shown instead.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import bpy  # noqa: E402

from blender_addon import bake as fm_bake  # noqa: E402
from blender_addon.headless import quiet_blender  # noqa: E402

N_KEYS = 10


def _scene() -> bpy.types.Object:
    with quiet_blender():
        bpy.ops.wm.read_factory_settings(use_empty=True)
    me = bpy.data.meshes.new("bench")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("bench", me)
    bpy.context.scene.collection.objects.link(obj)
    obj.shape_key_add(name="Basis")
    for i in range(N_KEYS):
        obj.shape_key_add(name=f"key{i}", from_mix=False)
    return obj


def _weights(n: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    frames = np.arange(1, n + 1, dtype=np.float64)
    return frames, {f"key{i}": 0.5 + 0.5 * np.sin(frames / (7.0 + i)) for i in range(N_KEYS)}


def time_foreach_set(n: int, repeats: int = 3) -> float:
    best = float("inf")
    frames, weights = _weights(n)
    for r in range(repeats):
        obj = _scene()
        t0 = time.perf_counter()
        fm_bake.bake_weights(obj, frames, weights, f"bench{r}")
        best = min(best, time.perf_counter() - t0)
    return best


def time_keyframe_insert(n: int, budget: float = float("inf")) -> tuple[float, int]:
    """Seconds for the naive loop over n frames, and how many frames it finished within ``budget``."""
    obj = _scene()
    frames, weights = _weights(n)
    blocks = [obj.data.shape_keys.key_blocks[k] for k in weights]
    cols = list(weights.values())
    t0 = time.perf_counter()
    for j, f in enumerate(frames):
        for kb, w in zip(blocks, cols):
            kb.value = float(w[j])
            kb.keyframe_insert("value", frame=float(f))
        if j % 100 == 99 and time.perf_counter() - t0 > budget:
            return time.perf_counter() - t0, j + 1
    return time.perf_counter() - t0, n


def estimate_insert(sizes_measured: dict[int, float], n: int) -> float:
    """Fit t = a n + b n^2 (least squares, a, b >= 0) through the small runs and extrapolate."""
    ns = np.array(list(sizes_measured), dtype=float)
    ts = np.array(list(sizes_measured.values()))
    a_mat = np.stack([ns, ns ** 2], axis=1)
    coef, *_ = np.linalg.lstsq(a_mat, ts, rcond=None)
    coef = np.maximum(coef, 0.0)
    if coef.sum() == 0:
        coef[0] = ts.max() / ns.max()
    return float(coef[0] * n + coef[1] * n * n)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10_000, 100_000])
    ap.add_argument("--limit", type=float, default=60.0, help="skip keyframe_insert runs estimated above this (s)")
    args = ap.parse_args(argv)

    probes = {n: time_keyframe_insert(n)[0] for n in (250, 500, 1000, 2000)}
    rows = []
    for n in args.sizes:
        fast = time_foreach_set(n)
        est = estimate_insert(probes, n)
        if n in probes:
            slow, note = probes[n], "measured"
        elif est <= args.limit:
            secs, done = time_keyframe_insert(n, budget=args.limit)
            if done == n:
                slow, note = secs, f"measured (estimate was {est:.1f} s)"
                probes[n] = slow
            else:
                slow, note = None, (f"stopped after {secs:.0f} s at {done} of {n} frames "
                                    f"(estimate was {est:.0f} s)")
        else:
            slow, note = None, f"skipped: estimated {est:.0f} s > {args.limit:g} s"
        rows.append((n, fast, slow, note))

    print(f"bpy {bpy.app.version_string}; {N_KEYS} shape keys; times in seconds (foreach_set: best of 3)")
    head = f"{'frames':>8}  {'keys x frames':>13}  {'foreach_set':>11}  {'keyframe_insert':>15}  {'speed-up':>8}  note"
    print(head)
    print("-" * len(head))
    for n, fast, slow, note in rows:
        s = f"{slow:15.3f}" if slow is not None else f"{'-':>15}"
        up = f"{slow / fast:7.0f}x" if slow is not None else f"{'-':>8}"
        print(f"{n:>8}  {N_KEYS * n:>13}  {fast:11.4f}  {s}  {up}  {note}")
    print("keyframe_insert probe runs (10 keys): "
          + ", ".join(f"{n} frames {t:.2f} s" for n, t in sorted(probes.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
