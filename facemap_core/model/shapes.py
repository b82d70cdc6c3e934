"""Shapes and their alignment (§2): similarity transforms and generalised Procrustes.

A shape is an (n, 2) array of landmark positions. Aligned shapes live in a
normalised frame: centred on the origin, unit Frobenius norm, and rotated so
that the mean shape's eye line is horizontal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Similarity:
    """x_image = scale * R(angle) @ x_model + translation."""

    scale: float
    angle: float
    translation: np.ndarray  # (2,)

    @property
    def matrix(self) -> np.ndarray:
        """2x2 scaled rotation."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        return self.scale * np.array([[c, -s], [s, c]])

    def apply(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points) @ self.matrix.T + self.translation

    def inverse(self) -> Similarity:
        inv_scale = 1.0 / self.scale
        rot_inv = np.array([[np.cos(-self.angle), -np.sin(-self.angle)], [np.sin(-self.angle), np.cos(-self.angle)]])
        return Similarity(inv_scale, -self.angle, -(inv_scale * rot_inv @ self.translation))

    def as_vector(self) -> np.ndarray:
        """(a, b, tx, ty) with a = s cos(angle) - 1 and b = s sin(angle): the linear pose parameters."""
        return np.array([self.scale * np.cos(self.angle) - 1.0, self.scale * np.sin(self.angle), *self.translation])

    @classmethod
    def from_vector(cls, v: np.ndarray) -> Similarity:
        a, b = v[0] + 1.0, v[1]
        return cls(float(np.hypot(a, b)), float(np.arctan2(b, a)), np.array([v[2], v[3]], dtype=np.float64))


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> Similarity:
    """Least-squares similarity taking ``src`` (n, 2) onto ``dst`` (n, 2), no reflection."""
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    s0, d0 = src - mu_s, dst - mu_d
    denom = np.sum(s0 * s0)
    if denom <= 1e-18:
        return Similarity(1.0, 0.0, mu_d - mu_s)
    a = np.sum(s0 * d0) / denom
    b = np.sum(s0[:, 0] * d0[:, 1] - s0[:, 1] * d0[:, 0]) / denom
    scale, angle = float(np.hypot(a, b)), float(np.arctan2(b, a))
    sim = Similarity(scale, angle, np.zeros(2))
    return Similarity(scale, angle, mu_d - sim.apply(mu_s[None])[0])


def normalise_shape(shape: np.ndarray) -> np.ndarray:
    """Centre a shape and scale it to unit Frobenius norm."""
    s = np.asarray(shape, dtype=np.float64)
    s = s - s.mean(axis=0)
    return s / max(np.linalg.norm(s), 1e-12)


def upright(shape: np.ndarray, eye_pair: tuple[int, int]) -> np.ndarray:
    """Rotate a centred shape so that the line from ``eye_pair[0]`` to ``eye_pair[1]`` is horizontal."""
    d = shape[eye_pair[1]] - shape[eye_pair[0]]
    ang = -np.arctan2(d[1], d[0])
    c, s = np.cos(ang), np.sin(ang)
    return shape @ np.array([[c, -s], [s, c]]).T


def generalised_procrustes(shapes: np.ndarray, eye_pair: tuple[int, int], iterations: int = 20,
                           tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Generalised Procrustes alignment (§2).

    Returns (aligned shapes (N, n, 2), mean shape (n, 2)); the mean is centred,
    of unit norm and upright, and each aligned shape is the similarity image of
    its input that best fits the mean (so its norm is near, not exactly, 1).
    """
    shapes = np.asarray(shapes, dtype=np.float64)
    mean = upright(normalise_shape(shapes[0]), eye_pair)
    aligned = shapes
    for _ in range(iterations):
        aligned = np.stack([fit_similarity(s, mean).apply(s) for s in shapes])
        new_mean = upright(normalise_shape(aligned.mean(axis=0)), eye_pair)
        moved = np.linalg.norm(new_mean - mean)
        mean = new_mean
        if moved < tol:
            break
    aligned = np.stack([fit_similarity(s, mean).apply(s) for s in shapes])
    return aligned, mean


def align_to_mean(shape: np.ndarray, mean: np.ndarray) -> tuple[np.ndarray, Similarity]:
    """Align an image shape to the model frame; returns (aligned shape, image->model similarity)."""
    sim = fit_similarity(shape, mean)
    return sim.apply(shape), sim
