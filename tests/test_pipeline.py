"""The method end to end on a synthetic actor: model (§2, §3.1), trajectories (§3.2), orthogonality (§4)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.evaluate.metrics import mean_off_diagonal, trajectory_correlations
from facemap_core.evaluate.report import orthogonality_for
from facemap_core.fit.calibrate import build_tracked_model
from facemap_core.fit.projection import project_video
from facemap_core.io.labels import read_labels
from facemap_core.io.trajectories import read_trajectories
from facemap_core.model.action_modes import action_values
from facemap_core.model.build import build_model, load_training_data, read_any_landmarks
from facemap_core.model.storage import load_model


@pytest.fixture(scope="module")
def training(synth_training: Path):
    d = synth_training
    return load_training_data(d / "video.mp4", d / "landmarks.csv"), read_labels(d / "labels.json")


def test_every_action_has_a_mode(action_model_path: Path):
    model = load_model(action_model_path)
    assert model.kind == "action_specific"
    # the build tracked its own training take once, for the tracked read-out's metric
    assert model.actions.tracking.frames > 100
    k = model.n_modes
    assert model.actions.tracking.whitener.shape == (k, k)
    assert set(model.actions.tracking.direction_max) == set(ACTIONS)
    assert set(model.actions.modes) == set(ACTIONS)
    assert model.actions.missing == ()
    modes = {}
    for a, e in model.actions.modes.items():
        modes.setdefault(e.mode, []).append(a)
    for names in modes.values():  # only a brow's raise and lowering may share a mode
        if len(names) > 1:
            assert len(names) == 2 and names[0].rsplit("_", 1)[0] == names[1].rsplit("_", 1)[0], names


def test_trajectories_follow_the_truth(action_model_path: Path, synth_performance: Path):
    model = load_model(action_model_path)
    d = synth_performance
    frames, points = read_any_landmarks(d / "landmarks.csv")
    traj, c = project_video(model, d / "video.mp4", frames, points)
    truth = read_trajectories(d / "truth.csv").values
    r = trajectory_correlations(traj.values, truth)
    assert min(r.values()) >= 0.9, r
    # the non-negative read-out lies in [0, 1]: 1 is the action's training maximum, and a face beyond it reads 1
    assert np.nanmax(traj.values) <= 1.0 and np.nanmin(traj.values) >= 0.0
    table = model.actions
    c0 = table.neutral_c
    for a in ("smile", "surprised_forehead", "left_brow_lower"):
        d, hi = table.directions[a], table.metric.direction_max[a]
        got = action_values(model, c0 + np.outer([0.5, 1.0, 2.0, 3.0, -1.0], hi * d))[:, ACTIONS.index(a)]
        np.testing.assert_allclose(got, [0.5, 1.0, 1.0, 1.0, 0.0], atol=0.02, err_msg=a)
    # the paper's one-mode read-out gives values in [-1, 1] too: the mode's training max (or |min|) reads 1 (-1),
    # beyond it is clipped; a mode shared by a brow's raise and lowering gives each only its own side
    by_mode = action_values(model, c, readout="mode")
    assert np.nanmax(np.abs(by_mode)) <= 1.0
    for a, e in table.modes.items():
        probe = np.zeros((4, model.n_modes))
        probe[:, e.mode] = e.sign * np.array([0.5 * e.max, 2.0 * e.max, 0.5 * e.min, 2.0 * e.min])
        got = action_values(model, probe, readout="mode")[:, ACTIONS.index(a)]
        want = [0.5, 1.0, 0.0, 0.0] if e.shared_with else [0.5, 1.0, -0.5, -1.0]
        np.testing.assert_allclose(got, want, atol=1e-9, err_msg=a)
    with_lost = c.copy()
    with_lost[5] = np.nan  # a lost frame stays NaN: no value is invented
    v_lost = action_values(model, with_lost)
    assert np.isnan(v_lost[5]).all() and np.isfinite(v_lost[4]).all()
    take_norm = action_values(model, c, limits="take")
    assert np.allclose(np.nanmax(take_norm, axis=0), 1.0)


def test_action_specific_model_is_more_orthogonal(training, action_model_path: Path):
    data, labels = training
    model = load_model(action_model_path)
    from facemap_core.model.build import samples_for_model

    shapes, textures = samples_for_model(model, Path(data.video), data.frames,
                                         data.image_points[:, : model.scheme.n_points])
    ortho = orthogonality_for(model, shapes, textures, data.frames, labels)
    standard = build_tracked_model(data, labels=labels, standard=True)
    ortho_std = orthogonality_for(standard, data.shapes, data.textures, data.frames, labels)
    assert np.allclose(np.diag(ortho), 1.0)
    assert np.allclose(ortho, ortho.T)
    assert mean_off_diagonal(ortho) <= 0.10
    assert mean_off_diagonal(ortho) < mean_off_diagonal(ortho_std)
    # the expression pairs (Table 1) are what the standard model cannot separate
    i, j = ACTIONS.index("surprised_forehead"), ACTIONS.index("smile")
    assert ortho[i, j] < 0.1


def test_partial_labels_leave_actions_out(training):
    data, labels = training
    partial = {k: v for k, v in labels.items() if k not in ("frown", "left_brow_lower")}
    model = build_tracked_model(data, labels=partial)
    assert sorted(model.actions.missing) == ["frown", "left_brow_lower"]
    c = model.params_from_sample(data.shapes[:5], data.textures[:5])
    vals = action_values(model, c)
    assert np.isnan(vals[:, ACTIONS.index("frown")]).all()
    assert np.isfinite(vals[:, ACTIONS.index("smile")]).all()


def test_artificial_samples_confine_change_to_their_region(training):
    from facemap_core.model.regions import artificial_training_set, point_masks, texture_masks

    data, _ = training
    p_masks = point_masks(data.scheme)
    t_masks = texture_masks(data.frame, data.scheme)
    mean_s, mean_t = data.shapes.mean(axis=0), data.textures.mean(axis=0)
    art_s, art_t, region_of = artificial_training_set(data.shapes[:20], data.textures[:20], mean_s, mean_t,
                                                      p_masks, t_masks, data.channels)
    assert len(art_s) == 80 and np.bincount(region_of).tolist() == [20, 20, 20, 20]
    lower = art_s[20:40]  # region R2
    outside = p_masks["lower_face"] == 0
    np.testing.assert_allclose(lower[:, outside], np.broadcast_to(mean_s[outside], lower[:, outside].shape))
    tex_out = np.repeat(t_masks["lower_face"], data.channels) == 0
    np.testing.assert_allclose(art_t[20:40][:, tex_out], np.broadcast_to(mean_t[tex_out], (20, tex_out.sum())),
                               atol=1e-6)
    # blended boundary: some pixels are strictly between 0 and 1
    m = t_masks["lower_face"]
    assert ((m > 0.05) & (m < 0.95)).sum() > 10


# --------------------------------------------------------------------------- signed read-out


def _neutral_mask(labels: dict, frames: np.ndarray) -> np.ndarray:
    m = np.zeros(len(frames), dtype=bool)
    for a, b in labels["neutral"]:
        m |= (frames >= a) & (frames <= b)
    return m


def test_neutral_reads_zero_and_weak_actions_are_not_clipped(training, action_model_path: Path):
    """The read-out explains c minus the neutral frames' mean: neutral is 0, and a weak action reads weak."""
    data, labels = training
    model = load_model(action_model_path)
    table = model.actions
    assert table.signed is False and len(table.neutral_c) == model.n_modes
    assert len(table.tracking.neutral_c) == model.n_modes  # the tracker's own reading of neutral
    c = model.params_from_sample(data.shapes, data.textures)
    neutral = _neutral_mask(labels, data.frames)
    vals = action_values(model, c[neutral])
    assert np.median(np.abs(vals)) < 0.02 and np.percentile(vals, 95) < 0.1
    c0 = table.neutral_c
    for a in ("smile", "surprised_forehead", "left_brow_raise"):
        d, hi = table.directions[a], table.metric.direction_max[a]
        for s in (0.05, 0.1, 0.3):
            got = action_values(model, c0 + s * hi * d)[0]
            assert abs(got[ACTIONS.index(a)] - s) < 0.02, (a, s, got)
            assert np.abs(np.delete(got, ACTIONS.index(a))).max() < 0.02, (a, s, got)


def test_signed_readout_keeps_the_mix_and_reads_the_opposite_side(training):
    from facemap_core.model.action_modes import normalise_values, raw_action_values

    data, labels = training
    model = build_model(data, labels=labels, signed=True)
    table = model.actions
    c = model.params_from_sample(data.shapes, data.textures)
    signed = raw_action_values(c, table)
    plain = raw_action_values(c, replace(table, signed=False))
    # wherever the non-negative mix has an action, the signed read-out has the same value
    on = plain > 0
    np.testing.assert_array_equal(signed[on], plain[on])
    assert (plain >= 0).all() and (signed[~on] <= 0).all()
    # a brow's raise and lowering are each other's opposite side: never negative
    for a in ("left_brow_raise", "left_brow_lower", "right_brow_raise", "right_brow_lower"):
        assert (signed[:, ACTIONS.index(a)] >= 0).all(), a
    # a face on the far side of neutral from the smile: a negative smile, and no other action invented
    c0 = c[_neutral_mask(labels, data.frames)].mean(axis=0)
    d = table.directions["smile"]
    hi = table.metric.direction_max["smile"]
    frames = c0 + np.outer([0.0, 0.2, 0.4], -hi * d)
    vals = action_values(model, frames)
    smile = vals[:, ACTIONS.index("smile")]
    assert smile[2] < smile[1] < smile[0] + 1e-9 and smile[2] < -0.15, smile
    assert np.abs(np.delete(vals[2] - vals[0], ACTIONS.index("smile"))).max() < 0.5 * abs(smile[2] - smile[0])
    # the non-negative read-out clips the same frames' smile to 0
    plain_table = replace(table, signed=False)
    flat = normalise_values(raw_action_values(frames, plain_table), plain_table)
    np.testing.assert_allclose(flat[:, ACTIONS.index("smile")], 0.0, atol=1e-9)
