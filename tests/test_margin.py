"""The tracked read-out's margin (§3.2): the tracker can take every shape the action model reads, and the
refinement of c keeps the fit's own points, on the synthetic actor (test identity, performance take).

A nose wrinkle raises the nostrils and upper lip by a few pixels. A standard model at 95 % of the shape
variance keeps too few shape modes to take that shape without the annoyed forehead it was trained with,
and a refinement that sampled the texture at the model's reconstruction of the points (rather than at the
points) read it partly as a smile.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.io.landmarks import read_landmarks_csv
from facemap_core.io.trajectories import read_trajectories
from facemap_core.io.video import VideoReader
from facemap_core.model.action_modes import action_values
from facemap_core.model.shapes import align_to_mean
from facemap_core.model.storage import load_model


@pytest.fixture(scope="module")
def model(action_model_path: Path):
    return load_model(action_model_path)


@pytest.fixture(scope="module")
def performance(synth_performance: Path) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    _, points = read_landmarks_csv(synth_performance / "landmarks.csv")
    truth = read_trajectories(synth_performance / "truth.csv").values
    return list(VideoReader(synth_performance / "video.mp4")), points, truth


def _shape_error(m, points: np.ndarray) -> np.ndarray:
    """Per frame, the mean distance (in the aligned frame) from each true shape to its reconstruction in m."""
    ext = m.scheme.extend(points)
    out = []
    for p in ext:
        aligned, _ = align_to_mean(p, m.mean_shape)
        rec = m.shape_pca.reconstruct(m.shape_params(aligned)).reshape(-1, 2)
        out.append(np.linalg.norm(rec - aligned, axis=1).mean())
    return np.asarray(out)


def test_tracker_takes_the_shapes_the_action_model_reads(model, performance) -> None:
    _, points, truth = performance
    tracker = model.tracker
    assert tracker is not None and tracker.shape_pca.n_modes >= model.shape_pca.n_modes
    # on the frames of lower-face actions performed without their trained forehead partner, the tracker's
    # shape space misses no more of the true shape than the action model's does
    lower = np.isin(ACTIONS, ["smile", "frown", "nose_wrinkle"])
    sel = truth[:, lower].max(axis=1) > 0.5
    assert sel.sum() >= 10
    e_tracker = _shape_error(tracker, points[sel]).mean()
    e_action = _shape_error(model, points[sel]).mean()
    assert e_tracker <= 1.25 * e_action, (e_tracker, e_action)


def test_refinement_at_the_true_points_keeps_what_projection_reads(model, performance) -> None:
    """From exact landmarks, refining c must not trade one action for another (it did: nose wrinkle for smile)."""
    from facemap_core.fit.refine import get_refiner
    from facemap_core.fit.search import get_fitter

    images, points, truth = performance
    ext = model.scheme.extend(points)
    reader, refiner = get_fitter(model), get_refiner(model)
    c_proj = np.stack([reader.project(img, p) for img, p in zip(images, ext)])
    c_ref, moved = [], []
    for img, p, c0 in zip(images, ext, c_proj):
        c, pts, _ = refiner.refine(img, p, c0)
        c_ref.append(c)
        moved.append(np.linalg.norm(pts - p, axis=1).mean())
    r_proj = _correlations(action_values(model, c_proj), truth)
    r_ref = _correlations(action_values(model, np.stack(c_ref)), truth)
    worst = min(r_ref, key=r_ref.get)
    assert r_ref[worst] >= min(r_proj.values()) - 0.02, (worst, r_ref, r_proj)
    # the refined points stay with the true ones (within half a pixel on average over the take)
    assert float(np.mean(moved)) < 0.5, np.mean(moved)


def _correlations(values: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    return {a: float(np.corrcoef(values[:, i], truth[:, i])[0, 1]) for i, a in enumerate(ACTIONS)
            if np.std(truth[:, i]) > 0}
