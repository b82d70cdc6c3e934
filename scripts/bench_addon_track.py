"""Benchmark: tracking inside Blender (the extension's Track operator) against ``facemap fit``, same take.

    python scripts/bench_addon_track.py [--video V --landmarks L] [--every 5] [--repeat 2] [--wheels DIR]

The Linux platform zip is built from ``--wheels`` (default build/wheels, see scripts/build_addon.py) and
installed into the bpy module with ``extensions.package_install_files``, in a process that sees only bpy
and numpy, so the zip's scipy and OpenCV wheels and its vendored core are what runs. There
``bpy.ops.facemap.track(video=..., model=...)`` runs its synchronous path (the bpy module has no event
loop) and bakes; its frames/s counts only the operator call (tracking, writing and the bake). The CLI
figure is ``facemap fit`` run as a process, its own frames/s line (tracking and writing). Default take:
``../shared/data/person_c_take1.mp4`` with the person's model from its reference landmarks (``facemap label``,
then ``facemap build --scheme ibug68 --every 5``, as the real chain builds it); without that folder a
synthetic take. The machine may be shared: the two
run alternately, ``--repeat`` rounds, and each figure is its best round.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
FACEMAP = [sys.executable, "-m", "facemap_core.cli"]

IN_BLENDER = r"""
import importlib, json, sys, time
import bpy
zip_path, model, video, out = sys.argv[1:5]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
scene = importlib.import_module("bl_ext.user_default.facemap.scene")
obj = scene.make_default_head(scene.DEFAULT_HEAD_NAME)
bpy.context.view_layer.objects.active = obj
bpy.ops.facemap.auto_map()
t0 = time.perf_counter()
bpy.ops.facemap.track(video=video, model=model, output=out, replace=True)
print("RESULT " + json.dumps({"seconds": time.perf_counter() - t0, "status": obj.facemap.status}))
"""


def _isolated_env(tmp: Path) -> dict[str, str]:
    """Environment for a Python that sees only bpy and numpy (as Blender's own Python does)."""
    import numpy

    site = Path(numpy.__file__).resolve().parents[1]
    d = tmp / "site"
    d.mkdir(exist_ok=True)
    for name in ("bpy", "numpy", "numpy.libs"):
        if (site / name).exists() and not (d / name).exists():
            (d / name).symlink_to(site / name)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(HOME=str(tmp / "home"), PYTHONPATH=str(d), PYTHONNOUSERSITE="1", FACEMAP_PROGRESS="0")
    return env


def _take(tmp: Path, args: argparse.Namespace) -> tuple[Path, Path, str]:
    """(video, model, description): the real take and its model, or a synthetic take."""
    if args.video or (DATA / "person_c_take1.mp4").exists():
        video = Path(args.video or DATA / "person_c_take1.mp4")
        landmarks = Path(args.landmarks or video.with_suffix(".landmarks68.csv"))
        model, labels = tmp / "model.npz", tmp / "labels.json"
        subprocess.run([*FACEMAP, "label", str(video), "--landmarks", str(landmarks), "-o", str(labels)], check=True,
                       capture_output=True)
        subprocess.run([*FACEMAP, "build", "--video", str(video), "--landmarks", str(landmarks), "--labels",
                        str(labels), "--scheme", "ibug68", "--every", str(args.every), "-o", str(model)], check=True,
                       capture_output=True)
        return video, model, f"{video.name}, its model (facemap label, build --every {args.every})"
    from facemap_core.synth import make_take, write_take

    write_take(make_take(7, "training"), tmp / "training")
    write_take(make_take(7, "performance", n_frames=200), tmp / "performance")
    model = tmp / "model.npz"
    subprocess.run([*FACEMAP, "build", "--video", str(tmp / "training/video.mp4"), "--landmarks",
                    str(tmp / "training/landmarks.csv"), "--labels", str(tmp / "training/labels.json"), "-o",
                    str(model)], check=True, capture_output=True)
    return tmp / "performance" / "video.mp4", model, "synthetic identity 7, 200 frames"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--video", default=None)
    ap.add_argument("--landmarks", default=None)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--wheels", default=str(REPO / "build" / "wheels"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        r = subprocess.run([sys.executable, str(REPO / "scripts" / "build_addon.py"), "--wheels", args.wheels,
                            "--platform", "linux-x64", "-o", str(tmp)], capture_output=True, text=True)
        if r.returncode != 0:
            print(r.stdout + r.stderr, file=sys.stderr)
            return 1
        (zip_path,) = tmp.glob("facemap-*-linux_x64.zip")
        video, model, what = _take(tmp, args)
        from facemap_core.io.video import count_frames

        n = count_frames(video)
        env = _isolated_env(tmp)
        best = {"blender": 0.0, "cli": 0.0}
        for i in range(args.repeat):
            out = tmp / f"blender_{i}.csv"
            r = subprocess.run([sys.executable, "-S", "-s", "-c", IN_BLENDER, str(zip_path), str(model), str(video),
                                str(out)], capture_output=True, text=True, env=env, cwd=tmp)
            line = next((ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")), None)
            if r.returncode != 0 or line is None or not out.exists():
                print(r.stdout[-2000:] + r.stderr[-2000:], file=sys.stderr)
                return 1
            best["blender"] = max(best["blender"], n / json.loads(line[7:])["seconds"])
            t0 = time.perf_counter()
            r = subprocess.run([*FACEMAP, "--quiet", "fit", str(model), str(video), "-o", str(tmp / f"cli_{i}.csv")],
                               capture_output=True, text=True)
            m = re.search(r"(\d+) frames/s", r.stdout)
            if r.returncode != 0 or m is None:
                print(r.stdout + r.stderr, file=sys.stderr)
                return 1
            best["cli"] = max(best["cli"], float(m[1]))
            print(f"round {i + 1}: Blender {best['blender']:.1f} fps, CLI {best['cli']:.0f} fps "
                  f"(CLI process {time.perf_counter() - t0:.1f} s)", file=sys.stderr)
        same = (tmp / "blender_0.csv").read_bytes() == (tmp / "cli_0.csv").read_bytes()
        if not same:
            import numpy as np

            from facemap_core.io.trajectories import read_trajectories

            a, b = (read_trajectories(tmp / f"{w}_0.csv").values for w in ("blender", "cli"))
            same = f"no; max |difference| {np.nanmax(np.abs(a - b)):.2g}, lost frames {'' if (np.isnan(a) == np.isnan(b)).all() else 'not '}the same"
    ratio = best["blender"] / best["cli"]
    print(f"take: {what}, {n} frames; best of {args.repeat} alternating rounds\n")
    print(f"{'run':<46} {'frames/s':>9} {'vs CLI':>7}")
    print(f"{'-' * 46} {'-' * 9} {'-' * 7}")
    print(f"{'facemap fit (CLI process)':<46} {best['cli']:9.1f} {1.0:7.2f}")
    print(f"{'bpy.ops.facemap.track, sync path (installed zip)':<46} {best['blender']:9.1f} {ratio:7.2f}")
    print(f"\ntrajectories files identical: {same}; within 20 %: {ratio >= 0.8}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
