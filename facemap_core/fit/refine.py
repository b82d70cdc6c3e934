"""Final refinement of a fit in the combined model's own parameters c (Cootes et al.'s AAM search).

The project-out fitter (``search.py``) finds pose and shape with the texture
variation projected out. Where an action shows mostly as texture (forehead
lines) and barely as shape (the forehead points), it can leave those points
where the mean shape has them, and c read at those landmarks then mixes
actions up. This stage minimises, over c with the fitted pose kept (refining the pose too was
worse on the synthetic takes; ``refine_pose`` turns it on),

    |g_image(x(c)) - g_model(c)|^2 + prior * sum_k (c_k / sd_k)^2

where x(c) is the fitted landmarks moved by the change of the model's shape
from the starting c0 (placed by the fitted pose), and g are normalised
shape-free textures: shape and texture now move together, as the combined
model couples them (§2). The texture is sampled at the fit's own points, not at the
model's reconstruction of them: with few shape modes that reconstruction misses small shape
changes (a nose wrinkle raises the nostrils by a few pixels), the texture sampled there is
misaligned, and c then trades one action for another (smile for nose wrinkle). On the
forehead and brows, whose points the fit barely sees, the model's shape for c leads. The Jacobian
of the residual with respect to c is estimated once per model by finite differences on the model's mean
appearance (the "fixed Jacobian" AAM), so an iteration costs one texture
sample and one small matrix product. Steps that raise the error are halved.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt

from ..model.appearance import AppearanceModel, normalise_texture
from ..model.regions import expand_mask
from ..model.shapes import Similarity, fit_similarity
from .cache import ModelCache

#: Gauss-Newton iterations, step size for the finite differences (in mode sd), prior weight.
DEFAULT_ITERATIONS = 6
DEFAULT_DELTA = 0.3
DEFAULT_PRIOR = 1.0
#: Prior covariance off the action directions, relative to the modes' own variances (None: isotropic prior).
DEFAULT_OFF_ACTION = 1.0


class CombinedRefiner:
    """The refinement of c for one model (see the module notes); it keeps the parts of the model it uses."""

    def __init__(self, model: AppearanceModel, delta: float = DEFAULT_DELTA, prior: float = DEFAULT_PRIOR,
                 refine_pose: bool = False, off_action: float | None = DEFAULT_OFF_ACTION,
                 noise_prior: bool = True):
        self.frame, self.channels, self.mean_shape = model.frame, model.channels, model.mean_shape
        self.noise_prior = noise_prior
        regions = model.scheme.regions
        upper = {i for r in ("forehead", "left_brow", "right_brow") for i in regions.get(r, [])}
        self.detail_weight = np.array([0.0 if i in upper else 1.0 for i in range(model.scheme.n_model_points)])
        frame = model.frame
        ch = model.channels
        sd = np.sqrt(model.combined_pca.variances)
        self.sd = sd
        mean_img = frame.to_image(model.mean_texture.reshape(frame.n_pixels, ch).astype(np.float32), fill=0.0)
        _, (iy, ix) = distance_transform_edt(~frame.mask, return_indices=True)
        self.mean_image = np.ascontiguousarray(mean_img[iy, ix])
        k = model.n_modes
        n_px = frame.n_pixels * ch

        def sampled(p: np.ndarray) -> np.ndarray:
            shape = _pose_delta(p[:4]).apply(model.shape_from_params(p[4:]))
            g, _, _ = normalise_texture(self._sample(self.mean_image, model.to_frame_points(shape)))
            return g

        # parameters: 4 pose increments (in the aligned frame, where the shape has unit norm) then c. The
        # residual is sampled(p) - texture_from_params(c); the model texture is linear in c, so its part of
        # the Jacobian is its basis, and only the sampled part is differenced
        shape_scale = 1.0 / np.sqrt(model.scheme.n_model_points)  # typical point radius
        steps = np.concatenate([[0.01, 0.01, 0.01 * shape_scale, 0.01 * shape_scale], delta * sd])
        jac = np.empty((n_px, 4 + k), dtype=np.float64)
        for j in range(4 + k):
            e = np.zeros(4 + k)
            e[j] = steps[j]
            jac[:, j] = (sampled(e) - sampled(-e)) / (2 * steps[j])
        jac[:, 4:] -= model.texture_pca.components @ model.q_texture
        # Gaussian prior on c: by default isotropic in the modes' sd; with action directions in the model,
        # cheap along the action directions and ``off_action`` times as costly elsewhere, so texture
        # evidence of an action (forehead lines) moves c along that action rather than along another.
        cov = np.diag(sd**2)
        table = model.actions
        if table is not None and table.directions and table.metric is not None and off_action is not None:
            d = np.array([table.directions[a] * table.metric.direction_max[a] for a in table.directions])
            if table.metric.whitener is not None and self.noise_prior:
                w = table.metric.whitener
                off = np.linalg.inv(w.T @ w)  # the neutral frames' scatter of c
            else:
                off = np.diag(sd**2)
            cov = off_action * off + d.T @ d
        precision = np.linalg.inv(cov)
        self.precision = prior * precision
        reg = np.zeros((4 + k, 4 + k))
        reg[4:, 4:] = self.precision
        free = np.arange(4 + k) >= (0 if refine_pose else 4)
        h_inv = np.zeros((4 + k, 4 + k))
        jf = jac[:, free]
        h_inv[np.ix_(free, free)] = np.linalg.inv(jf.T @ jf + reg[np.ix_(free, free)] + 1e-9 * np.eye(int(free.sum())))
        self.update = (h_inv @ jac.T).astype(np.float32)  # (4 + k, D); pose rows are 0 unless refine_pose
        self.prior_gain = h_inv[:, 4:] @ self.precision  # (4 + k, k)
        self.prior = prior
        # texture synthesis and shape synthesis folded into matrices
        self.tex_mean = model.texture_pca.mean.astype(np.float32)
        self.tex_basis = (model.texture_pca.components @ model.q_texture).astype(np.float32)  # (D, k)
        self.shape_mean = model.shape_pca.mean.reshape(-1, 2)
        self.shape_basis = (model.shape_pca.components @ model.q_shape / model.shape_weight)  # (2n, k)
        # per region, the residual's mean square inside its mask (the fit quality, ``model.fit_quality``)
        self.region_names = tuple(model.region_masks)
        masks = np.array([expand_mask(model.region_masks[r], ch) for r in self.region_names], dtype=np.float32)
        self.region_weights = masks / np.maximum(masks.sum(axis=1, keepdims=True), 1e-9) if len(masks) else \
            np.zeros((0, n_px), dtype=np.float32)

    def _sample(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        mx, my = self.frame.sample_coordinates(points)
        out = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(-1).astype(np.float32)

    def _texture(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        img = image
        if self.channels == 1 and img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        g, _, _ = normalise_texture(self._sample(img, points) * (1.0 / 255.0))
        return g

    def refine(self, image: np.ndarray, image_points: np.ndarray, c0: np.ndarray,
               iterations: int = DEFAULT_ITERATIONS) -> tuple[np.ndarray, np.ndarray, float]:
        """Refine c from ``c0`` for an image whose (extended) landmarks are ``image_points``.

        Returns (c, the model's landmarks for c in the image, the final mean squared residual).
        """
        c, pts, err, _ = self.refine_regions(image, image_points, c0, iterations)
        return c, pts, err

    def refine_regions(self, image: np.ndarray, image_points: np.ndarray, c0: np.ndarray,
                       iterations: int = DEFAULT_ITERATIONS) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """``refine``, and the final residual's mean square inside each region's mask (``region_names``' order)."""
        base_pose = fit_similarity(self.mean_shape, image_points)  # model frame -> image
        p = np.concatenate([np.zeros(4), np.asarray(c0, dtype=np.float64)])

        def model_points(pv: np.ndarray) -> np.ndarray:
            shape = self.shape_mean + (self.shape_basis @ pv[4:]).reshape(-1, 2)
            return base_pose.apply(_pose_delta(pv[:4]).apply(shape))

        # what the model's shape for c0 misses of the fit: kept where the fit sees the points (not on the
        # forehead and brows, whose points the fit barely sees: there the model's shape for c leads)
        detail = self.detail_weight[:, None] * (np.asarray(image_points, dtype=np.float64) - model_points(p))

        def evaluate(pv: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
            cv = pv[4:]
            pts = model_points(pv) + detail
            r = self._texture(image, pts) - (self.tex_mean + self.tex_basis @ cv.astype(np.float32))
            err = float(r @ r) / len(r) + float(cv @ self.precision @ cv) / len(r)
            return err, r, pts

        err, r, pts = evaluate(p)
        for _ in range(iterations):
            step = -(self.update @ r) - self.prior_gain @ p[4:]
            accepted = False
            for scale in (1.0, 0.5, 0.25):
                p_try = p + scale * step
                e_try, r_try, pts_try = evaluate(p_try)
                if e_try < err:
                    p, err, r, pts = p_try, e_try, r_try, pts_try
                    accepted = True
                    break
            if not accepted:
                break
        return p[4:], pts, err, self.region_weights @ (r * r)


def _pose_delta(q: np.ndarray) -> Similarity:
    """The similarity x -> (1 + a) x - b y + tx, b x + (1 + a) y + ty for q = (a, b, tx, ty)."""
    return Similarity.from_vector(np.asarray(q, dtype=np.float64))


_REFINERS: ModelCache[CombinedRefiner] = ModelCache(CombinedRefiner)


def get_refiner(model: AppearanceModel) -> CombinedRefiner:
    """The model's refiner, built on first use and kept while the model lives (``fit.cache``)."""
    return _REFINERS.get(model)
