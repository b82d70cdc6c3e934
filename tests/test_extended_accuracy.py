"""The extended actions (jaw, blinks) read correctly from detection alone, and do not take over Table 1's.

The test identity's model tracks a short performance take in which the jaw opens while the face frowns and
the eyes blink while the brows are up; the read-out must follow the truth for the jaw and the blinks, and
the nose wrinkle and the blinks must stay near 0 where only the jaw or only the brows move (§3.2).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from facemap_core.actions import EXTENDED_ACTIONS
from facemap_core.evaluate.metrics import trajectory_correlations
from facemap_core.fit.tracking import fit_video
from facemap_core.io.trajectories import read_trajectories
from facemap_core.model.storage import load_model


def test_extended_actions_track_without_taking_over_table1(extended_model_path: Path,
                                                           extended_performance: Path) -> None:
    model = load_model(extended_model_path)
    traj = fit_video(model, extended_performance / "video.mp4").to_trajectories()
    truth = read_trajectories(extended_performance / "truth.csv")
    assert set(EXTENDED_ACTIONS) <= set(traj.actions)
    r = trajectory_correlations(traj, truth)
    for a in EXTENDED_ACTIONS:
        assert r[a] >= 0.85, (a, r[a])
    assert r["nose_wrinkle"] >= 0.85, r
    assert min(r[a] for a in traj.actions[:10]) >= 0.85, r
    v = {a: traj.values[:, traj.actions.index(a)] for a in traj.actions}
    t = {a: truth.values[:, truth.actions.index(a)] for a in truth.actions}
    quiet_nose = (t["jaw_open"] > 0.3) & (t["nose_wrinkle"] < 0.02)
    if quiet_nose.any():  # the open jaw is not read as a nose wrinkle
        assert np.nanmean(v["nose_wrinkle"][quiet_nose]) < 0.25
    for side in ("left", "right"):
        quiet = (t[f"{side}_eye_blink"] < 0.02) & ((t["surprised_forehead"] > 0.3) | (t[f"{side}_brow_raise"] > 0.3))
        if quiet.any():  # raised brows are not read as a closing lid
            assert np.nanmean(v[f"{side}_eye_blink"][quiet]) < 0.2, side
        closed = t[f"{side}_eye_blink"] > 0.6
        if closed.any():
            assert np.nanmean(v[f"{side}_eye_blink"][closed]) > 0.5, side



def test_region_sample_of_an_aligned_shape_matches_the_tracked_shape() -> None:
    """A region's action in an all-points-aligned training shape gives back that shape (§3.1 samples, tracked as in §3.2).

    The face's rest is still and its region moves (the jaw drops); the training shape, aligned over all
    points, has the rest shifted too. Anchored on the rest, sampled on the region and realigned, the
    artificial shape must be the training shape itself, not carry the rest's shift twice.
    """
    from facemap_core.model.regions import anchor_shapes, realign_shapes, region_sample
    from facemap_core.model.shapes import fit_similarity, normalise_shape

    rng = np.random.default_rng(12)
    mean = normalise_shape(rng.normal(size=(40, 2)))
    mask = np.zeros(40)
    mask[:12] = 1.0  # the region: a quarter of the points
    raw = mean.copy()
    raw[:12] += np.array([0.0, 0.08]) + 0.01 * rng.normal(size=(12, 2))  # the region moves, the rest is still
    aligned = fit_similarity(raw, mean).apply(raw)[None]  # as Procrustes aligns a training shape
    tex = np.zeros((1, 3))

    def artificial(shapes: np.ndarray) -> np.ndarray:
        s, _ = region_sample(shapes, tex, mean, tex[0], mask, np.ones(3))
        return realign_shapes(s, mean)

    err = np.abs(artificial(anchor_shapes(aligned, mean, mask)) - aligned).max()
    assert err < 1e-9, err
    assert np.abs(artificial(aligned) - aligned).max() > 100 * max(err, 1e-9)  # without anchoring it drifts
