"""Per-model precomputation of the AAM search (§3.2): luminance subspace, pyramid levels, POIC matrices.

What Matthews & Baker's project-out inverse compositional fitter (IJCV 2004) computes once per
model, and the folded colour projector for c; the design is in docs/notes/fitting.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ..model.appearance import AppearanceModel
from ..model.warp import ReferenceFrame

#: BGR -> luminance weights (OpenCV's COLOR_BGR2GRAY).
LUMA_BGR = np.array([0.114, 0.587, 0.299])


@dataclass
class Level:
    frame: ReferenceFrame
    sample_map: Any  # a scipy.sparse matrix (P_used, n): positions of the reference pixels the search uses
    scale: float  # aligned units -> this level's reference pixels
    offset: np.ndarray  # (2,) aligned -> level pixels: u = (x - lo) * scale + margin, offset = margin - lo*scale
    template: np.ndarray  # (P,) float32, normalised luminance mean
    basis: np.ndarray  # (P, m) float32 orthonormal: constant, template, luminance modes
    update: np.ndarray  # (4 + k, P) float32: (H + prior)^-1 SD_po^T
    prior_gain: np.ndarray  # (4 + k, k): (H + prior)^-1 [0; sigma^2 Lambda]
    disp_flat: np.ndarray  # (4 + k, 2n) vertex displacement per unit parameter (level pixels)
    local_affine: np.ndarray  # (2n, n): image points -> per-vertex local affine columns (see _compose)
    index: int  # level number (0 = the model's reference frame)
    jac_x: np.ndarray  # (P, 4 + k) float32: d(pixel x)/d(parameter), level pixels
    jac_y: np.ndarray
    basis_gx: np.ndarray  # (P, m) float32 gradients of the basis images (alternating refinement)
    basis_gy: np.ndarray  # basis, jac_* and basis_g* are column-major: the refinement's mat-vecs and its
    #                       per-pixel scaling of jac_* by the gradients run ~2x faster over contiguous columns
    prior: np.ndarray  # (4 + k, 4 + k) prior block of the normal equations
    # --- the per-iteration products of search.py (float32, rows laid out for one mat-vec each) ---
    coord_rows: np.ndarray  # (3 + 2k, P): [S0x; S0y; SBx; SBy; 1], sample positions = [a, -b, a p, -b p, tx] @ rows
    proj: np.ndarray  # (m + 4 + k, P): [basis^T; update]: subspace coefficients and POIC step of a centred sample
    update_template: np.ndarray  # (4 + k,) float64: update @ template (~0; subtracted for exactness)
    refine_mq: np.ndarray  # (m, m * (4 + k)): lambda @ refine_mq = basis^T SD(lambda), SD the alternating step's
    jac_xy: np.ndarray  # (2P, 4 + k): [jac_x; jac_y]



_NEAREST: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def nearest_inside(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of each pixel's nearest ``mask`` pixel (itself inside): the indices of
    ``scipy.ndimage.distance_transform_edt(~mask, return_indices=True)``, ties to the lowest column, then row.

    The nearest inside pixel of an outside one always has an outside 4-neighbour, so only those
    boundary pixels are candidates (a few hundred); results are cached per mask. No scipy import.
    """
    mask = np.asarray(mask, dtype=bool)
    key = (mask.shape, mask.tobytes())
    if key in _NEAREST:
        return _NEAREST[key]
    h, w = mask.shape
    rows, cols = np.indices((h, w))
    iy, ix = rows.copy(), cols.copy()
    out_r, out_c = np.nonzero(~mask)
    if mask.any() and len(out_r):
        edge = np.zeros_like(mask)
        edge[1:, :] |= ~mask[:-1, :]
        edge[:-1, :] |= ~mask[1:, :]
        edge[:, 1:] |= ~mask[:, :-1]
        edge[:, :-1] |= ~mask[:, 1:]
        cand_r, cand_c = np.nonzero(mask & edge)
        tie = (cand_c.astype(np.int64) * h + cand_r)  # lowest column, then row, among equal distances
        for lo in range(0, len(out_r), 2048):
            r, c = out_r[lo:lo + 2048, None], out_c[lo:lo + 2048, None]
            d2 = (r - cand_r[None]) ** 2 + (c - cand_c[None]) ** 2
            best = np.argmin(d2.astype(np.int64) * (w * h) + tie[None], axis=1)
            iy[out_r[lo:lo + 2048], out_c[lo:lo + 2048]] = cand_r[best]
            ix[out_r[lo:lo + 2048], out_c[lo:lo + 2048]] = cand_c[best]
    if len(_NEAREST) > 16:
        _NEAREST.clear()
    _NEAREST[key] = (iy, ix)
    return iy, ix


def _fill_outside(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Copy each outside-mask pixel from its nearest inside pixel (for gradients at the border)."""
    iy, ix = nearest_inside(mask)
    return image[iy, ix]


def _luminance(vectors: np.ndarray, channels: int) -> np.ndarray:
    """(P*channels, ...) interleaved texture vectors -> (P, ...) luminance."""
    if channels == 1:
        return np.asarray(vectors, dtype=np.float64)
    v = np.asarray(vectors, dtype=np.float64)
    rest = v.shape[1:]
    v = v.reshape(-1, channels, *rest)
    return np.tensordot(LUMA_BGR, v, axes=([0], [1])) if channels == 3 else v.mean(axis=1)


def _normalise(v: np.ndarray) -> np.ndarray:
    v = v - v.mean()
    return v / max(float(v.std()), 1e-9)


def orthonormal(columns: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    q, r = np.linalg.qr(columns)
    keep = np.abs(np.diag(r)) > tol * max(np.abs(np.diag(r)).max(), 1e-30)
    return q[:, keep]


def _resample(frame0: ReferenceFrame, frame1: ReferenceFrame, ratio: float, vectors: np.ndarray) -> np.ndarray:
    """Level-0 pixel vectors (P0, m) -> level-1 (P1, m), Gaussian-blurred then sampled at u0 = ratio * u1."""
    w0, h0 = frame0.size
    mask = frame0.mask.astype(np.float32)
    sigma = 0.5 * np.sqrt(max(ratio**2 - 1.0, 0.0)) + 1e-3
    xs = (frame1.pixel_cols * ratio).astype(np.float32).reshape(1, -1)
    ys = (frame1.pixel_rows * ratio).astype(np.float32).reshape(1, -1)
    out = np.empty((frame1.n_pixels, vectors.shape[1]), dtype=np.float64)
    blur_mask = cv2.GaussianBlur(mask, (0, 0), sigma)
    for j in range(vectors.shape[1]):
        img = np.zeros((h0, w0), dtype=np.float32)
        img[frame0.pixel_rows, frame0.pixel_cols] = vectors[:, j]
        img = _fill_outside(img, frame0.mask)
        img = cv2.GaussianBlur(img * mask, (0, 0), sigma) / np.maximum(blur_mask, 1e-3)
        img = _fill_outside(img, blur_mask > 0.3)
        out[:, j] = cv2.remap(img, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1)
    return out


def _gradients(frame: ReferenceFrame, vector: np.ndarray, channels: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Gradients of a (P * channels,) interleaved texture, same layout."""
    if channels > 1:
        per = [_gradients(frame, vector.reshape(-1, channels)[:, c]) for c in range(channels)]
        return (np.stack([g[0] for g in per], axis=1).reshape(-1), np.stack([g[1] for g in per], axis=1).reshape(-1))
    w, h = frame.size
    img = np.zeros((h, w), dtype=np.float64)
    img[frame.pixel_rows, frame.pixel_cols] = vector
    img = _fill_outside(img, frame.mask)
    gy, gx = np.gradient(img)
    return gx[frame.pixel_rows, frame.pixel_cols], gy[frame.pixel_rows, frame.pixel_cols]



def luminance_subspace(model: AppearanceModel, fc: int, appearance_variance: float) -> tuple[np.ndarray, int]:
    """Level-0 (P * fc, 1 + m) stack of the texture mean and its m leading modes (luminance when fc = 1), and m."""
    ch = model.channels
    if fc == 1:
        mean_l = _luminance(model.texture_pca.mean, ch)
        comps_l = _luminance(model.texture_pca.components, ch) * np.sqrt(model.texture_pca.variances)
    else:
        mean_l = np.asarray(model.texture_pca.mean, dtype=np.float64)
        comps_l = np.asarray(model.texture_pca.components, dtype=np.float64) * np.sqrt(model.texture_pca.variances)
    comps_l = comps_l - comps_l.mean(axis=0)
    u, sv, _ = np.linalg.svd(comps_l, full_matrices=False)
    var = sv**2
    frac = np.cumsum(var) / max(var.sum(), 1e-30)
    m = int(np.searchsorted(frac, appearance_variance) + 1) if appearance_variance < 1 else len(var)
    m = max(0, min(m, len(var)))
    modes0 = u[:, :m]
    return np.concatenate([mean_l[:, None], modes0], axis=1), m


def build_levels(frame0: ReferenceFrame, stack0: np.ndarray, fc: int, shape_basis: np.ndarray,
                 shape_precision: np.ndarray, n_levels: int, prior_weight: float, border: float,
                 s0: np.ndarray | None = None) -> list[Level]:
    """The search levels: level 0 is the model's reference frame, level l the same mesh at 1 / 2**l the size."""
    scale0, lo0, margin0 = frame0.shape_to_frame
    frames = [frame0]
    scales = [float(scale0)]
    offsets = [margin0 - np.asarray(lo0) * scale0]
    for lev in range(1, n_levels):
        r = 2.0**lev
        w, h = frame0.size
        f = ReferenceFrame(frame0.points / r, frame0.triangles, (int(np.ceil(w / r)), int(np.ceil(h / r))))
        frames.append(f)
        scales.append(scale0 / r)
        offsets.append(offsets[0] / r)
    levels: list[Level] = []
    for lev, f in enumerate(frames):
        if lev == 0:
            stack = stack0
        else:
            cols = stack0.shape[1]
            stack = _resample(frame0, f, 2.0**lev, stack0.reshape(frame0.n_pixels, fc * cols))
            stack = stack.reshape(f.n_pixels * fc, cols)
        template = _normalise(stack[:, 0])
        app = np.concatenate([np.ones((f.n_pixels * fc, 1)), template[:, None], stack[:, 1:]], axis=1)
        q_app = orthonormal(app)
        levels.append(make_level(lev, f, scales[lev], np.asarray(offsets[lev]), template, q_app, shape_basis,
                                 shape_precision, fc, prior_weight, border / 2.0**lev, s0))
    return levels


def make_level(index: int, frame: ReferenceFrame, scale: float, offset: np.ndarray, template: np.ndarray,
               q_app: np.ndarray, shape_basis: np.ndarray, shape_precision: np.ndarray, fc: int, prior_weight: float,
               border: float = 0.0, s0: np.ndarray | None = None) -> Level:
    """One search level: the pixels used, the template and basis there, the POIC update and warp composition.

    ``s0`` (n, 2) is the fitter's centred mean shape (aligned frame), whose image is ``pose(s0 + basis p)``.
    """
    n, k = shape_basis.shape[0] // 2, shape_basis.shape[1]
    pts = frame.points
    centre = pts.mean(axis=0)
    c0 = pts - centre
    norm = np.linalg.norm(c0)
    disp = np.zeros((4 + k, n, 2))
    disp[0] = c0 / norm * np.sqrt(n)  # scale (about the centroid), ~1 px per unit at the rim
    disp[1] = np.stack([-c0[:, 1], c0[:, 0]], 1) / norm * np.sqrt(n)  # rotation
    disp[2, :, 0] = 1.0
    disp[3, :, 1] = 1.0
    disp[4:] = (shape_basis.T * scale).reshape(k, n, 2)
    # pixels used: all, or those further than `border` reference pixels from the mesh outline
    if border > 0:
        from scipy.ndimage import distance_transform_edt  # only for a border (default none)

        inside = distance_transform_edt(frame.mask)[frame.pixel_rows, frame.pixel_cols]
        pix = np.nonzero(inside > border)[0]
    else:
        pix = np.arange(frame.n_pixels)
    rows = (pix[:, None] * fc + np.arange(fc)).reshape(-1)
    sample_map = frame.pixel_map[pix]
    gx, gy = _gradients(frame, template, fc)
    bgx = np.empty_like(q_app)
    bgy = np.empty_like(q_app)
    for j in range(q_app.shape[1]):
        bgx[:, j], bgy[:, j] = _gradients(frame, q_app[:, j], fc)
    # restrict to the rows, renormalise the template and re-orthonormalise the basis there
    t_sel = template[rows]
    mu, sig = t_sel.mean(), max(float(t_sel.std()), 1e-9)
    template = (t_sel - mu) / sig
    gx, gy = gx[rows] / sig, gy[rows] / sig
    a_cols = np.concatenate([np.ones((len(rows), 1)), template[:, None], q_app[rows, 2:]], axis=1)
    ga_x = np.concatenate([np.zeros((len(rows), 1)), gx[:, None], bgx[rows, 2:]], axis=1)
    ga_y = np.concatenate([np.zeros((len(rows), 1)), gy[:, None], bgy[rows, 2:]], axis=1)
    q_app, r_app = np.linalg.qr(a_cols)
    r_inv = np.linalg.pinv(r_app)
    bgx, bgy = ga_x @ r_inv, ga_y @ r_inv  # gradients of the orthonormal columns (linear in the originals)
    m = sample_map
    jx = np.asarray(m @ disp[:, :, 0].T)  # (P, 4+k)
    jy = np.asarray(m @ disp[:, :, 1].T)
    if fc > 1:
        jx, jy = np.repeat(jx, fc, axis=0), np.repeat(jy, fc, axis=0)
    sd = gx[:, None] * jx + gy[:, None] * jy
    sd_po = sd - q_app @ (q_app.T @ sd)
    hess = sd_po.T @ sd_po
    prior = np.zeros((4 + k, 4 + k))
    prior[4:, 4:] = prior_weight * shape_precision
    h_tot = hess + prior
    update = np.linalg.solve(h_tot, sd_po.T).astype(np.float32)
    prior_gain = np.linalg.solve(h_tot, prior[:, 4:])
    tris = frame.triangles
    a, b, c = pts[tris[:, 0]], pts[tris[:, 1]], pts[tris[:, 2]]
    edges = np.stack([b - a, c - a], axis=2)  # (T, 2, 2): columns are edges
    tri_inv = np.linalg.inv(edges)
    inc = np.zeros((n, len(tris)))
    for t, tri in enumerate(tris):
        inc[tri, t] = 1.0
    inc /= np.maximum(inc.sum(axis=1, keepdims=True), 1.0)
    # affine of triangle t: image edges E_t = [x_b - x_a, x_c - x_a] times tri_inv_t; its columns are
    # the images of the reference unit vectors u and v, linear in the image points
    n_t = len(tris)
    diff_b = np.zeros((n_t, n))
    diff_c = np.zeros((n_t, n))
    diff_b[np.arange(n_t), tris[:, 1]] += 1.0
    diff_b[np.arange(n_t), tris[:, 0]] -= 1.0
    diff_c[np.arange(n_t), tris[:, 2]] += 1.0
    diff_c[np.arange(n_t), tris[:, 0]] -= 1.0
    col_u = tri_inv[:, 0, 0, None] * diff_b + tri_inv[:, 1, 0, None] * diff_c  # (T, n)
    col_v = tri_inv[:, 0, 1, None] * diff_b + tri_inv[:, 1, 1, None] * diff_c
    local = np.concatenate([inc @ col_u, inc @ col_v], axis=0)
    basis32, template32 = q_app.astype(np.float32), template.astype(np.float32)
    f32 = lambda a: np.asfortranarray(a, dtype=np.float32)  # noqa: E731  (columns contiguous: see Level)
    return Level(frame=frame, sample_map=sample_map, scale=scale, offset=offset, template=template32,
                 basis=f32(basis32), update=update, prior_gain=prior_gain,
                 disp_flat=disp.reshape(4 + k, -1), local_affine=local,
                 index=index, jac_x=f32(jx), jac_y=f32(jy),
                 basis_gx=f32(bgx), basis_gy=f32(bgy), prior=prior,
                 coord_rows=_coord_rows(sample_map, shape_basis, s0),
                 proj=np.ascontiguousarray(np.concatenate([basis32.T, update], axis=0)),
                 update_template=update.astype(np.float64) @ template32.astype(np.float64),
                 refine_mq=_refine_mq(q_app, bgx, bgy, jx, jy),
                 jac_xy=np.concatenate([jx, jy], axis=0).astype(np.float32))


def _coord_rows(sample_map: Any, shape_basis: np.ndarray, s0: np.ndarray | None) -> np.ndarray:
    """(3 + 2k, P) float32 rows whose combination [a, -b, a p, -b p, tx] is the sample x (y: [b, a, b p, a p, ty]).

    Sample positions are ``sample_map @ pose(s0 + basis p)``; the barycentric rows sum to 1, so the
    similarity comes out of the product and the rest is precomputed (one mat-vec per coordinate).
    """
    n = shape_basis.shape[0] // 2
    s0 = np.zeros((n, 2)) if s0 is None else np.asarray(s0, dtype=np.float64)
    m0 = sample_map @ s0  # (P, 2)
    mx, my = sample_map @ shape_basis[0::2], sample_map @ shape_basis[1::2]  # (P, k) each
    rows = np.concatenate([m0.T, mx.T, my.T, np.ones((1, m0.shape[0]))], axis=0)
    return np.ascontiguousarray(rows, dtype=np.float32)


def _refine_mq(q_app: np.ndarray, bgx: np.ndarray, bgy: np.ndarray, jx: np.ndarray, jy: np.ndarray) -> np.ndarray:
    """(m, m * (4 + k)): row j is basis^T (bgx_j * jac_x + bgy_j * jac_y), flattened.

    The alternating step's steepest-descent images are linear in lambda, SD = sum_j lambda_j SD_j, so
    basis^T SD, its costliest product, is lambda @ this matrix (exact; Papandreou & Maragos 2008).
    """
    m, kk = q_app.shape[1], jx.shape[1]
    out = np.empty((m, m, kk))
    for j in range(m):
        out[j] = q_app.T @ (bgx[:, j, None] * jx + bgy[:, j, None] * jy)
    return out.reshape(m, m * kk)


class ColourProjector:
    """``AppearanceModel.project`` with the texture PCA and combined PCA folded into one float32 matrix.

    The photometric normalisation (t / 255 - offset) / gain is applied to the k products, not to the
    3P samples: c_tex = (t @ T - mean(t) T^T 1) / sd(t) - mean_c (the 1 / 255 cancels).
    """

    def __init__(self, model: AppearanceModel):
        self.channels, self.frame = model.channels, model.frame  # not the model: see ``fit.cache``
        tex = model.texture_pca
        q_x, q_g = model.q_shape, model.q_texture  # (ks, k), (kg, k)
        self.tex_to_c = (tex.components @ q_g).astype(np.float32)  # (D, k)
        self.ones_c = self.tex_to_c.astype(np.float64).sum(axis=0)
        self.mean_c = tex.mean.astype(np.float64) @ self.tex_to_c.astype(np.float64)
        self.shape_to_c = model.shape_weight * (model.shape_pca.components @ q_x)  # (2n, k)
        self.shape_mean = model.shape_pca.mean
        self.shape_offset_c = np.asarray(self.shape_mean, dtype=np.float64) @ self.shape_to_c
        mean = np.asarray(model.mean_shape, dtype=np.float64)
        self._dst_mu = mean.mean(axis=0)
        self._dst = mean - self._dst_mu

    def _aligned(self, points: np.ndarray) -> np.ndarray:
        """``fit_similarity(points, mean_shape).apply(points)``, in closed form (a, b of the scaled rotation)."""
        src = points - points.mean(axis=0)
        denom = float(np.vdot(src, src))
        if denom <= 1e-18:
            return np.asarray(points, dtype=np.float64) - points.mean(axis=0) + self._dst_mu
        d = self._dst
        a = float(np.vdot(src, d)) / denom
        b = float(np.dot(src[:, 0], d[:, 1]) - np.dot(src[:, 1], d[:, 0])) / denom
        out = np.empty_like(src)
        out[:, 0] = a * src[:, 0] - b * src[:, 1] + self._dst_mu[0]
        out[:, 1] = b * src[:, 0] + a * src[:, 1] + self._dst_mu[1]
        return out

    def project(self, image: np.ndarray, points: np.ndarray,
                coords: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """c of ``image`` with landmarks ``points``; ``coords``: the sample positions (map_x, map_y) if known."""
        img = image
        if self.channels == 1 and img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        elif self.channels == 3 and img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        points = np.asarray(points, dtype=np.float64)
        mx, my = self.frame.sample_coordinates(points) if coords is None else coords
        t = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(1, -1)
        t = t.astype(np.float32)
        mean, sd = cv2.meanStdDev(t)
        offset, gain = float(mean[0, 0]), float(sd[0, 0])
        gain = gain if gain > 255e-6 else 255.0
        c_tex = ((t[0] @ self.tex_to_c).astype(np.float64) - offset * self.ones_c) / gain - self.mean_c
        c_shape = self._aligned(points).reshape(-1) @ self.shape_to_c - self.shape_offset_c
        return c_tex + c_shape


__all__ = ["Level", "ColourProjector", "build_levels", "luminance_subspace", "make_level", "orthonormal"]
