"""The live pipeline on a video stand-in camera: drops rather than queues, records what `facemap fit` writes,
recovers from a lost face; the live filter's hold and ease; the preview image; `facemap live`.

No real camera, no network beyond 127.0.0.1, no timed assertions: "slow" is a tracker that waits for
the camera to deliver more frames before it asks for the next one.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import facemap_interrupted

from facemap_core.fit.track import TrackWriter
from facemap_core.fit.tracking import fit_video, track_frames
from facemap_core.io.trajectories import read_trajectories
from facemap_core.io.video import VideoReader, VideoWriter
from facemap_core.live import LiveFilter, LiveFilterSettings, LivePipeline, VideoSource
from facemap_core.live.preview import BAR_POS, MESH, PreviewDrawer
from facemap_core.live.smoothing import ease_factor
from facemap_core.model.storage import load_model

REPO = Path(__file__).resolve().parents[1]
FACEMAP = [sys.executable, "-m", "facemap_core.cli.main"]
ENV = {**os.environ, "FACEMAP_PROGRESS": "0", "OPENBLAS_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}


@pytest.fixture(scope="module")
def model(action_model_path: Path):
    return load_model(action_model_path)


@pytest.fixture(scope="module")
def video(synth_performance: Path) -> Path:
    return synth_performance / "video.mp4"


@pytest.fixture(scope="module")
def blanked(video: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The performance with frames 50-89 blanked (no face): a face lost in the middle of a take."""
    out = tmp_path_factory.mktemp("live_blank") / "blanked.mp4"
    reader = VideoReader(video)
    with VideoWriter(out, reader.fps, reader.size) as w:
        for i, frame in enumerate(reader):
            w.write(np.full_like(frame, 128) if 50 <= i < 90 else frame)
            if i >= 139:
                break
    return out


def slow_tracker(source, frames_per_step: int):
    """``track_frames``, made slow: after each frame it waits until the camera has delivered
    ``frames_per_step`` more frames (or ended) before it takes the next one."""
    def tracker(model, frames, **options):
        for ff in track_frames(model, frames, **options):
            want = source.grabbed + frames_per_step
            yield ff
            while source.grabbed < want and not source.ended:
                time.sleep(0.002)
    return tracker


def csv_rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        return [r for r in csv.reader(f) if r and not r[0].startswith("#")]


# ----------------------------------------------------------------------------- the pipeline
def test_video_source_replays_every_frame_as_video_reader_decodes_it(video: Path):
    reader = VideoReader(video)
    expected = list(reader)
    source = VideoSource(video, realtime=False).start()
    got = list(source.frames())
    assert [f.index for f in got] == list(range(len(expected)))
    assert [f.time_s for f in got] == pytest.approx(reader.timestamps)
    assert all(np.array_equal(f.image, e) for f, e in zip(got, expected))
    assert source.dropped == 0 and source.finished


def test_a_camera_source_reads_a_stream_as_fast_as_it_comes(video: Path):
    from facemap_core.live import CameraSource
    from facemap_core.live.sources import parse_camera

    assert parse_camera("0") == 0 and parse_camera(" 2 ") == 2 and parse_camera(str(video)) == str(video)
    source = CameraSource(str(video)).start()  # a file given as a stream URL: no camera needed
    got = list(source.frames())
    assert source.ended and source.grabbed == VideoReader(video).frame_count
    assert len(got) + source.dropped == source.grabbed
    assert (got[0].time_s == 0.0) == (got[0].index == 0)  # seconds since the first grab (which may be dropped)
    assert all(b.index > a.index and b.time_s >= a.time_s for a, b in zip(got, got[1:]))


def test_a_slow_tracker_drops_frames_rather_than_queueing_them(model, video: Path, tmp_path: Path):
    source = VideoSource(video, fps=120.0)  # real time, 120 frames/s
    pipe = LivePipeline(model, source, tracker=slow_tracker(source, 4))
    seen: list[int] = []
    pipe.add_sink(lambda s: seen.append(s.index))
    pipe.record(tmp_path / "take.csv")
    stats = pipe.run()
    n = VideoReader(video).frame_count
    assert stats.grabbed == n  # the camera delivered every frame ...
    assert stats.dropped > 0 and stats.samples + stats.dropped == stats.grabbed  # ... the tracker took some
    steps = np.diff(seen)
    assert np.all(steps[:-1] >= 4) and steps[-1] >= 1  # each the newest: never one from a backlog (the last
    # wait is cut short by the end of the video)
    assert stats.samples <= n // 4 + 1
    # the recording is `facemap fit`'s on the frames the tracker kept, in the same order
    rows = csv_rows(tmp_path / "take.csv")
    assert [int(r[0]) for r in rows[1:]] == seen
    reader = VideoReader(video)
    images = list(reader)
    writer = TrackWriter.for_model(tmp_path / "fit.csv", model, reader.size)
    fit_video(model, [images[i] for i in seen], keep=False, sink=writer)
    writer.close()
    offline = csv_rows(tmp_path / "fit.csv")
    assert rows[0] == offline[0] and len(rows) == len(offline)
    assert [r[2:] for r in rows[1:]] == [r[2:] for r in offline[1:]]  # values, quality, lost, head: identical
    assert [float(r[1]) for r in rows[1:]] == pytest.approx([i / 120 for i in seen], abs=1e-6)  # played at 120


def test_a_lost_face_is_held_then_eased_to_neutral_and_found_again(model, blanked: Path, tmp_path: Path):
    settings = LiveFilterSettings(hold_s=0.2, ease_s=0.4)
    pipe = LivePipeline(model, VideoSource(blanked, realtime=False), settings)
    samples = []
    pipe.add_sink(samples.append)
    pipe.record(tmp_path / "take.csv")
    stats = pipe.run()
    assert stats.dropped == 0 and [s.index for s in samples] == list(range(140))
    states = [s.state for s in samples]
    assert all(st == "tracking" for st in states[5:50]) and all(st != "tracking" for st in states[52:88])
    first_lost = next(i for i in range(50, 60) if samples[i].lost)
    held = samples[first_lost - 1].values
    t_lost = samples[first_lost].time_s
    for s in samples[first_lost:88]:
        k, state = ease_factor(s.time_s - t_lost, 0.2, 0.4)
        assert s.state == state
        np.testing.assert_allclose(s.values, k * held, atol=1e-12)
    assert {"holding", "easing", "neutral"} <= set(states[first_lost:88])
    assert np.all(samples[87].values[np.isfinite(held)] == 0.0) and samples[87].head.tolist() == [0.0, 0.0, 0.0]
    back = next(i for i in range(90, 140) if not samples[i].lost)
    assert back <= 95 and all(st == "tracking" for st in states[back + 3:])  # detection finds it again
    assert samples[back].detected
    traj = read_trajectories(tmp_path / "take.csv")  # lost frames written as `facemap fit` writes them
    lost = traj.extra["lost"].astype(bool)
    assert lost[52:88].all() and np.isnan(traj.values[lost]).all()


def test_the_live_filter_restarts_from_what_it_showed_when_the_face_returns():
    f = LiveFilter(2, 3, LiveFilterSettings(hold_s=0.1, ease_s=0.2))
    pts = np.zeros((3, 2))
    for i in range(20):
        v, *_ = f.update(i / 30, np.array([0.8, -0.4]), np.array([5.0, 0, 0]), pts, 50.0)
    np.testing.assert_allclose(v, [0.8, -0.4], atol=1e-9)
    for i in range(20, 40):  # lost for 0.67 s: held, eased, at neutral
        v, h, p, state = f.update(i / 30, None)
    assert state == "neutral" and v.tolist() == [0.0, 0.0] and h.tolist() == [0.0, 0.0, 0.0] and np.isnan(p).all()
    v, _, p, state = f.update(40 / 30, np.array([0.8, -0.4]), np.array([5.0, 0, 0]), pts + 7, 50.0)
    assert state == "tracking" and 0 < v[0] < 0.8 and -0.4 < v[1] < 0  # on its way, no jump
    np.testing.assert_allclose(p, pts + 7)  # the landmarks are where the face now is
    raw = LiveFilter(2, 3, LiveFilterSettings(smooth=False))
    v, *_ = raw.update(0.0, np.array([0.3, 0.1]))
    assert v.tolist() == [0.3, 0.1]


def test_the_live_filter_cuts_jitter_at_rest():
    rng = np.random.default_rng(0)
    noisy = 0.2 + 0.01 * rng.standard_normal((300, 2))
    noisy[:, 1] = np.nan  # an action the model lacks
    f = LiveFilter(2, 1)
    out = np.array([f.update(i / 30, x)[0] for i, x in enumerate(noisy)])
    jitter = lambda a: float(np.median(np.abs(np.diff(a[30:, 0], 2))))  # noqa: E731
    assert jitter(out) < 0.5 * jitter(noisy) and np.isnan(out[:, 1]).all()


# ----------------------------------------------------------------------------- the preview image
def test_the_preview_draws_the_mesh_and_one_bar_per_action_the_model_reads(model, video: Path):
    pipe = LivePipeline(model, VideoSource(video, realtime=False))
    samples = []
    pipe.add_sink(samples.append)
    pipe.run(max_frames=20)
    drawer = PreviewDrawer(model, height=300, panel_width=240)
    s = samples[-1]
    img = drawer.draw(s, pipe.stats)
    width = round(s.image.shape[1] * 300 / s.image.shape[0])
    assert img.shape == (300, width + 240, 3) and img.dtype == np.uint8
    mesh = np.all(img[:, :width] == MESH, axis=2)
    assert mesh.sum() > 50
    ys, xs = np.nonzero(mesh)
    face = np.round(s.points * 300 / s.image.shape[0])
    assert face[:, 0].min() - 3 <= xs.min() and xs.max() <= face[:, 0].max() + 3

    def bar(values: np.ndarray) -> np.ndarray:  # positive-bar pixels per panel row band
        img = drawer.draw(type(s)(**{**s.__dict__, "values": values}))
        return np.all(img[:, width:] == BAR_POS, axis=2).sum(axis=1)

    v = np.zeros_like(s.values)
    v[0] = 0.9
    big = bar(v)
    v[0] = 0.2
    small = bar(v)
    assert big.sum() > 3 * small.sum() > 0
    lost = drawer.draw(type(s)(**{**s.__dict__, "state": "neutral"}))
    assert not np.all(lost[:, :width] == MESH, axis=2).any()


# ----------------------------------------------------------------------------- the command
def run_cli(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True, cwd=REPO, env=ENV, **kw)


def test_facemap_live_records_and_saves_the_video_and_refuses_to_overwrite(action_model_path: Path, video: Path,
                                                                           tmp_path: Path):
    take, saved = tmp_path / "take.csv", tmp_path / "cam.mp4"
    args = ["live", action_model_path, "--video", video, "--fps", "50", "--record", take, "--save-video", saved,
            "--frames", "15", "--no-preview"]
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    assert "tracked 15 of" in proc.stdout
    traj = read_trajectories(take)
    assert len(traj) == 15 and "head_yaw" in traj.extra
    assert np.all(np.diff(traj.frames) >= 1)
    n_saved = sum(1 for _ in VideoReader(saved))
    assert n_saved >= traj.frames[-1] + 1  # every frame the camera delivered, numbered as the record's
    assert not list(tmp_path.glob(".*"))  # no temporary files left
    again = run_cli(*args)
    assert again.returncode == 2 and again.stderr.strip().count("\n") == 0 and "exists; pass --force" in again.stderr
    for bad, needle in ((["--protocol", "p.json"], "needs no model"), (["--frames", "0"], "--frames must be")):
        proc = run_cli("live", action_model_path, "--video", video, *bad, "--no-preview")
        assert proc.returncode == 2 and proc.stderr.startswith("facemap: error:") and needle in proc.stderr
    proc = run_cli("live", "--video", video)
    assert proc.returncode == 2 and "a model is needed" in proc.stderr


def test_ctrl_c_stops_facemap_live_and_keeps_what_it_recorded(action_model_path: Path, video: Path, tmp_path: Path):
    from facemap_core.live import LiveLinkReceiver

    take = tmp_path / "take.csv"
    with LiveLinkReceiver(port=0, host="127.0.0.1") as rx:  # each packet follows a recorded frame
        p = facemap_interrupted(["live", str(action_model_path), "--video", str(video), "--loop", "--record",
                                 str(take), "--livelink-out", f"127.0.0.1:{rx.port}", "--no-preview"],
                                lambda: rx.received >= 5, ENV)
    out, err = p.stdout, p.stderr
    assert p.returncode == 0, err
    assert "stopped by Ctrl-C" in out
    assert len(read_trajectories(take)) >= 5
    assert not list(tmp_path.glob(".*"))
