"""AAM search: fitting a person's appearance model to an image with no landmarks (§3.2).

Algorithm: project-out inverse compositional (POIC) fitting (Matthews & Baker,
"Active Appearance Models Revisited", IJCV 2004) on a luminance version of the
model, coarse to fine over two resolutions, with a Gaussian prior on the shape
parameters.

Why this one. The model is person-specific, so the texture varies little
around its mean and POIC's approximation (texture variation is projected out
of the error instead of being solved for) costs little accuracy; in return
every per-model quantity (template gradients, steepest-descent images, the
Hessian and its inverse) is precomputed, and one iteration is a warp of ~4k
pixels plus one (n_params x P) matrix-vector product. Simultaneous or
alternating (Wiberg) fitters recompute the Hessian each iteration and are
5-20x slower per iteration for the same model.

Parameters of the search
    pose   q: a similarity (scale, rotation, translation), composed exactly;
    shape  p: coefficients of the model's shape modes, made orthogonal to the
              similarity directions of the mean shape (so pose and shape
              do not trade off); a Gaussian prior with the modes' training
              variances keeps p plausible;
    appearance: the luminance texture modes are projected out of the error
              during the search (POIC); after it, the full colour
              appearance parameters c of the model are found by projecting
              the image with the fitted landmarks (``AppearanceModel.project``,
              computed here by the equivalent ``Fitter.project``).

Fitting representation (derived from the model, cached on it by
``get_fitter``): the colour texture model is turned into luminance
(BGR -> Y as OpenCV's cvtColor) and photometrically normalised; a PCA of the
luminance modes keeps the leading ``appearance_variance`` (95 %) of their
variance, and those modes, the template and a constant are projected out.
(``colour=True`` fits the colour texture instead: ~2x the cost, no gain seen.)
Level 0 is the model's own reference frame and samples the full-resolution
frame, exactly as the model's training textures were sampled; level 1 is the
same mesh at half the size, its template and modes resampled from level 0
after a Gaussian blur, and samples the image pyramid's level 1.

Search per frame: level 1 then level 0, each until no vertex moves more than
``tolerance`` reference pixels or ``iterations`` steps; a step that raises the
error is undone and retried at half the length (so a fit never ends worse than
it started). Then ``refine`` (1) alternating inverse-compositional step
(Papandreou & Maragos 2008; Tzimiropoulos & Pantic 2013): the template is the
current appearance A0 + A lambda instead of the mean, which POIC cannot see.

Composition of the warp update uses the per-vertex local affine map of the
current piecewise-affine warp (Matthews & Baker §4.1.2), then re-projects the
target vertices onto pose and shape in closed form (the shape basis is
orthogonal to the mean shape's similarity directions).

Score: ``FitResult.residual`` is the mean squared part of the normalised
luminance sample that the texture subspace does not explain at level 0 (0 is
perfect, ~1 is no face); a texture-less patch scores 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt

from ..model.appearance import AppearanceModel
from ..model.shapes import Similarity, fit_similarity
from ..model.warp import ReferenceFrame

#: BGR -> luminance weights (OpenCV's COLOR_BGR2GRAY).
LUMA_BGR = np.array([0.114, 0.587, 0.299])

#: Fraction of the luminance texture variance whose modes are projected out.
DEFAULT_APPEARANCE_VARIANCE = 0.95
#: Weight of the shape prior: assumed per-pixel variance of the normalised residual.
DEFAULT_PRIOR_WEIGHT = 0.05
#: Iterations per level (level 0 = the model's reference frame, 1 = half, 2 = quarter size).
DEFAULT_ITERATIONS = (10, 12)
#: Reference pixels (level 0) next to the mesh outline left out of the search (0: none).
DEFAULT_BORDER = 0.0
#: A sampled texture with a standard deviation below this (grey levels) is no face.
MIN_CONTRAST = 2.0
#: Alternating (appearance-adapted template) refinement steps after the POIC search at level 0.
DEFAULT_REFINE = 1
#: Levels run when tracking from the previous frame, and when starting from a detection.
TRACK_LEVELS = (1, 0)
DETECT_LEVELS = (1, 0)
#: Stop a level when no vertex moves more than this (reference pixels of that level).
DEFAULT_TOLERANCE = 0.02


@dataclass
class FitResult:
    """One image's fit."""

    points: np.ndarray  # (n_model_points, 2) image pixels
    pose: Similarity  # aligned frame -> image
    p: np.ndarray  # shape parameters in the fitter's orthogonalised basis
    residual: float  # mean squared out-of-subspace residual of the normalised luminance (0 = perfect)
    iterations: int

    @property
    def quality(self) -> float:
        """1 - residual, clipped to [0, 1]: the share of texture variance the model explains."""
        return float(np.clip(1.0 - self.residual, 0.0, 1.0))


@dataclass
class _Level:
    frame: ReferenceFrame
    sample_map: object  # sparse (P_used, n): positions of the reference pixels the search uses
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
    basis_gy: np.ndarray
    prior: np.ndarray  # (4 + k, 4 + k) prior block of the normal equations


def _fill_outside(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Copy each outside-mask pixel from its nearest inside pixel (for gradients at the border)."""
    _, (iy, ix) = distance_transform_edt(~mask, return_indices=True)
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


def _orthonormal(columns: np.ndarray, tol: float = 1e-6) -> np.ndarray:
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


class Fitter:
    """Precomputed POIC fitter for one model. Build once per model (``get_fitter``)."""

    def __init__(self, model: AppearanceModel, appearance_variance: float = DEFAULT_APPEARANCE_VARIANCE,
                 prior_weight: float = DEFAULT_PRIOR_WEIGHT, iterations: tuple[int, ...] = DEFAULT_ITERATIONS,
                 tolerance: float = DEFAULT_TOLERANCE, n_levels: int = 2,
                 track_levels: tuple[int, ...] = TRACK_LEVELS, detect_levels: tuple[int, ...] = DETECT_LEVELS,
                 refine: int = DEFAULT_REFINE, colour: bool = False, border: float = DEFAULT_BORDER):
        self.model = model
        self.iterations = tuple(iterations)
        self.refine = int(refine)
        self.track_levels = tuple(v for v in track_levels if v < n_levels)
        self.detect_levels = tuple(v for v in detect_levels if v < n_levels)
        self.tolerance = float(tolerance)
        self.n_points = model.scheme.n_model_points
        n = self.n_points
        s0 = np.asarray(model.mean_shape, dtype=np.float64)  # aligned frame, centred, unit norm
        s0 = s0 - s0.mean(axis=0)
        self.s0 = s0
        # --- shape basis orthogonal to the mean's similarity directions -----------------
        sim_dirs = np.stack([s0.reshape(-1), np.stack([-s0[:, 1], s0[:, 0]], 1).reshape(-1),
                             np.tile([1.0, 0.0], n), np.tile([0.0, 1.0], n)], axis=1)
        sim_q = _orthonormal(sim_dirs)
        comps = model.shape_pca.components
        comps = comps - sim_q @ (sim_q.T @ comps)
        basis = _orthonormal(comps, tol=1e-4)
        self.shape_basis = basis  # (2n, k)
        cov = (basis.T @ model.shape_pca.components) * model.shape_pca.variances @ (model.shape_pca.components.T @ basis)
        cov = 0.5 * (cov + cov.T) + 1e-12 * np.eye(basis.shape[1])
        self.shape_precision = np.linalg.inv(cov)
        self.shape_sd = np.sqrt(np.diag(cov))
        offset = model.shape_pca.mean - s0.reshape(-1)
        self.p_mean = basis.T @ offset
        self.p_limit = 3.5 * self.shape_sd
        self._s0_inv_norm2 = 1.0 / float(np.sum(s0 * s0))
        self._s0_flat = s0.reshape(-1).copy()
        self._s0_rot_flat = np.stack([-s0[:, 1], s0[:, 0]], 1).reshape(-1)
        # aligned = R(-theta) yc / s: x' = (a x + b y) / s^2, y' = (-b x + a y) / s^2
        bx, by = basis[0::2], basis[1::2]  # (n, k) x and y rows of the shape basis
        self._basis_t = basis.T.copy()  # coefficient of a: sum_i bx_i x_i + by_i y_i
        rot = np.empty_like(basis)  # coefficient of b: sum_i bx_i y_i - by_i x_i
        rot[0::2], rot[1::2] = -by, bx
        self._basis_rot_t = rot.T.copy()
        self._basis_s0 = basis.T @ s0.reshape(-1)
        k = basis.shape[1]
        self.n_shape = k
        # --- luminance texture model at level 0 ---------------------------------------
        ch = model.channels
        self.fit_channels = fc = model.channels if colour else 1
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
        self.n_appearance = m
        modes0 = u[:, :m]
        frame0 = model.frame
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
        self.levels: list[_Level] = []
        stack0 = np.concatenate([mean_l[:, None], modes0], axis=1)
        for lev, f in enumerate(frames):
            if lev == 0:
                stack = stack0
            else:
                cols = stack0.shape[1]
                stack = _resample(frame0, f, 2.0**lev, stack0.reshape(frame0.n_pixels, fc * cols))
                stack = stack.reshape(f.n_pixels * fc, cols)
            template = _normalise(stack[:, 0])
            app = np.concatenate([np.ones((f.n_pixels * fc, 1)), template[:, None], stack[:, 1:]], axis=1)
            q_app = _orthonormal(app)
            self.levels.append(self._make_level(lev, f, scales[lev], np.asarray(offsets[lev]), template, q_app,
                                                prior_weight, border / 2.0**lev))
        self.colour = _ColourProjector(model)

    # ------------------------------------------------------------------ setup
    def _make_level(self, index: int, frame: ReferenceFrame, scale: float, offset: np.ndarray, template: np.ndarray,
                    q_app: np.ndarray, prior_weight: float, border: float = 0.0) -> _Level:
        n, k = self.n_points, self.n_shape
        pts = frame.points
        centre = pts.mean(axis=0)
        c0 = pts - centre
        norm = np.linalg.norm(c0)
        disp = np.zeros((4 + k, n, 2))
        disp[0] = c0 / norm * np.sqrt(n)  # scale (about the centroid), ~1 px per unit at the rim
        disp[1] = np.stack([-c0[:, 1], c0[:, 0]], 1) / norm * np.sqrt(n)  # rotation
        disp[2, :, 0] = 1.0
        disp[3, :, 1] = 1.0
        disp[4:] = (self.shape_basis.T * scale).reshape(k, n, 2)
        fc = self.fit_channels
        # pixels used: all, or those further than `border` reference pixels from the mesh outline
        inside = distance_transform_edt(frame.mask)[frame.pixel_rows, frame.pixel_cols]
        pix = np.nonzero(inside > border)[0] if border > 0 else np.arange(frame.n_pixels)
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
        prior[4:, 4:] = prior_weight * self.shape_precision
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
        return _Level(frame=frame, sample_map=sample_map, scale=scale, offset=offset, template=template.astype(np.float32),
                      basis=q_app.astype(np.float32), update=update, prior_gain=prior_gain,
                      disp_flat=disp.reshape(4 + k, -1), local_affine=local,
                      index=index, jac_x=jx.astype(np.float32), jac_y=jy.astype(np.float32),
                      basis_gx=bgx.astype(np.float32), basis_gy=bgy.astype(np.float32), prior=prior)

    # ------------------------------------------------------------------ helpers
    # Pose is kept internally as q = (a, b, tx, ty): image = [[a, -b], [b, a]] @ x + t.
    def _points(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        x = self.s0 + (self.shape_basis @ p).reshape(-1, 2)
        a, b = q[0], q[1]
        out = np.empty_like(x)
        out[:, 0] = a * x[:, 0] - b * x[:, 1] + q[2]
        out[:, 1] = b * x[:, 0] + a * x[:, 1] + q[3]
        return out

    def _project(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, p) of image points ``y`` (n, 2): closed form, exact for shapes in the model.

        The shape basis is orthogonal to the mean's similarity directions, so the
        least-squares similarity from the mean alone is the pose, and p follows.
        """
        mu = y.sum(axis=0) * (1.0 / len(y))
        yc = y - mu
        # s0 is centred, so sum(s0 * y) = sum(s0 * yc); s0_rot = (-s0_y, s0_x)
        a = float(np.dot(self._s0_flat, yc.reshape(-1))) * self._s0_inv_norm2
        b = float(np.dot(self._s0_rot_flat, yc.reshape(-1))) * self._s0_inv_norm2
        q = np.array([a, b, mu[0], mu[1]])
        # aligned = R^-1 yc / scale; p = S^T (aligned - s0) = (a S^T yc + b S_rot^T yc) / (a^2 + b^2) - S^T s0
        yf = yc.reshape(-1)
        inv = 1.0 / max(a * a + b * b, 1e-300)
        p = (a * (self._basis_t @ yf) + b * (self._basis_rot_t @ yf)) * inv - self._basis_s0
        np.clip(p, -self.p_limit, self.p_limit, out=p)
        return q, p

    @staticmethod
    def _similarity(q: np.ndarray) -> Similarity:
        return Similarity(float(np.hypot(q[0], q[1])), float(np.arctan2(q[1], q[0])), np.array(q[2:4], dtype=float))

    @staticmethod
    def _q(pose: Similarity) -> np.ndarray:
        m = pose.matrix
        return np.array([m[0, 0], m[1, 0], pose.translation[0], pose.translation[1]])

    def shape_points(self, pose: Similarity, p: np.ndarray) -> np.ndarray:
        """Image points of pose and shape parameters."""
        return self._points(self._q(pose), np.asarray(p, dtype=np.float64))

    def project_points(self, image_points: np.ndarray) -> tuple[Similarity, np.ndarray]:
        """Pose and shape parameters whose shape best matches ``image_points`` (n, 2)."""
        q, p = self._project(np.asarray(image_points, dtype=np.float64))
        return self._similarity(q), p

    def pose_from_eyes(self, eyes: np.ndarray) -> Similarity:
        """Pose that puts the mean shape's inter-ocular points on ``eyes`` (2, 2)."""
        i, j = self.model.scheme.inter_ocular
        return fit_similarity(self.s0[[i, j]], np.asarray(eyes, dtype=np.float64))

    def prepare(self, image: np.ndarray, levels: int | None = None) -> list[np.ndarray]:
        """The image pyramid the search samples (grey, or colour for a colour fitter)."""
        if self.fit_channels == 1:
            img = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        else:
            img = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        return self.pyramid(img, len(self.levels) + 1 if levels is None else levels)

    @staticmethod
    def pyramid(gray: np.ndarray, levels: int) -> list[np.ndarray]:
        """Float32 Gaussian pyramid of a grey image (level L has pixel coordinates u / 2**L)."""
        pyr = [gray if gray.dtype == np.float32 else gray.astype(np.float32)]
        for _ in range(levels):
            if min(pyr[-1].shape[:2]) < 16:
                break
            pyr.append(cv2.pyrDown(pyr[-1]))
        return pyr

    def _pyramid_level(self, scale: float, level: _Level, n_available: int) -> int:
        """Image pyramid level sampled at fitting level ``level``.

        The model's textures were sampled from full-resolution frames, so level 0 samples the
        full-resolution image and level l (whose template was blurred and halved l times) the
        image pyramid's level l: the search sees the image exactly as the model was built from it.
        """
        return int(min(level.index, n_available - 1))

    # ------------------------------------------------------------------ search
    def fit(self, image: np.ndarray | None, pose: Similarity, p: np.ndarray | None = None,
            pyramid: list[np.ndarray] | None = None, levels: tuple[int, ...] | None = None) -> FitResult:
        """Fit from an initial pose (and shape); ``image`` BGR or grey (or give its ``pyramid``)."""
        if pyramid is None:
            pyramid = self.prepare(image)
        p = np.zeros(self.n_shape) if p is None else np.clip(np.asarray(p, dtype=np.float64), -self.p_limit,
                                                                self.p_limit)
        q = self._q(pose)
        points = self._points(q, p)
        order = levels if levels is not None else self.track_levels
        total = 0
        err = np.inf
        for lev in order:
            level = self.levels[lev]
            n_iter = self.iterations[min(lev, len(self.iterations) - 1)]
            best: tuple | None = None  # (err, q, p, points, r)
            step, it, converged = 1.0, 0, False
            while True:
                r, err = self._evaluate(pyramid, q, points, level)
                if best is None or err <= best[0]:
                    best = (err, q, p, points, r)
                    step = min(1.0, 2.0 * step)
                else:  # the error went up: back to the best state, with half the step
                    step *= 0.5
                    _, q, p, points, r = best
                    if step < 0.2:
                        break
                if converged or it >= n_iter:
                    break
                it += 1
                delta = level.update @ r + level.prior_gain @ (p - self.p_mean)
                disp = -(step * delta @ level.disp_flat).reshape(-1, 2)  # (n, 2) level pixels
                q, p = self._project(self._compose(points, disp, level))
                points = self._points(q, p)
                converged = bool(np.abs(disp).max() < self.tolerance)
            total += it
            err, q, p, points, _ = best
        if self.refine and order and order[-1] == 0:
            err, q, p, points, n = self._refine(pyramid, err, q, p, points, self.levels[0])
            total += n
        if not order or order[-1] != 0:
            _, err = self._evaluate(pyramid, q, points, self.levels[0])
        return FitResult(points, self._similarity(q), p, err, total)

    def _refine(self, pyramid: list[np.ndarray], err: float, q: np.ndarray, p: np.ndarray, points: np.ndarray,
                level: _Level) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, int]:
        """Alternating inverse-compositional steps: the template is the current appearance, not the mean.

        The appearance is solved for (lambda = Q^T t), the steepest-descent images use the gradient of
        that appearance, and the Hessian is formed with the appearance subspace projected out
        (H = SD^T SD - (Q^T SD)^T (Q^T SD)), so the texture that POIC cannot see (e.g. a raised brow
        that the mean template lacks) now guides the shape. ~0.5 ms per step at level 0.
        """
        best = (err, q, p, points)
        n = 0
        for _ in range(self.refine):
            pl = self._pyramid_level(float(np.hypot(q[0], q[1])), level, len(pyramid))
            r, contrast = self._residual(pyramid[pl], points * (0.5**pl), level)
            if contrast < MIN_CONTRAST:
                break
            t = r + level.template
            lam = level.basis.T @ t
            e = t - level.basis @ lam
            e_now = float(np.dot(e, e)) / len(e)
            if e_now > best[0] and n > 0:
                break
            if e_now <= best[0]:
                best = (e_now, q, p, points)
            gx = level.basis_gx @ lam
            gy = level.basis_gy @ lam
            sd = gx[:, None] * level.jac_x + gy[:, None] * level.jac_y
            mq = level.basis.T @ sd
            hess = (sd.T @ sd - mq.T @ mq).astype(np.float64) + level.prior
            rhs = (sd.T @ e).astype(np.float64)
            rhs[4:] += level.prior[4:, 4:] @ (p - self.p_mean)
            hess[np.diag_indices_from(hess)] += 1e-6 * max(float(np.trace(hess)) / len(hess), 1e-9)
            try:
                delta = np.linalg.solve(hess, rhs)
            except np.linalg.LinAlgError:  # a texture-less image: nothing to align
                break
            if not np.isfinite(delta).all():
                break
            disp = -(delta @ level.disp_flat).reshape(-1, 2)
            q, p = self._project(self._compose(points, disp, level))
            points = self._points(q, p)
            n += 1
            if np.abs(disp).max() < self.tolerance:
                break
        if n:
            _, e_last = self._evaluate(pyramid, q, points, level)
            if e_last <= best[0]:
                best = (e_last, q, p, points)
        return (*best, n)

    def _evaluate(self, pyramid: list[np.ndarray], q: np.ndarray, points: np.ndarray,
                  level: _Level) -> tuple[np.ndarray, float]:
        """Residual against the template and its mean squared out-of-subspace part."""
        pl = self._pyramid_level(float(np.hypot(q[0], q[1])), level, len(pyramid))
        r, contrast = self._residual(pyramid[pl], points * (0.5**pl), level)
        if contrast < MIN_CONTRAST:  # a flat patch: normalisation would make it look like a perfect fit
            return r, 1.0
        r_po = r - level.basis @ (level.basis.T @ r)
        return r, float(np.dot(r_po, r_po)) / len(r_po)

    @staticmethod
    def _residual(image: np.ndarray, points: np.ndarray, level: _Level) -> tuple[np.ndarray, float]:
        """Normalised sample minus the template, and the sample's standard deviation (grey levels)."""
        coords = level.sample_map @ points
        mx = coords[:, 0].astype(np.float32).reshape(1, -1)
        my = coords[:, 1].astype(np.float32).reshape(1, -1)
        t = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1)
        n = t.shape[0]
        mean = float(t.sum()) / n
        t = t - mean
        sd = np.sqrt(float(np.dot(t, t)) / n)
        t *= 1.0 / max(sd, 1e-6)
        t -= level.template
        return t, sd

    @staticmethod
    def _compose(points: np.ndarray, disp: np.ndarray, level: _Level) -> np.ndarray:
        """Move each image vertex by the current warp's local affine map applied to ``disp``.

        The local map at a vertex (the mean of its triangles' affine maps) is linear in the
        image points, so it is one product with a precomputed (2n, n) matrix.
        """
        n = len(points)
        loc = level.local_affine @ points  # rows 0..n-1: (d x/d u, d y/d u); n..2n-1: (d x/d v, d y/d v)
        out = points + loc[:n] * disp[:, 0:1] + loc[n:] * disp[:, 1:2]
        return out

    # ------------------------------------------------------------------ c
    def project(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        """The model's appearance parameters c for an image with landmarks (= ``model.project``, faster)."""
        return self.colour.project(image, points)


class _ColourProjector:
    """``AppearanceModel.project`` with the texture PCA and combined PCA folded into one float32 matrix."""

    def __init__(self, model: AppearanceModel):
        self.model = model
        tex = model.texture_pca
        q_x, q_g = model.q_shape, model.q_texture  # (ks, k), (kg, k)
        self.tex_to_c = (tex.components @ q_g).astype(np.float32)  # (D, k)
        self.ones_c = self.tex_to_c.astype(np.float64).sum(axis=0)
        self.mean_c = tex.mean.astype(np.float64) @ self.tex_to_c.astype(np.float64)
        self.shape_to_c = model.shape_weight * (model.shape_pca.components @ q_x)  # (2n, k)
        self.shape_mean = model.shape_pca.mean

    def project(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        m = self.model
        img = image
        if m.channels == 1 and img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        elif m.channels == 3 and img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        mx, my = m.frame.sample_coordinates(points)
        t = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1)
        t = t.astype(np.float32) * (1.0 / 255.0)
        offset = float(t.mean())
        gain = float(t.std())
        gain = gain if gain > 1e-6 else 1.0
        c_tex = (t @ self.tex_to_c - offset * self.ones_c) / gain - self.mean_c
        sim = fit_similarity(points, m.mean_shape)
        aligned = sim.apply(points).reshape(-1)
        c_shape = (aligned - self.shape_mean) @ self.shape_to_c
        return c_tex + c_shape


def get_fitter(model: AppearanceModel, **options) -> Fitter:
    """The model's fitter, built on first use and cached on the model object."""
    key = tuple(sorted(options.items()))
    cache = model.__dict__.setdefault("_fitters", {})
    if key not in cache:
        cache[key] = Fitter(model, **options)
    return cache[key]


__all__ = ["Fitter", "FitResult", "get_fitter", "DEFAULT_APPEARANCE_VARIANCE", "DEFAULT_ITERATIONS"]
