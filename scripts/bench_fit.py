"""Benchmark of video fitting: projection only, full tracking on 1 and 2 threads, and the model's size.

    python scripts/bench_fit.py [--video V --landmarks L] [--every 5] [--frames N] [--repeat R]
    python scripts/bench_fit.py --memory [--video V --landmarks L]
    python scripts/bench_fit.py --profile [--video V --landmarks L] [--every 2] [--repeat R]

``--profile`` times ``facemap fit`` as a whole process on a standard model made by
``facemap build --scheme ibug68 --standard --every N`` (default every 2nd frame): once under
cProfile (imports included) and ``--repeat`` times with wall-clock stage timers wrapped round the
stages' functions, and prints each stage's seconds and share of the whole process, its frames/s
and the fit's median landmark error (NME: mean point error over the inter-ocular distance, against
the reference landmarks); then, on Linux, the plain command ``--repeat`` times pinned to one
processor (the bar's "one core"), its median and fastest frames/s. The remaining modes are below.

``--memory`` instead tracks the whole of ``../shared/data/talking_face.mp4``
(4800 frames; its own model from every 5th frame) the way ``facemap fit`` does,
streaming rows to files, and prints the process's resident memory (RSS) and
tracemalloc's current and peak Python allocations every 10 % of the video:
flat numbers mean memory does not grow with the video's length.

Default take: ``../shared/data/person_c_take1.mp4`` with its reference landmarks
(the README's real-data model: standard, ibug68, every 5th frame); where that
folder is absent, a synthetic take is made instead. Every measurement runs in
a fresh subprocess whose OpenCV and BLAS thread counts are fixed before numpy
is imported (OMP/OPENBLAS/MKL_NUM_THREADS and cv2.setNumThreads). Frames are
decoded once into memory first, so the numbers are for the fitting itself;
the "with decoding" column streams the file as ``facemap fit`` does.
Each figure is the best of ``--repeat`` runs (the machine may be shared).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"


def _worker(args: argparse.Namespace) -> None:
    import cv2

    cv2.setNumThreads(args.threads)
    import numpy as np

    from facemap_core.fit.threads import set_threads

    set_threads(args.threads)

    from facemap_core.fit.search import get_fitter
    from facemap_core.fit.tracking import fit_video
    from facemap_core.io.landmarks import read_landmarks_csv
    from facemap_core.io.video import VideoReader
    from facemap_core.model.storage import load_model

    model = load_model(args.model)
    fitter = get_fitter(model)
    frames = []
    for i, img in enumerate(VideoReader(args.video)):
        if args.frames and i >= args.frames:
            break
        frames.append(img)
    out: dict[str, float] = {}
    if args.mode == "project":
        _, pts = read_landmarks_csv(args.landmarks)
        ext = model.scheme.extend(pts[: len(frames)])
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            for img, p in zip(frames, ext):
                fitter.project(img, p)
            best = min(best, time.perf_counter() - t0)
        out["seconds"] = best
    elif args.mode == "track":
        best, best_cpu = np.inf, np.inf
        lost = 0
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            tr = fit_video(model, frames, keep=True, threads=args.threads)
            best = min(best, time.perf_counter() - t0)
            best_cpu = min(best_cpu, time.process_time() - c0)
            lost = tr.n_lost
        out["seconds"], out["cpu_seconds"], out["lost"] = best, best_cpu, lost
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            fit_video(model, VideoReader(args.video) if not args.frames else frames, keep=False, threads=args.threads)
            best = min(best, time.perf_counter() - t0)
        out["seconds_with_decoding"] = best if not args.frames else float("nan")
    out["frames"] = len(frames)
    print(json.dumps(out))


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def memory(video: Path, landmarks: Path, every: int) -> None:
    import tracemalloc

    sys.path.insert(0, str(REPO))
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.fit.track import TrackWriter
    from facemap_core.fit.tracking import fit_video
    from facemap_core.io.video import VideoReader
    from facemap_core.model.build import load_training_data

    model = build_tracked_model(load_training_data(video, landmarks, "ibug68", every=every), standard=True, variance=0.95)
    reader = VideoReader(video)
    total = reader.frame_count or 1
    tmp = Path(tempfile.mkdtemp(prefix="facemap_bench_mem_"))
    writer = TrackWriter(tmp / "traj.csv", model.scheme.n_points, model.n_modes, landmarks=tmp / "lm.csv",
                         params=tmp / "c.npz")
    tracemalloc.start()
    marks = {max(1, round(total * k / 10)) for k in range(1, 11)}
    print(f"{'frame':>7}{'RSS MB':>10}{'traced now MB':>15}{'traced peak MB':>16}")
    t0 = time.perf_counter()

    def sink(ff) -> None:
        writer(ff)
        if ff.index + 1 in marks or ff.index == 0:
            cur, peak = tracemalloc.get_traced_memory()
            print(f"{ff.index + 1:>7}{_rss_mb():>10.1f}{cur / 1e6:>15.2f}{peak / 1e6:>16.2f}", flush=True)

    track = fit_video(model, reader, keep=False, sink=sink)
    writer.close()
    dt = time.perf_counter() - t0
    print(f"{track.frames_read} frames, {track.stats['lost']} lost, {track.frames_read / dt:.0f} frames/s "
          f"(with tracemalloc on); outputs in {tmp}")


#: Profile stages: (name, [(module path suffix, function name), ...]); cProfile's cumulative time of each.
STAGES: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("start-up/imports", (("<frozen importlib._bootstrap>", "_find_and_load"),)),
    ("model load", (("model/storage.py", "load_model"),)),
    ("decode", (("io/video.py", "__iter__"), ("io/video.py", "__init__"))),
    ("detection (Haar)", (("fit/detect.py", "detect"),)),
    ("POIC search (fit/search.py)", (("fit/search.py", "fit"), ("fit/search.py", "prepare"),
                                     ("fit/search.py", "get_fitter"))),
    ("refinement (fit/refine.py)", (("fit/refine.py", "refine"), ("fit/refine.py", "get_refiner"))),
    ("read-out (c, actions)", (("fit/search.py", "project"), ("model/action_modes.py", "action_values"))),
    ("writing", (("fit/track.py", "__call__"), ("fit/track.py", "close"), ("fit/track.py", "__init__"))),
)


def _timed(store: dict[str, float], stage: str, fn: Callable) -> Callable:
    def wrapper(*a, **k):
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            store[stage] = store.get(stage, 0.0) + time.perf_counter() - t0
    return wrapper


def _timed_iter(store: dict[str, float], stage: str, fn: Callable) -> Callable:
    def wrapper(self):
        it = fn(self)
        while True:
            t0 = time.perf_counter()
            try:
                item = next(it)
            except StopIteration:
                store[stage] = store.get(stage, 0.0) + time.perf_counter() - t0
                return
            store[stage] = store.get(stage, 0.0) + time.perf_counter() - t0
            yield item
    return wrapper


def _stage_worker(fit_argv: list[str]) -> None:
    """``facemap fit`` in this process with wall-clock timers round each stage's functions; prints JSON."""
    t_start = time.perf_counter()
    store: dict[str, float] = {}
    import cv2  # noqa: F401  (the imports `facemap fit` makes, done here so they are timed as such)

    from facemap_core.cli.main import main as cli_main
    from facemap_core.fit import detect, refine, search, track, tracking
    from facemap_core.io import video
    from facemap_core.model import action_modes, storage  # noqa: F401
    store["start-up/imports"] = time.perf_counter() - t_start
    storage.load_model = _timed(store, "model load", storage.load_model)
    video.VideoReader.__init__ = _timed(store, "decode", video.VideoReader.__init__)
    video.VideoReader.__iter__ = _timed_iter(store, "decode", video.VideoReader.__iter__)
    detect.FaceDetector.detect = _timed(store, "detection (Haar)", detect.FaceDetector.detect)
    for name in ("fit", "prepare"):
        setattr(search.Fitter, name, _timed(store, "POIC search (fit/search.py)", getattr(search.Fitter, name)))
    tracking.get_fitter = _timed(store, "POIC search (fit/search.py)", tracking.get_fitter)
    refine.CombinedRefiner.refine = _timed(store, "refinement (fit/refine.py)", refine.CombinedRefiner.refine)
    refine.get_refiner = _timed(store, "refinement (fit/refine.py)", refine.get_refiner)
    search.Fitter.project = _timed(store, "read-out (c, actions)", search.Fitter.project)
    tracking.action_values = _timed(store, "read-out (c, actions)", tracking.action_values)
    for name in ("__init__", "__call__", "close"):
        setattr(track.TrackWriter, name, _timed(store, "writing", getattr(track.TrackWriter, name)))
    rc = cli_main(fit_argv)
    store["total"] = time.perf_counter() - t_start
    print(json.dumps({"rc": rc, "stages": store}))


def _cprofile_stages(prof: Path) -> tuple[dict[str, float], float]:
    import pstats

    st = pstats.Stats(str(prof))
    out: dict[str, float] = {}
    for stage, funcs in STAGES:
        for (fname, _, func), (_, _, _, ct, _) in st.stats.items():  # type: ignore[attr-defined]  # pstats' raw table
            if any(fname.replace("\\", "/").endswith(suf) and func == fn for suf, fn in funcs):
                out[stage] = out.get(stage, 0.0) + ct
    return out, float(st.total_tt)  # type: ignore[attr-defined]  # typeshed leaves Stats' totals out


def _median_nme(fitted: Path, reference: Path) -> tuple[float, int]:
    import numpy as np

    from facemap_core.io.landmark_formats import read_landmarks
    from facemap_core.model.schemes import inter_ocular_distance, load_scheme

    fit, ref = read_landmarks(fitted).reindex(), read_landmarks(reference).reindex()
    n = min(len(fit.points), len(ref.points))
    err = np.linalg.norm(fit.points[:n] - ref.points[:n], axis=-1).mean(axis=-1)
    nme = err / inter_ocular_distance(ref.points[:n], load_scheme("ibug68"))
    ok = np.isfinite(nme)
    return float(np.median(nme[ok])), int(ok.sum())


def profile(video: Path, landmarks: Path, every: int, repeat: int) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="facemap_bench_profile_"))
    env = dict(os.environ, FACEMAP_PROGRESS="0")
    model = tmp / "model.npz"
    build = [sys.executable, "-m", "facemap_core.cli", "build", "--video", str(video), "--landmarks", str(landmarks),
             "--scheme", "ibug68", "--standard", "--every", str(every), "-o", str(model)]
    subprocess.run(build, env=env, cwd=REPO, check=True, capture_output=True)
    fit_argv = ["fit", str(model), str(video), "-o", str(tmp / "traj.csv"), "--landmarks-out", str(tmp / "lm.csv"),
                "--force"]
    prof = tmp / "fit.prof"
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "cProfile", "-o", str(prof), "-m", "facemap_core.cli", *fit_argv],
                   env=env, cwd=REPO, check=True, capture_output=True)
    prof_wall = time.perf_counter() - t0
    cp, cp_total = _cprofile_stages(prof)
    best: dict[str, float] | None = None
    best_wall = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, __file__, "--stage-worker", "--", *fit_argv], env=env, cwd=REPO,
                             capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if res.returncode != 0:
            sys.stderr.write(res.stderr)
            raise SystemExit("profile worker failed")
        r = json.loads(res.stdout.strip().splitlines()[-1])
        if wall < best_wall:
            best, best_wall = r["stages"], wall
    assert best is not None
    nme, n_ok = _median_nme(tmp / "lm.csv", landmarks)
    n = sum(1 for _ in open(tmp / "traj.csv")) - 1
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\n`facemap fit` on {video.name} ({n} frames), standard ibug68 model of 1 frame in {every}; "
          f"load average {load:.2f} on {os.cpu_count()} cores")
    print(f"{'stage':<32}{'wall s':>9}{'share':>8}{'cProfile s':>12}{'share':>8}")
    wall_other = best_wall - sum(best.get(s, 0.0) for s, _ in STAGES)
    interp = best_wall - best["total"]
    cp_other = cp_total - sum(cp.get(s, 0.0) for s, _ in STAGES)
    for stage, _ in STAGES:
        w, c = best.get(stage, 0.0), cp.get(stage, 0.0)
        print(f"{stage:<32}{w:>9.3f}{100 * w / best_wall:>7.1f}%{c:>12.3f}{100 * c / cp_total:>7.1f}%")
    print(f"{'other (loop, CLI, exit)':<32}{wall_other - interp:>9.3f}{100 * (wall_other - interp) / best_wall:>7.1f}%"
          f"{cp_other:>12.3f}{100 * cp_other / cp_total:>7.1f}%")
    print(f"{'interpreter start-up/exit':<32}{interp:>9.3f}{100 * interp / best_wall:>7.1f}%{'-':>12}{'':>8}")
    print(f"{'whole process':<32}{best_wall:>9.3f}{100.0:>7.1f}%{cp_total:>12.3f}{100.0:>7.1f}%"
          f"   (cProfile run: {prof_wall:.2f} s wall)")
    print(f"whole-process {n / best_wall:.0f} frames/s (best of {repeat}); median NME {nme:.4f} of the "
          f"inter-ocular distance over {n_ok} tracked frames (in-sample: the model's frames are of this take)")
    if hasattr(os, "sched_setaffinity"):  # the plain command, pinned to one processor (Linux)
        cpu = min(os.sched_getaffinity(0))
        plain = ["fit", str(model), str(video), "-o", str(tmp / "plain.csv"), "--force"]  # as the bar: no extra outputs
        walls = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "facemap_core.cli", *plain], env=env, cwd=REPO, check=True,
                           capture_output=True, preexec_fn=lambda: os.sched_setaffinity(0, {cpu}))
            walls.append(time.perf_counter() - t0)
        print(f"`facemap fit MODEL VIDEO -o T.csv` pinned to one processor (cpu {cpu}), {repeat} runs: median {n / sorted(walls)[len(walls) // 2]:.0f} "
              f"frames/s, fastest {n / min(walls):.0f}")
    print(f"profile {prof}; outputs in {tmp}")


def _run(mode: str, threads: int, model: Path, video: Path, landmarks: Path, frames: int, repeat: int) -> dict:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(threads)
    env["FACEMAP_PROGRESS"] = "0"
    cmd = [sys.executable, __file__, "--worker", "--mode", mode, "--threads", str(threads), "--model", str(model),
           "--video", str(video), "--landmarks", str(landmarks), "--frames", str(frames), "--repeat", str(repeat)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=REPO)
    if res.returncode != 0:
        sys.stderr.write(res.stderr)
        raise SystemExit(f"benchmark worker failed ({mode}, {threads} thread(s))")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--video", type=Path, default=None)
    ap.add_argument("--landmarks", type=Path, default=None)
    ap.add_argument("--every", type=int, default=None, help="model of every Nth frame (default 5; --profile: 2)")
    ap.add_argument("--frames", type=int, default=0, help="use only the first N frames (0: all)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--memory", action="store_true", help="memory check on a long video instead")
    ap.add_argument("--profile", action="store_true", help="stage profile of `facemap fit` as a whole process")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="track", help=argparse.SUPPRESS)
    ap.add_argument("--threads", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--model", type=Path, default=None, help=argparse.SUPPRESS)
    if sys.argv[1:3] == ["--stage-worker", "--"]:  # the rest is `facemap fit`'s arguments
        _stage_worker(sys.argv[3:])
        return
    args = ap.parse_args()
    if args.worker:
        _worker(args)
        return

    if args.memory:
        video = args.video or DATA / "talking_face.mp4"
        memory(video, args.landmarks or video.with_suffix(".landmarks68.csv"), args.every or 5)
        return
    if args.profile:
        video = args.video or DATA / "person_c_take1.mp4"
        profile(video, args.landmarks or video.with_suffix(".landmarks68.csv"), args.every or 2, args.repeat)
        return
    args.every = args.every or 5
    sys.path.insert(0, str(REPO))
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.model.build import load_training_data
    from facemap_core.model.storage import save_model

    tmp = Path(tempfile.mkdtemp(prefix="facemap_bench_fit_"))
    video, landmarks = args.video, args.landmarks
    if video is None:
        if (DATA / "person_c_take1.mp4").exists():
            video, landmarks = DATA / "person_c_take1.mp4", DATA / "person_c_take1.landmarks68.csv"
        else:
            from facemap_core.synth import make_take, write_take

            write_take(make_take(11, "performance"), tmp / "take")
            video, landmarks = tmp / "take" / "video.mp4", tmp / "take" / "landmarks.csv"
    if landmarks is None:
        raise SystemExit("--landmarks is needed with --video")
    data = load_training_data(video, landmarks, "ibug68" if "68" in landmarks.name else None, every=args.every)
    model = build_tracked_model(data, standard=True, variance=0.95)  # the `facemap build --standard` default
    model_path = tmp / "model.npz"
    save_model(model_path, model)

    from facemap_core.fit.search import get_fitter

    fitter = get_fitter(model)
    pre = sum(lv.update.nbytes + lv.basis.nbytes + lv.template.nbytes + lv.coord_rows.nbytes + lv.proj.nbytes
              + lv.refine_mq.nbytes + lv.jac_xy.nbytes for lv in fitter.levels)
    pre += fitter.colour.tex_to_c.nbytes
    rows = []
    for mode, threads in (("project", 1), ("project", 2), ("track", 1), ("track", 2)):
        r = _run(mode, threads, model_path, video, landmarks, args.frames, args.repeat)
        rows.append((mode, threads, r))
    n = rows[0][2]["frames"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\nvideo {video.name}: {n} frames; model from every {args.every}th frame (standard, variance 0.95); "
          f"load average {load:.2f} on {os.cpu_count()} cores")
    print(f"{'measurement':<38}{'threads':>8}{'frames/s':>10}{'ms/frame':>10}{'  notes'}")
    for mode, threads, r in rows:
        fps = r["frames"] / r["seconds"]
        name = "projection only (landmarks given)" if mode == "project" else "full tracking (detect + fit + c)"
        note = ""
        if mode == "track":
            dec = r.get("seconds_with_decoding", float("nan"))
            note = (f"  cpu {1000 * r['cpu_seconds'] / r['frames']:.2f} ms/frame, lost {r['lost']}; "
                    f"with decoding {r['frames'] / dec:.0f} frames/s" if dec == dec else "")
        print(f"{name:<38}{threads:>8}{fps:>10.1f}{1000 / fps:>10.2f}{note}")
    print(f"\nmodel size: file {model_path.stat().st_size / 1e6:.2f} MB; {model.n_shape_modes} shape, "
          f"{model.n_texture_modes} texture, {model.n_modes} appearance modes; reference frame "
          f"{model.frame.size[0]}x{model.frame.size[1]} ({model.frame.n_pixels} pixels x {model.channels} channels)")
    print(f"fitter: {len(fitter.levels)} levels, {fitter.n_shape} shape + 4 pose parameters, "
          f"{fitter.n_appearance} luminance modes projected out; precomputed {pre / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
