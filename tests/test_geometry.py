"""Shapes, Procrustes, warps and PCA on generated data."""

from __future__ import annotations

import numpy as np
import pytest

from facemap_core.model.pca import fit_pca
from facemap_core.model.schemes import load_scheme
from facemap_core.model.shapes import Similarity, fit_similarity, generalised_procrustes
from facemap_core.model.warp import ReferenceFrame, triangulate, warp_triangles


def test_fit_similarity_recovers_transform():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 2))
    true = Similarity(1.7, 0.3, np.array([5.0, -2.0]))
    est = fit_similarity(src, true.apply(src))
    assert est.scale == pytest.approx(1.7)
    assert est.angle == pytest.approx(0.3)
    np.testing.assert_allclose(est.translation, [5.0, -2.0], atol=1e-9)
    back = est.inverse().apply(est.apply(src))
    np.testing.assert_allclose(back, src, atol=1e-9)
    np.testing.assert_allclose(Similarity.from_vector(est.as_vector()).apply(src), est.apply(src), atol=1e-9)


def test_procrustes_removes_pose():
    rng = np.random.default_rng(1)
    base = rng.normal(size=(30, 2))
    shapes = []
    for _ in range(12):
        sim = Similarity(rng.uniform(0.5, 2), rng.uniform(-0.5, 0.5), rng.normal(size=2) * 10)
        shapes.append(sim.apply(base + rng.normal(scale=0.01, size=base.shape)))
    aligned, mean = generalised_procrustes(np.stack(shapes), (0, 1))
    assert np.linalg.norm(mean) == pytest.approx(1.0)
    assert abs(mean[1, 1] - mean[0, 1]) < 1e-9  # eye pair horizontal
    spread = np.linalg.norm(aligned - mean, axis=(1, 2))
    assert spread.max() < 0.05


def test_reference_frame_identity_sampling_reproduces_image():
    rng = np.random.default_rng(2)
    pts = np.array([[10, 10], [50, 12], [30, 40], [12, 52], [55, 50], [32, 20]], dtype=float)
    frame = ReferenceFrame(pts, triangulate(pts), (64, 64))
    img = (rng.uniform(0, 255, size=(64, 64))).astype(np.uint8)
    tex = frame.sample(img, pts)
    np.testing.assert_array_equal(tex, img[frame.pixel_rows, frame.pixel_cols])


def test_warp_is_continuous_and_covers_the_hull():
    pts = np.array([[5, 5], [60, 5], [60, 60], [5, 60], [30, 30]], dtype=float)
    tri = triangulate(pts)
    src = np.tile(np.linspace(0, 255, 64, dtype=np.float32), (64, 1))  # horizontal ramp
    dst = pts.copy()
    dst[4] = [36, 28]
    out, mask = warp_triangles(src, pts, dst, tri, (64, 64))
    inside = mask[6:59, 6:59]
    assert inside.min() == 1.0  # no holes at triangle edges
    rows = out[10:55, 6:59]
    assert np.all(np.diff(rows, axis=1) > -1e-3)  # a monotone ramp stays monotone: no tearing


def test_pca_keeps_requested_variance():
    rng = np.random.default_rng(3)
    basis = np.linalg.qr(rng.normal(size=(400, 5)))[0]
    data = rng.normal(size=(300, 5)) * np.array([10, 5, 2, 1, 0.5]) @ basis.T + rng.normal(scale=0.01, size=(300, 400))
    p = fit_pca(data, 0.95)
    assert p.explained >= 0.95
    assert p.n_modes <= 4
    np.testing.assert_allclose(p.components.T @ p.components, np.eye(p.n_modes), atol=1e-8)
    with pytest.raises(ValueError):
        fit_pca(data, 1.5)


def test_derived_forehead_lies_above_brows():
    scheme = load_scheme("ibug68")
    rng = np.random.default_rng(4)
    from facemap_core.synth import make_take  # any plausible iBUG layout will do

    take = make_take(5, "performance", n_frames=3)
    pts68 = take.landmarks[:, :68]
    ext = scheme.extend(pts68 + rng.normal(scale=0.1, size=pts68.shape))
    assert ext.shape == (3, 77, 2)
    brow_y = pts68[:, 17:27, 1].min(axis=1)
    assert np.all(ext[:, 68:, 1].max(axis=1) < brow_y)  # image y grows downwards


def test_triangulate_drops_hull_slivers():
    from scipy.spatial import Delaunay

    from facemap_core.model.warp import MIN_ANGLE_DEG, _min_angles

    pts = np.array([[0.0, 0.0], [1.0, 0.002], [2.0, 0.0], [1.0, 1.0]])  # a nearly straight outline at the bottom
    raw = Delaunay(pts).simplices
    assert any(set(t) == {0, 1, 2} for t in raw.tolist())  # Delaunay keeps the sliver
    clean = triangulate(pts)
    assert len(clean) == len(raw) - 1
    assert set(np.unique(clean)) == set(range(len(pts)))  # no point is orphaned
    assert _min_angles(pts, clean).min() >= MIN_ANGLE_DEG
