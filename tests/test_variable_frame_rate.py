"""Variable frame rate: times come from the container's timestamps, through `facemap fit` and the bake."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from mp4_retime import retime, timescale

from facemap_core.cli.main import main as cli_main
from facemap_core.io.video import VideoReader


@pytest.fixture(scope="module")
def vfr_take(synth_performance: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    """The synthetic performance with its first 80 frames at 25 fps, the next 60 at 12.5 fps, the rest at 50."""
    src = synth_performance / "video.mp4"
    n = VideoReader(src).frame_count
    ticks = timescale(src)
    runs = [(80, ticks // 25), (60, ticks * 2 // 25), (n - 140, ticks // 50)]
    out = tmp_path_factory.mktemp("vfr") / "vfr.mp4"
    retime(src, out, runs)
    durations = np.concatenate([np.full(k, d / ticks) for k, d in runs])
    return out, np.concatenate([[0.0], np.cumsum(durations)[:-1]])


def test_reader_gives_the_container_timestamps(vfr_take):
    path, expected = vfr_take
    reader = VideoReader(path)
    frames = sum(1 for _ in reader)
    assert frames == len(expected)
    np.testing.assert_allclose(reader.timestamps, expected, atol=1e-3)
    # the container's mean rate is not any of the three: frame / fps would be wrong
    assert not np.allclose(np.arange(frames) / reader.fps, expected, atol=0.05)


def test_fit_writes_container_times(vfr_take, action_model_path: Path, tmp_path: Path):
    path, expected = vfr_take
    out = tmp_path / "t.csv"
    assert cli_main(["fit", str(action_model_path), str(path), "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert [int(r["frame"]) for r in rows] == list(range(len(expected)))
    np.testing.assert_allclose([float(r["time_s"]) for r in rows], expected, atol=1e-3)
    assert sum(int(r["lost"]) for r in rows) == 0


def test_retimed_bake_keeps_real_time(vfr_take, action_model_path: Path, tmp_path: Path):
    """Keyframes land at the container times: a slow stretch of the take covers more scene frames."""
    from facemap_core.io.trajectories import read_trajectories
    from facemap_core.targets import mapping as M

    path, expected = vfr_take
    out = tmp_path / "t.csv"
    assert cli_main(["fit", str(action_model_path), str(path), "-o", str(out)]) == 0
    traj = read_trajectories(out)
    frames, weights = M.compute_weights(traj, M.auto_match(["smile"], timing=M.Timing(retime=True)), scene_fps=25.0)
    # the take lasts expected[-1] s (+ one frame): at 25 scene frames/s that many frames, not one per video frame
    assert abs((frames[-1] - frames[0]) - expected[-1] * 25.0) <= 1.0
    assert len(weights["smile"]) == len(frames)
