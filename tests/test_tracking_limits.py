"""Tracking's clock and lost-frame threshold (§3.2), and retargeting's limits on c, on the synthetic actor.

The lost threshold is ``min(max(0.15, 5 * baseline), 0.35)``, the baseline being the 30th percentile of the
take's tracked residuals (docs/notes/fitting.md). Sensor noise added to a static face raises the fit's
residual smoothly (the model cannot explain it), so takes with a chosen noise level give a chosen baseline, and
single noisier frames give residuals on either side of the threshold. These use a standard model, whose
own fit alone decides whether a frame is lost.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.io.trajectories import Trajectories
from facemap_core.io.video import VideoReader
from facemap_core.model.storage import load_model

#: The documented rule (not the module's constants, so that a change to those is caught).
FLOOR, FACTOR, CAP = 0.15, 5.0, 0.35


@pytest.fixture(scope="module")
def model(action_model_path: Path):
    return load_model(action_model_path)


@pytest.fixture(scope="module")
def standard_model(synth_training: Path):
    """A standard model (no tracker of its own, so its own fit alone decides a frame's fate)."""
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.model.build import load_training_data

    data = load_training_data(synth_training / "video.mp4", synth_training / "landmarks.csv")
    model = build_tracked_model(data, standard=True)
    assert model.tracker is None
    return model


@pytest.fixture(scope="module")
def first_frames(synth_performance: Path) -> list[np.ndarray]:
    return list(itertools.islice(VideoReader(synth_performance / "video.mp4"), 6))


# ----------------------------------------------------------------------------- the clock
@pytest.mark.parametrize("fps", [None, 10.0, 30.0])
def test_time_of_a_frame_list_starts_at_zero(model, first_frames: list[np.ndarray], fps: float | None):
    from facemap_core.fit.tracking import fit_video

    frames = first_frames[:4]
    track = fit_video(model, frames, fps=fps)
    rate = fps or 25.0  # a plain list of frames has no clock of its own: 25 fps unless told
    assert track.fps == rate
    np.testing.assert_array_equal(track.frames, np.arange(len(frames)))
    np.testing.assert_allclose(track.time_s, np.arange(len(frames)) / rate, rtol=0, atol=1e-12)
    np.testing.assert_allclose(track.to_trajectories().time_s, track.time_s)


def test_frame_list_and_video_file_share_one_clock(model, first_frames: list[np.ndarray], tmp_path: Path):
    """The same frames, given as a list or read from a constant-rate file, get the same times."""
    from facemap_core.fit.tracking import fit_video

    path = tmp_path / "five.mp4"
    h, w = first_frames[0].shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 20.0, (w, h))
    for f in first_frames[:5]:
        out.write(f)
    out.release()
    from_file = fit_video(model, path)
    assert from_file.fps == pytest.approx(20.0)
    np.testing.assert_allclose(from_file.time_s, np.arange(5) / 20.0, atol=1e-3)
    from_list = fit_video(model, first_frames[:5], fps=from_file.fps)
    np.testing.assert_allclose(from_list.time_s, from_file.time_s, atol=1e-3)


# ----------------------------------------------------------------------------- the lost threshold
def _noisy(base: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    if sigma == 0:
        return base.copy()
    return np.clip(base + rng.normal(0.0, sigma, base.shape), 0, 255).astype(np.uint8)


# name: (noise of the take, noise of a probe the threshold keeps, noise of a probe it loses). The probes lie
# 0.02-0.04 either side of the threshold, so that a change of 10-20% to any of its three numbers shows.
SCENARIOS = {
    "floor": (0.0, 14.0, 17.0),  # clean take: 5 x baseline ~0.04, so the floor 0.15 decides (probes ~0.125, ~0.165)
    "factor": (8.5, 21.0, 25.0),  # baseline ~0.055: 5 x baseline ~0.27 decides (probes ~0.24, ~0.31)
    "cap": (13.0, 25.0, 31.0),  # baseline ~0.11: 5 x baseline ~0.55, capped at 0.35 (probes ~0.30, ~0.39)
}


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_lost_threshold_adapts_to_the_take(standard_model, first_frames: list[np.ndarray], scenario: str):
    """A noisier frame is lost exactly when its residual is above min(max(0.15, 5 x baseline), 0.35)."""
    from facemap_core.fit.tracking import fit_video, track_frames

    take_sigma, keep_sigma, lose_sigma = SCENARIOS[scenario]
    rng = np.random.default_rng(sum(map(ord, scenario)))
    base = first_frames[0]
    sigmas = [take_sigma] * 12 + [keep_sigma, take_sigma, take_sigma, lose_sigma, take_sigma, take_sigma] * 2
    probes_keep, probes_lose = [12, 18], [15, 21]
    frames = [_noisy(base, s, rng) for s in sigmas]

    # every frame's residual, from a run that loses nothing
    permissive = list(track_frames(standard_model, frames, lost_residual=1.0, lost_factor=1000.0, max_residual=1.0))
    assert not any(f.lost for f in permissive)
    residual = np.array([f.residual for f in permissive])
    take = np.array([s == take_sigma for s in sigmas])
    baseline = float(np.percentile(residual[take], 30))
    threshold = min(max(FLOOR, FACTOR * baseline), CAP)
    # the take was made for this scenario: which term decides, and probes clear of the threshold
    deciding = {"floor": FACTOR * baseline < FLOOR, "factor": FLOOR < FACTOR * baseline < CAP,
                "cap": FACTOR * baseline > CAP}
    assert deciding[scenario], (scenario, baseline)
    assert (residual[take] < threshold - 0.03).all(), residual[take]
    assert (residual[probes_keep] < threshold - 0.015).all() and (residual[probes_lose] > threshold + 0.015).all(), \
        (threshold, residual[probes_keep], residual[probes_lose])
    # ... and each probe tells a wrong rule apart from the right one
    if scenario == "floor":
        assert (residual[probes_keep] > FACTOR * baseline + 0.02).all()  # kept only thanks to the floor
    if scenario in ("floor", "factor"):
        assert (residual[probes_lose] < CAP - 0.02).all()  # lost although below the cap
    if scenario == "factor":
        assert (residual[probes_keep] > FLOOR + 0.02).all()  # kept although above the floor
    if scenario == "cap":
        assert (residual[probes_lose] < FACTOR * baseline - 0.02).all()  # lost only because of the cap

    track = fit_video(standard_model, frames)  # the default thresholds
    expected = np.zeros(len(frames), dtype=bool)
    expected[probes_lose] = True
    np.testing.assert_array_equal(track.lost, expected)
    assert np.isnan(track.landmarks[probes_lose]).all() and (track.quality[probes_lose] == 0).all()
    assert np.isfinite(track.landmarks[~expected]).all() and (track.quality[~expected] > 0).all()


# ----------------------------------------------------------------------------- retargeting's limits on c
def _traj(values: np.ndarray) -> Trajectories:
    frames = np.arange(len(values))
    return Trajectories(frames, frames / 25.0, values, ACTIONS, 25.0)


def test_retargeted_parameters_stay_within_what_the_target_reached(model):
    """Every action at full intensity at once asks for a face the target's training never showed: each
    parameter is clipped to the target's limits, and a parameter within them is left alone."""
    from facemap_core.targets.retarget import param_limits, trajectories_to_params

    n = len(ACTIONS)
    neutral = trajectories_to_params(_traj(np.zeros((1, n))), model, readout="directions")[0]
    # one action at its trained maximum is a face the target reached: c is unclipped, and the offsets
    # from neutral add up (the read-out is linear in the actions)
    single_stats: dict = {}
    offsets = trajectories_to_params(_traj(np.eye(n)), model, readout="directions", stats=single_stats) - neutral
    assert single_stats["clipped_params"] == 0
    wanted = neutral + offsets.sum(axis=0)
    lim = param_limits(model)
    lo, hi = lim[:, 0], lim[:, 1]
    beyond = (wanted < lo - 1e-9) | (wanted > hi + 1e-9)
    assert beyond.any(), "every action at once should leave the target's range on some mode"
    assert not beyond.all(), "and stay inside it on others"

    stats: dict = {}
    values = np.ones((3, n))
    values[1] = 2.5  # beyond the training range of the values too: read as 1
    c = trajectories_to_params(_traj(values), model, readout="directions", stats=stats)
    assert stats["clipped_values"] == n and stats["clipped_params"] == 3 * int(beyond.sum())
    assert (c >= lo - 1e-12).all() and (c <= hi + 1e-12).all()
    for row in c:
        np.testing.assert_allclose(row[~beyond], wanted[~beyond], atol=1e-9)  # untouched where within range
        np.testing.assert_allclose(row[beyond], np.where(wanted < lo, lo, hi)[beyond], atol=1e-12)  # at the limit
