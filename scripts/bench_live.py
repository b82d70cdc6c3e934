#!/usr/bin/env python
"""Benchmark of the live pipeline: latency, dropped frames, jitter at rest and lag on fast motion.

    .venv/bin/python scripts/bench_live.py [--model M.npz] [--video V] [--fps 30] [--sweep]

A video played in real time at ``--fps`` (default 30) is the camera; person C's action model
(default: built into ``out/bench_live/`` from ``../shared/data/person_c_take1.mp4`` as the walkthrough
does, ``facemap label`` then ``facemap build --scheme ibug68 --every 2``) tracks it live. Prints:

* latency from grab to values set in the core (median, 95th percentile), frames grabbed, tracked, dropped;
* jitter at rest: the median |second difference| over still frames (the slowest 40 % of the reference
  landmarks' motion), of a landmark (the nose tip, iBUG 30, in inter-ocular distances) and of the action
  values, for the clip tracked offline by ``facemap fit`` (raw, ``--smooth``, and raw then the live filter
  at the live frame times: the filter's effect with no frame dropped) and for the live run (the tracker's
  raw values and the live filter's);
* the lag on fast motion (the fastest 10 %): the delay that best aligns a smoothed signal with the raw
  one there, in ms; and the landmarks' median error against the clip's reference landmarks.

``--sweep`` also tries the live filter's One Euro settings on the offline track (at the live frame
times) and prints jitter, lag and error for each: how the defaults were chosen (docs/live.md).
Timings mean something only on a quiet machine: the load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
FACEMAP = [sys.executable, "-m", "facemap_core.cli"]
NOSE = 30


def build_model(video: Path, landmarks: Path, work: Path) -> Path:
    model = work / "model.npz"
    if model.exists():
        return model
    work.mkdir(parents=True, exist_ok=True)
    for args in (["label", video, "--landmarks", landmarks, "-o", work / "labels.json", "--force"],
                 ["build", "--video", video, "--landmarks", landmarks, "--labels", work / "labels.json",
                  "--scheme", "ibug68", "--every", "2", "-o", model, "--force"]):
        proc = subprocess.run([*FACEMAP, "--quiet", *map(str, args)], capture_output=True, text=True, cwd=REPO)
        if proc.returncode != 0:
            raise SystemExit(f"bench_live.py: error: facemap {args[0]} failed: {proc.stderr.strip()}")
    return model


def jitter(x: np.ndarray, centres: np.ndarray) -> float:
    """Median over ``centres`` of |x[i+1] - 2 x[i] + x[i-1]|: the Euclidean norm for a landmark (n, 2),
    the mean over the actions for the values (n, A)."""
    d = x[centres + 1] - 2 * x[centres] + x[centres - 1]
    per = np.linalg.norm(d, axis=1) if x.shape[1] == 2 else np.mean(np.abs(d), axis=1)
    return float(np.nanmedian(per))


def lag_ms(t: np.ndarray, raw: np.ndarray, smooth: np.ndarray, fast: np.ndarray) -> float:
    """The delay (ms, 0..200) that best aligns ``smooth(t)`` with ``raw(t - delay)`` on the ``fast`` frames
    (least squares; ``t``, ``raw`` and ``smooth`` are the kept frames')."""
    best, arg = np.inf, 0.0
    for d in np.arange(0.0, 0.2005, 0.002):
        shifted = np.stack([np.interp(t[fast] - d, t, raw[:, k]) for k in range(raw.shape[1])], axis=1)
        e = float(np.sum((smooth[fast] - shifted) ** 2))
        if e < best:
            best, arg = e, d
    return 1000 * arg


def motion(ref: np.ndarray, iod: np.ndarray) -> np.ndarray:
    """Per frame: the reference landmarks' mean speed (IOD per frame), over a 5-frame window."""
    speed = np.r_[0.0, np.nanmean(np.linalg.norm(np.diff(ref, axis=0), axis=2), axis=1) / iod[1:]]
    return np.convolve(np.nan_to_num(speed), np.ones(5) / 5, mode="same")


@dataclass
class Seq:
    """A track as the samples it has, in order: source frames, landmarks, action values, head yaw/pitch/roll."""

    frames: np.ndarray
    points: np.ndarray
    values: np.ndarray
    head: np.ndarray


class Measure:
    """The clip's reference: still and fast frames, inter-ocular distances, frame times at the live rate."""

    def __init__(self, ref: np.ndarray, iod: np.ndarray, fps: float, have: np.ndarray):
        self.ref, self.iod, self.fps, self.have = ref, iod, fps, have
        speed = motion(ref, iod)
        self.still = speed <= np.percentile(speed, 40)
        self.fast = speed >= np.percentile(speed, 90)

    def row(self, seq: Seq, raw: Seq | None = None) -> dict[str, float]:
        f = seq.frames
        centres = np.nonzero(self.still[f[1:-1]])[0] + 1  # consecutive samples around a still frame
        nose = seq.points[:, NOSE] / self.iod[f, None]
        e = np.linalg.norm(seq.points - self.ref[f], axis=2).mean(axis=1) / self.iod[f]
        out = {"still": len(centres), "nose": jitter(nose, centres), "actions": jitter(seq.values[:, self.have],
               centres), "yaw": jitter(seq.head[:, 1:2], centres), "error": float(np.nanmedian(e))}
        if raw is not None:  # the lag of ``seq`` behind ``raw`` (the same samples, unsmoothed) on fast motion
            t, fast = f / self.fps, np.nonzero(self.fast[f])[0]
            flat = lambda s: (s.points / self.iod[f, None, None]).reshape(len(f), -1)  # noqa: E731
            out.update(lag_points=lag_ms(t, flat(raw), flat(seq), fast),
                       lag_actions=lag_ms(t, raw.values[:, self.have], seq.values[:, self.have], fast),
                       lag_yaw=lag_ms(t, raw.head[:, 1:2], seq.head[:, 1:2], fast))
        return out


def apply_filter(settings, seq: Seq, fps: float, scale: np.ndarray) -> Seq:
    """The live filter run over a track at the frames' live times (no lost frames here)."""
    from facemap_core.live.smoothing import LiveFilter

    f = LiveFilter(seq.values.shape[1], seq.points.shape[1], settings)
    out = Seq(seq.frames, np.empty_like(seq.points), np.empty_like(seq.values), np.empty_like(seq.head))
    for k, frame in enumerate(seq.frames):
        out.values[k], out.head[k], out.points[k], _ = f.update(frame / fps, seq.values[k], seq.head[k],
                                                                seq.points[k], scale[k])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=None, help="a person's model (default: person C's, built once)")
    ap.add_argument("--video", type=Path, default=DATA / "person_c_take1.mp4")
    ap.add_argument("--landmarks", type=Path, default=None, help="the video's reference landmarks")
    ap.add_argument("--fps", type=float, default=30.0, help="the rate the video is played at (default 30)")
    ap.add_argument("--work", type=Path, default=REPO / "out" / "bench_live")
    ap.add_argument("--sweep", action="store_true", help="also sweep the live filter's settings offline")
    args = ap.parse_args()
    landmarks = args.landmarks or args.video.with_suffix(".landmarks68.csv")
    if not (args.video.exists() and landmarks.exists()):
        print(f"bench_live.py: error: {args.video} and its landmarks {landmarks} are needed", file=sys.stderr)
        return 2
    from facemap_core.fit.headpose import HeadPose
    from facemap_core.fit.tracking import fit_video
    from facemap_core.io.landmark_formats import read_landmarks
    from facemap_core.live import LiveFilterSettings, LivePipeline, VideoSource
    from facemap_core.live.smoothing import OneEuro
    from facemap_core.model.storage import load_model

    print(f"load average before: {os.getloadavg()[0]:.2f}")
    model = load_model(args.model or build_model(args.video, landmarks, args.work))
    i, j = model.scheme.inter_ocular
    ref = read_landmarks(landmarks).reindex().points.astype(np.float64)
    iod = np.linalg.norm(ref[:, i] - ref[:, j], axis=1)

    source = VideoSource(args.video, fps=args.fps)
    rows: list[tuple] = []
    pipe = LivePipeline(model, source, keep_images=False)
    pipe.add_sink(lambda s: rows.append((s.index, s.raw, s.values, s.raw_points, s.points, s.head)))
    t_run = time.perf_counter()
    stats = pipe.run()
    t_run = time.perf_counter() - t_run
    print(f"load average after the live run: {os.getloadavg()[0]:.2f}")
    print(f"\nlive run: {args.video.name} played at {args.fps:g} fps as the camera, {t_run:.1f} s; "
          f"{stats.grabbed} frames grabbed, {stats.samples} tracked, {stats.dropped} dropped "
          f"({100 * stats.dropped / max(stats.grabbed, 1):.1f} %), {stats.lost} lost")
    print(f"latency grab -> values set: median {stats.latency_ms(50):.1f} ms, "
          f"95th percentile {stats.latency_ms(95):.1f} ms")

    head = HeadPose.from_model(model, source.size)
    pose = lambda pts: head.frames(pts)[:, :3]  # noqa: E731  (roll, yaw, pitch), as LiveSample.head
    offline = fit_video(model, args.video)
    smoothed = fit_video(model, args.video, smooth=True)
    every = np.arange(len(offline))
    tracks = {"offline": Seq(every, offline.landmarks, offline.values, pose(offline.landmarks)),
              "smooth": Seq(every, smoothed.landmarks, smoothed.values, pose(smoothed.landmarks))}
    kept = np.array([r[0] for r in rows])
    raw_points = np.stack([r[3] for r in rows])
    tracks["live_raw"] = Seq(kept, raw_points, np.stack([r[1] for r in rows]), pose(raw_points))
    tracks["live"] = Seq(kept, np.stack([r[4] for r in rows]), np.stack([r[2] for r in rows]),
                         np.stack([r[5] for r in rows]))
    m = Measure(ref, iod, args.fps, np.isfinite(offline.values).all(axis=0))
    scale = np.linalg.norm(offline.landmarks[:, i] - offline.landmarks[:, j], axis=1)
    tracks["offline_live"] = apply_filter(LiveFilterSettings(), tracks["offline"], args.fps, scale)

    print("\n| track | still samples | jitter at rest: nose (IOD) / actions / yaw (deg) | landmark error (IOD) "
          "| lag on fast motion (ms): landmarks / actions / yaw |")
    print("|---|---|---|---|---|")
    for name, key, raw in (("offline `facemap fit`", "offline", None),
                           ("offline `facemap fit --smooth`", "smooth", "offline"),
                           ("offline, then the live filter (every frame)", "offline_live", "offline"),
                           ("live, the tracker's values", "live_raw", None),
                           ("live, the live filter", "live", "live_raw")):
        r = m.row(tracks[key], tracks[raw] if raw else None)
        lag = f"{r['lag_points']:.0f} / {r['lag_actions']:.0f} / {r['lag_yaw']:.0f}" if raw else "-"
        print(f"| {name} | {r['still']} | {r['nose']:.4f} / {r['actions']:.4f} / {r['yaw']:.3f} | "
              f"{r['error']:.4f} | {lag} |")

    if args.sweep:
        print("\nthe live filter's One Euro settings on the offline track, at the live frame times:")
        print("| min_cutoff (Hz) | beta | landmarks: nose jitter, lag ms, error | actions: jitter, lag ms "
              "| yaw: jitter, lag ms (beta / 50) |")
        print("|---|---|---|---|---|")
        base = tracks["offline"]
        for cutoff in (0.25, 0.5, 1.0, 1.5, 2.5, 4.0):
            for beta in (0.0, 0.5, 2.0, 8.0, 16.0, 32.0, 64.0):
                s = OneEuro(cutoff, beta)
                r = m.row(apply_filter(LiveFilterSettings(values=s, points=s, head=OneEuro(cutoff, beta / 50)),
                                       base, args.fps, scale), base)
                print(f"| {cutoff:g} | {beta:g} | {r['nose']:.4f}, {r['lag_points']:.0f}, {r['error']:.4f} | "
                      f"{r['actions']:.4f}, {r['lag_actions']:.0f} | {r['yaw']:.3f}, {r['lag_yaw']:.0f} |")
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
