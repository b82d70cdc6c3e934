"""The tracker's fast paths against the direct formulas they replace.

The search samples from (pose, shape) through precomputed rows, scores a sample with one product,
forms the alternating step's Q^T SD from a per-model matrix, finds nearest-inside pixels without
scipy and reads c with the normalisation folded into the products; each is checked here against the
plain computation on a synthetic take (identity 3, the conftest's), and the looser convergence
tolerance against the old one. No timing: speed is measured by scripts/bench_fit.py.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core.model.schemes import inter_ocular_distance


@pytest.fixture(scope="module")
def standard_model(synth_training: Path):
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.model.build import load_training_data

    d = synth_training
    return build_tracked_model(load_training_data(d / "video.mp4", d / "landmarks.csv", every=2), standard=True)


@pytest.fixture(scope="module")
def frames_and_truth(synth_performance: Path):
    from facemap_core.io.landmarks import read_landmarks_csv
    from facemap_core.io.video import VideoReader

    _, pts = read_landmarks_csv(synth_performance / "landmarks.csv")
    frames = list(itertools.islice(VideoReader(synth_performance / "video.mp4"), 60))
    return frames, pts[:60]


def _direct_residual(fitter, pyramid, points, level):
    """The search's residual as it was computed before the fast path: dense map, normalise, project out."""
    pl = min(level.index, len(pyramid) - 1)
    coords = level.sample_map.toarray() @ (points * 0.5**pl)
    t = cv2.remap(pyramid[pl], coords[:, 0].astype(np.float32).reshape(1, -1),
                  coords[:, 1].astype(np.float32).reshape(1, -1), cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_REPLICATE).reshape(-1).astype(np.float64)
    t = (t - t.mean()) / t.std()
    r = t - level.template
    basis = level.basis.astype(np.float64)
    r_po = r - basis @ (basis.T @ r)
    return r, float(np.mean(r_po**2)), coords


def test_pixel_map_is_the_barycentric_matrix(standard_model) -> None:
    frame = standard_model.frame
    pm = frame.pixel_map
    dense = pm.toarray()
    assert dense.shape == (frame.n_pixels, len(frame.points))
    assert np.allclose(dense.sum(axis=1), 1.0) and (np.count_nonzero(dense, axis=1) <= 3).all()
    # the frame's own landmarks map every reference pixel onto itself
    pix = np.stack([frame.pixel_cols, frame.pixel_rows], axis=1)
    assert np.abs(pm @ frame.points - pix).max() < 1e-9
    x = np.random.default_rng(0).normal(size=(len(frame.points), 5))
    assert np.allclose(pm @ x, dense @ x) and np.allclose(pm[10:20] @ x, (dense @ x)[10:20])


def test_nearest_inside_matches_scipy_edt() -> None:
    from scipy.ndimage import distance_transform_edt

    from facemap_core.fit.precompute import nearest_inside

    rng = np.random.default_rng(5)
    for _ in range(40):
        h, w = (int(v) for v in rng.integers(6, 50, 2))
        mask = np.zeros((h, w), np.uint8)
        hull = cv2.convexHull(rng.integers(0, [w, h], (6, 2)).astype(np.int32))
        cv2.fillPoly(mask, [hull], 1)
        mask = mask.astype(bool) | (rng.random((h, w)) < 0.03)
        _, (iy, ix) = distance_transform_edt(~mask, return_indices=True)
        jy, jx = nearest_inside(mask)
        assert (iy == jy).all() and (ix == jx).all()


def test_fast_score_matches_the_direct_residual(standard_model, frames_and_truth) -> None:
    from facemap_core.fit.search import get_fitter

    fitter = get_fitter(standard_model)
    frames, truth = frames_and_truth
    rng = np.random.default_rng(1)
    for i in (0, 25, 50):
        pyr = fitter.prepare(frames[i])
        q, p = fitter._project(standard_model.scheme.extend(truth[i]))
        for _ in range(3):
            qq = q * (1 + rng.normal(scale=0.01, size=4))
            pp = p + rng.normal(scale=0.3, size=p.shape) * fitter.shape_sd
            points = fitter._points(qq, pp)
            for level in fitter.levels:
                r, err_ref, coords = _direct_residual(fitter, pyr, points, level)
                pl = min(level.index, len(pyr) - 1)
                mx, my = fitter._coords(qq * 0.5**pl, pp, level)
                assert np.abs(mx[0] - coords[:, 0]).max() < 2e-3 and np.abs(my[0] - coords[:, 1]).max() < 2e-3
                score = fitter._score(fitter._sample(pyr, qq, pp, level), level)
                assert score.err == pytest.approx(err_ref, rel=2e-3, abs=1e-6)
                step_ref = level.update.astype(np.float64) @ r
                assert np.abs(score.step - step_ref).max() <= 2e-3 * np.abs(step_ref).max() + 1e-6
                # the general path (any points) gives the same score
                assert fitter.residual(pyr, points, level.index) == pytest.approx(err_ref, rel=2e-3, abs=1e-6)


def test_alternating_step_products_match_the_direct_ones(standard_model, frames_and_truth) -> None:
    from facemap_core.fit.search import get_fitter

    fitter = get_fitter(standard_model)
    level = fitter.levels[0]
    lam = np.random.default_rng(2).normal(size=level.basis.shape[1]).astype(np.float32)
    gx, gy = level.basis_gx @ lam, level.basis_gy @ lam
    sd = gx[:, None] * level.jac_x + gy[:, None] * level.jac_y
    mq_direct = level.basis.astype(np.float64).T @ sd.astype(np.float64)
    mq_fast = (lam.astype(np.float64) @ level.refine_mq).reshape(mq_direct.shape)
    assert np.allclose(mq_fast, mq_direct, rtol=1e-4, atol=1e-4 * np.abs(mq_direct).max())
    e = np.random.default_rng(3).normal(size=len(gx)).astype(np.float32)
    rhs_fast = level.jac_xy.T @ np.concatenate([gx * e, gy * e])
    assert np.allclose(rhs_fast, sd.T @ e, rtol=1e-4, atol=1e-4 * np.abs(sd.T @ e).max())


def test_colour_read_out_matches_the_model_projection(standard_model, frames_and_truth) -> None:
    from facemap_core.fit.search import get_fitter

    fitter = get_fitter(standard_model)
    frames, truth = frames_and_truth
    for i in (3, 40):
        ext = standard_model.scheme.extend(truth[i])
        c_ref, _ = standard_model.project(frames[i], ext)
        c = fitter.project(frames[i], ext)
        assert np.abs(c - c_ref).max() < 1e-3 * max(1.0, np.abs(c_ref).max())
        fit = fitter.fit(frames[i], *fitter.project_points(ext))
        c_fit_ref, _ = standard_model.project(frames[i], fit.points)
        c_fit = fitter.project(frames[i], fit.points, fit)  # sample positions from the fit's pose and shape
        assert np.abs(c_fit - c_fit_ref).max() < 5e-3 * max(1.0, np.abs(c_fit_ref).max())


def test_looser_tolerance_tracks_as_well_as_the_old_one(standard_model, frames_and_truth) -> None:
    from facemap_core.fit.tracking import fit_video

    frames, truth = frames_and_truth
    scheme = standard_model.scheme
    iod = inter_ocular_distance(truth, scheme)
    errs, lost = {}, {}
    for name, opts in (("default", {}), ("old 0.02 px", {"tolerance": 0.02})):
        track = fit_video(standard_model, frames, fitter_options=opts)
        lost[name] = track.n_lost
        errs[name] = np.linalg.norm(track.landmarks - truth, axis=-1).mean(axis=-1) / iod
    assert lost["default"] <= lost["old 0.02 px"] + 1 and lost["default"] < len(frames) // 4, lost
    both = np.isfinite(errs["default"]) & np.isfinite(errs["old 0.02 px"])
    new_err, old_err = errs["default"][both], errs["old 0.02 px"][both]
    assert np.median(new_err) <= np.median(old_err) + 0.002, (np.median(new_err), np.median(old_err))
    assert np.median(np.abs(new_err - old_err)) < 0.005


def test_percentile30_is_numpys() -> None:
    from facemap_core.fit.tracking import _percentile30

    rng = np.random.default_rng(4)
    for n in (1, 2, 5, 7, 50, 249, 250):
        x = rng.gamma(2.0, 0.01, size=n)
        assert _percentile30(x) == pytest.approx(float(np.percentile(x, 30)), rel=1e-12, abs=1e-15)


def test_refiner_jacobian_takes_the_model_texture_as_its_basis(standard_model) -> None:
    """The combined refinement's update matrix equals the one from differencing the whole residual (sampled
    texture minus the model's texture of c): the model texture is linear in c, so its part is its basis."""
    from facemap_core.fit.refine import DEFAULT_DELTA, CombinedRefiner, _pose_delta
    from facemap_core.model.appearance import normalise_texture

    model = standard_model
    ref = CombinedRefiner(model)
    k = model.n_modes

    def residual(p: np.ndarray) -> np.ndarray:
        shape = _pose_delta(p[:4]).apply(model.shape_from_params(p[4:]))
        g, _, _ = normalise_texture(ref._sample(ref.mean_image, model.to_frame_points(shape)))
        return g - model.texture_from_params(p[4:])

    scale = 1.0 / np.sqrt(model.scheme.n_model_points)
    steps = np.concatenate([[0.01, 0.01, 0.01 * scale, 0.01 * scale], DEFAULT_DELTA * ref.sd])
    jac = np.stack([(residual(e) - residual(-e)) / (2 * s) for e, s in
                    ((np.eye(4 + k)[j] * steps[j], steps[j]) for j in range(4 + k))], axis=1)
    jc = jac[:, 4:]
    h = np.linalg.inv(jc.T @ jc + ref.precision + 1e-9 * np.eye(k))
    want = h @ jc.T
    got = ref.update[4:].astype(np.float64)
    assert np.abs(ref.update[:4]).max() == 0.0  # the pose is not refined
    assert np.allclose(got, want, rtol=0, atol=1e-3 * np.abs(want).max())
