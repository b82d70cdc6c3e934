"""AAM search: fitting a person's appearance model to an image with no landmarks (§3.2).

Project-out inverse compositional fitting (Matthews & Baker, "Active Appearance Models
Revisited", IJCV 2004) on a luminance version of the model, coarse to fine over two
levels, with a Gaussian shape prior and one alternating refinement step; per-model
matrices come from ``precompute.py``. Design notes: docs/notes/fitting.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import cv2
import numpy as np

from ..model.appearance import AppearanceModel
from ..model.shapes import Similarity, fit_similarity
from .cache import ModelCache
from .precompute import ColourProjector, Level, build_levels, luminance_subspace, orthonormal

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
#: Stop a level when no vertex moves more than this (reference pixels of that level), for levels 0 and 1.
DEFAULT_TOLERANCE = (0.2, 0.4)


def pose_params(pose: Similarity) -> np.ndarray:
    """The search's linear pose parameters q = (a, b, tx, ty) of ``pose``: image = [[a, -b], [b, a]] @ x + t.

    The search composes its updates in q, and the tracker extrapolates the motion between frames in it.
    """
    m = pose.matrix
    return np.array([m[0, 0], m[1, 0], pose.translation[0], pose.translation[1]])


def pose_from_params(q: np.ndarray) -> Similarity:
    """The similarity of pose parameters q = (a, b, tx, ty) (the inverse of ``pose_params``)."""
    return Similarity(float(np.hypot(q[0], q[1])), float(np.arctan2(q[1], q[0])), np.array(q[2:4], dtype=float))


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


class Score(NamedTuple):
    """One sample's photometric normalisation and projections (``Fitter._score``)."""

    centred: np.ndarray  # (P,) float32: the sample minus its mean
    sd: float  # its standard deviation (grey levels)
    coef: np.ndarray  # (m,) basis^T centred
    step: np.ndarray  # (4 + k,) POIC update @ the normalised residual
    err: float  # mean squared out-of-subspace part of the normalised residual (1: a flat patch)


class Fitter:
    """Precomputed POIC fitter for one model. Build once per model (``get_fitter``).

    It keeps the parts of the model it uses, not the model (``get_fitter``'s cache relies on it).
    """

    def __init__(self, model: AppearanceModel, appearance_variance: float = DEFAULT_APPEARANCE_VARIANCE,
                 prior_weight: float = DEFAULT_PRIOR_WEIGHT, iterations: tuple[int, ...] = DEFAULT_ITERATIONS,
                 tolerance: float | tuple[float, ...] = DEFAULT_TOLERANCE, n_levels: int = 2,
                 track_levels: tuple[int, ...] = TRACK_LEVELS, detect_levels: tuple[int, ...] = DETECT_LEVELS,
                 refine: int = DEFAULT_REFINE, colour: bool = False, border: float = DEFAULT_BORDER):
        self.scheme = model.scheme
        self.iterations = tuple(iterations)
        self.refine = int(refine)
        self.track_levels = tuple(v for v in track_levels if v < n_levels)
        self.detect_levels = tuple(v for v in detect_levels if v < n_levels)
        tol = (tolerance,) if isinstance(tolerance, int | float | np.floating) else tuple(tolerance)
        self.tolerances = tuple(float(tol[min(i, len(tol) - 1)]) for i in range(n_levels))
        self.tolerance = self.tolerances[0]
        self.n_points = model.scheme.n_model_points
        n = self.n_points
        s0 = np.asarray(model.mean_shape, dtype=np.float64)  # aligned frame, centred, unit norm
        s0 = s0 - s0.mean(axis=0)
        self.s0 = s0
        # --- shape basis orthogonal to the mean's similarity directions -----------------
        sim_dirs = np.stack([s0.reshape(-1), np.stack([-s0[:, 1], s0[:, 0]], 1).reshape(-1),
                             np.tile([1.0, 0.0], n), np.tile([0.0, 1.0], n)], axis=1)
        sim_q = orthonormal(sim_dirs)
        comps = model.shape_pca.components
        comps = comps - sim_q @ (sim_q.T @ comps)
        basis = orthonormal(comps, tol=1e-4)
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
        # --- luminance texture model at level 0, and the search levels -------------------
        self.fit_channels = fc = model.channels if colour else 1
        stack0, self.n_appearance = luminance_subspace(model, fc, appearance_variance)
        self.levels: list[Level] = build_levels(model.frame, stack0, fc, basis, self.shape_precision, n_levels,
                                                prior_weight, border, s0)
        self.colour = ColourProjector(model)
        # level 0 samples every reference-frame pixel (no border): the read-out of c can take its positions
        self._level0_is_frame = self.levels[0].sample_map.shape[0] == model.frame.n_pixels

    # ------------------------------------------------------------------ helpers
    # Pose is kept internally as q = (a, b, tx, ty) (``pose_params``): image = [[a, -b], [b, a]] @ x + t.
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

    def shape_points(self, pose: Similarity, p: np.ndarray) -> np.ndarray:
        """Image points of pose and shape parameters."""
        return self._points(pose_params(pose), np.asarray(p, dtype=np.float64))

    def project_points(self, image_points: np.ndarray) -> tuple[Similarity, np.ndarray]:
        """Pose and shape parameters whose shape best matches ``image_points`` (n, 2)."""
        q, p = self._project(np.asarray(image_points, dtype=np.float64))
        return pose_from_params(q), p

    def pose_from_eyes(self, eyes: np.ndarray) -> Similarity:
        """Pose that puts the mean shape's inter-ocular points on ``eyes`` (2, 2)."""
        i, j = self.scheme.inter_ocular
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

    @staticmethod
    def _pyramid_level(level: Level, n_available: int) -> int:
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
            if image is None:
                raise ValueError("fit needs an image or its pyramid")
            pyramid = self.prepare(image)
        p = np.zeros(self.n_shape) if p is None else np.clip(np.asarray(p, dtype=np.float64), -self.p_limit,
                                                                self.p_limit)
        q = pose_params(pose)
        points = self._points(q, p)
        order = levels if levels is not None else self.track_levels
        total = 0
        err = np.inf
        score: Score | None = None
        for lev in order:
            level = self.levels[lev]
            n_iter = self.iterations[min(lev, len(self.iterations) - 1)]
            tol = self.tolerances[lev]
            best: tuple | None = None  # (err, q, p, points, score)
            step, it, converged = 1.0, 0, False
            while True:
                score = self._score(self._sample(pyramid, q, p, level), level)
                if best is None or score.err <= best[0]:
                    best = (score.err, q, p, points, score)
                    step = min(1.0, 2.0 * step)
                else:  # the error went up: back to the best state, with half the step
                    step *= 0.5
                    _, q, p, points, score = best
                    if step < 0.2:
                        break
                if converged or it >= n_iter:
                    break
                it += 1
                delta = score.step + level.prior_gain @ (p - self.p_mean)
                disp = (-step * delta) @ level.disp_flat  # (2n,) level pixels
                q, p = self._project(self._compose(points, disp.reshape(-1, 2), level))
                points = self._points(q, p)
                converged = bool(np.abs(disp).max() < tol)
            total += it
            err, q, p, points, score = best
        if self.refine and order and order[-1] == 0 and score is not None:
            err, q, p, points, n = self._refine(pyramid, score, q, p, points, self.levels[0])
            total += n
        if not order or order[-1] != 0:
            err = self._score(self._sample(pyramid, q, p, self.levels[0]), self.levels[0]).err
        return FitResult(points, pose_from_params(q), p, err, total)

    def _refine(self, pyramid: list[np.ndarray], score: Score, q: np.ndarray, p: np.ndarray, points: np.ndarray,
                level: Level) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, int]:
        """Alternating inverse-compositional steps: the template is the current appearance, not the mean.

        The appearance is solved for (lambda = Q^T t), the steepest-descent images use the gradient of
        that appearance, and the Hessian is formed with the appearance subspace projected out
        (H = SD^T SD - (Q^T SD)^T (Q^T SD)), so the texture that POIC cannot see (e.g. a raised brow
        that the mean template lacks) now guides the shape. ``score`` is the sample at (q, p); Q^T SD is
        one product with a per-model matrix (``Level.refine_mq``), SD^T e two products with the Jacobians.
        """
        best = (score.err, q, p, points)
        n = 0
        n_rows = level.jac_x.shape[1]
        for _ in range(self.refine):
            if score.sd < MIN_CONTRAST:
                break
            if score.err > best[0] and n > 0:
                break
            if score.err <= best[0]:
                best = (score.err, q, p, points)
            lam = (score.coef * (1.0 / score.sd)).astype(np.float32)  # appearance of the normalised sample t
            e = score.centred * np.float32(1.0 / score.sd)
            e -= level.basis @ lam  # t minus its appearance
            gx = level.basis_gx @ lam
            gy = level.basis_gy @ lam
            sd = gx[:, None] * level.jac_x
            sd += gy[:, None] * level.jac_y
            mq = (lam.astype(np.float64) @ level.refine_mq).reshape(-1, n_rows)
            hess = (sd.T @ sd).astype(np.float64) - mq.T @ mq + level.prior
            rhs = (level.jac_xy.T @ np.concatenate([gx * e, gy * e])).astype(np.float64)
            rhs[4:] += level.prior[4:, 4:] @ (p - self.p_mean)
            hess.flat[::len(hess) + 1] += 1e-6 * max(float(np.trace(hess)) / len(hess), 1e-9)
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
            score = self._score(self._sample(pyramid, q, p, level), level)
            if np.abs(disp).max() < self.tolerance:
                break
        if n and score.err <= best[0]:
            best = (score.err, q, p, points)
        return (*best, n)

    def _sample(self, pyramid: list[np.ndarray], q: np.ndarray, p: np.ndarray, level: Level) -> np.ndarray:
        """The image sampled at the level's reference pixels for pose ``q`` and shape ``p``: float32 (P * c,).

        Positions are ``Level.coord_rows`` combined with (q, p), two small mat-vecs (no per-point warp).
        """
        pl = self._pyramid_level(level, len(pyramid))
        mx, my = self._coords(q * 0.5**pl, p, level)
        return cv2.remap(pyramid[pl], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1)

    @staticmethod
    def _coords(q: np.ndarray, p: np.ndarray, level: Level) -> tuple[np.ndarray, np.ndarray]:
        """(map_x, map_y), each (1, P) float32: the level's reference pixels in the image of pose q, shape p."""
        a, b, tx, ty = float(q[0]), float(q[1]), float(q[2]), float(q[3])
        cx = np.empty(len(level.coord_rows), dtype=np.float32)
        cy = np.empty_like(cx)
        k = len(p)
        cx[0], cx[1], cy[0], cy[1] = a, -b, b, a
        cx[2:2 + k], cx[2 + k:2 + 2 * k] = a * p, -b * p
        cy[2:2 + k], cy[2 + k:2 + 2 * k] = b * p, a * p
        cx[-1], cy[-1] = tx, ty
        return (cx @ level.coord_rows).reshape(1, -1), (cy @ level.coord_rows).reshape(1, -1)

    def residual(self, pyramid: list[np.ndarray], points: np.ndarray, level: int) -> float:
        """The residual (as ``FitResult.residual``) of image ``points`` (n_model_points, 2) at fitting level ``level``.

        Any points, not only the model's shapes (another model's fit, say); ``pyramid`` is ``prepare``'s. They are
        sampled through the level's pixel map, where the search samples its own shapes from (q, p) (``_coords``).
        """
        lev = self.levels[level]
        pl = self._pyramid_level(lev, len(pyramid))
        coords = lev.sample_map @ (points * (0.5**pl))
        mx = coords[:, 0].astype(np.float32).reshape(1, -1)
        my = coords[:, 1].astype(np.float32).reshape(1, -1)
        t = cv2.remap(pyramid[pl], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1)
        return self._score(t, lev).err

    @staticmethod
    def _score(t: np.ndarray, level: Level) -> Score:
        """Photometric normalisation of a sample, its subspace coefficients, POIC step and residual.

        With t_c the centred sample and sd its standard deviation, the normalised residual is
        r = t_c / sd - template; the basis holds the constant and the template, so its out-of-subspace
        part is that of t_c / sd: err = (|t_c|^2 - |Q^T t_c|^2) / |t_c|^2, and the update's rows are
        orthogonal to the basis, so update @ r = update @ t_c / sd (one product with ``Level.proj``).
        """
        n = t.shape[0]
        t -= np.float32(float(t.sum()) / n)
        tt = float(np.dot(t, t))
        sd = np.sqrt(tt / n)
        y = (level.proj @ t).astype(np.float64)
        m = level.basis.shape[1]
        coef = y[:m]
        step = y[m:] * (1.0 / max(sd, 1e-6)) - level.update_template
        if sd < MIN_CONTRAST:  # a flat patch: normalisation would make it look like a perfect fit
            return Score(t, sd, coef, step, 1.0)
        return Score(t, sd, coef, step, max(tt - float(np.dot(coef, coef)), 0.0) / tt)

    @staticmethod
    def _compose(points: np.ndarray, disp: np.ndarray, level: Level) -> np.ndarray:
        """Move each image vertex by the current warp's local affine map applied to ``disp``.

        The local map at a vertex (the mean of its triangles' affine maps) is linear in the
        image points, so it is one product with a precomputed (2n, n) matrix.
        """
        n = len(points)
        loc = level.local_affine @ points  # rows 0..n-1: (d x/d u, d y/d u); n..2n-1: (d x/d v, d y/d v)
        out = points + loc[:n] * disp[:, 0:1] + loc[n:] * disp[:, 1:2]
        return out

    # ------------------------------------------------------------------ c
    def project(self, image: np.ndarray, points: np.ndarray, fit: FitResult | None = None) -> np.ndarray:
        """The model's appearance parameters c for an image with landmarks (= ``model.project``, faster).

        ``fit``: this fitter's result whose points these are; its pose and shape then give the sample
        positions directly (``_coords``), without a per-pixel product with the points.
        """
        coords = None
        if fit is not None and self._level0_is_frame:
            coords = self._coords(pose_params(fit.pose), fit.p, self.levels[0])
        return self.colour.project(image, points, coords)


_FITTERS: ModelCache[Fitter] = ModelCache(Fitter)


def get_fitter(model: AppearanceModel, **options: Any) -> Fitter:
    """The model's fitter with these ``Fitter`` options, built on first use and kept while the model lives."""
    return _FITTERS.get(model, **options)


__all__ = ["Fitter", "FitResult", "get_fitter", "pose_from_params", "pose_params", "DEFAULT_APPEARANCE_VARIANCE",
           "DEFAULT_ITERATIONS"]
