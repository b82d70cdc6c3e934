"""The appearance model of §2: shape PCA, shape-free texture PCA, combined PCA.

    x = x_mean + P_x b_x                 (shape, in the aligned frame)
    g = g_mean + P_g b_g                 (shape-free, photometrically normalised texture)
    b = [W b_x, b_g] = Q c               (combined; W from the variance ratio)
    x = x_mean + P_x W^-1 Q_x c,  g = g_mean + P_g Q_g c

The same builder makes the standard model (from the N training samples) and
the action-specific model of §3.1 (from the 4N artificial samples).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..actions import PAPER_ACTIONS
from .action_table import ActionTable
from .pca import DEFAULT_VARIANCE, PCA, fit_pca
from .schemes import Scheme
from .shapes import Similarity, align_to_mean
from .warp import ReferenceFrame

#: Width in pixels of the shape-free reference frame (height follows the mean shape).
DEFAULT_TEXTURE_WIDTH = 64


def normalise_texture(texture: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Photometric normalisation: zero mean, unit standard deviation. Returns (g, offset, gain)."""
    t = np.asarray(texture, dtype=np.float32).reshape(-1)
    offset = float(t.mean())
    gain = float(t.std())
    gain = gain if gain > 1e-6 else 1.0
    return (t - offset) / gain, offset, gain


def sample_texture(frame: ReferenceFrame, image: np.ndarray, image_points: np.ndarray, channels: int) -> np.ndarray:
    """Shape-free texture vector (P * channels,) float32 in [0, 1] units, unnormalised."""
    img = image
    if channels == 1 and img.ndim == 3:
        import cv2

        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif channels == 3 and img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    samples = frame.sample(img, image_points)
    return samples.reshape(-1).astype(np.float32) * (1.0 / 255.0)


@dataclass
class AppearanceModel:
    """A combined appearance model (standard or action-specific)."""

    kind: str  # "standard" | "action_specific"
    scheme: Scheme
    frame: ReferenceFrame
    channels: int
    mean_shape: np.ndarray  # (n, 2) aligned frame
    shape_pca: PCA  # over flattened (2n,) aligned shapes
    texture_pca: PCA  # over (P * channels,) normalised textures
    shape_weight: float  # W
    combined_pca: PCA  # over b = [W b_x, b_g]; c are its parameters
    region_masks: dict[str, np.ndarray] = field(default_factory=dict)  # soft (P,) masks
    actions: ActionTable | None = None  # the action table (model.build), None for a model built without labels
    info: dict = field(default_factory=dict)
    tracker: AppearanceModel | None = None  # a standard model of the same frames, that tracks for this one

    # --- actions -------------------------------------------------------
    @property
    def action_names(self) -> tuple[str, ...]:
        """The model's actions, in its trajectory column order; Table 1's ten for a model without an action table."""
        return self.actions.columns if self.actions is not None else PAPER_ACTIONS

    @property
    def has_action_modes(self) -> bool:
        """Whether the model reads any action: it has an action table with at least one labelled action."""
        return self.actions is not None and bool(self.actions.modes)

    # --- sizes ---------------------------------------------------------
    @property
    def n_shape_modes(self) -> int:
        return self.shape_pca.n_modes

    @property
    def n_texture_modes(self) -> int:
        return self.texture_pca.n_modes

    @property
    def n_modes(self) -> int:
        return self.combined_pca.n_modes

    @property
    def mean_texture(self) -> np.ndarray:
        return self.texture_pca.mean

    @property
    def q_shape(self) -> np.ndarray:
        return self.combined_pca.components[: self.n_shape_modes]

    @property
    def q_texture(self) -> np.ndarray:
        return self.combined_pca.components[self.n_shape_modes :]

    # --- projection (image -> c) ----------------------------------------
    def shape_params(self, aligned_shape: np.ndarray) -> np.ndarray:
        return self.shape_pca.project(np.asarray(aligned_shape).reshape(*np.shape(aligned_shape)[:-2], -1))

    def texture_params(self, normalised_texture: np.ndarray) -> np.ndarray:
        return self.texture_pca.project(normalised_texture)

    def combine(self, b_shape: np.ndarray, b_texture: np.ndarray) -> np.ndarray:
        b = np.concatenate([self.shape_weight * np.asarray(b_shape), np.asarray(b_texture)], axis=-1)
        return self.combined_pca.project(b)

    def params_from_sample(self, aligned_shape: np.ndarray, normalised_texture: np.ndarray) -> np.ndarray:
        """c for an aligned shape and a normalised shape-free texture (single or stacked)."""
        return self.combine(self.shape_params(aligned_shape), self.texture_params(normalised_texture))

    def project(self, image: np.ndarray, image_points: np.ndarray) -> tuple[np.ndarray, Similarity]:
        """Appearance parameters c of one frame with known landmarks, and its pose.

        ``image_points`` are the model's (extended) points in image pixels.
        """
        aligned, sim = align_to_mean(image_points, self.mean_shape)
        g, _, _ = normalise_texture(sample_texture(self.frame, image, image_points, self.channels))
        return self.params_from_sample(aligned, g), sim.inverse()

    # --- synthesis (c -> shape, texture) ------------------------------------
    def shape_from_params(self, c: np.ndarray) -> np.ndarray:
        b_x = (np.asarray(c) @ self.q_shape.T) / self.shape_weight
        return self.shape_pca.reconstruct(b_x).reshape(*np.shape(c)[:-1], -1, 2)

    def texture_from_params(self, c: np.ndarray) -> np.ndarray:
        b_g = np.asarray(c) @ self.q_texture.T
        return self.texture_pca.reconstruct(b_g)

    def mode_limits(self) -> np.ndarray:
        """±3 standard deviations per combined mode, (k, 2)."""
        sd = np.sqrt(self.combined_pca.variances)
        return np.stack([-3 * sd, 3 * sd], axis=1)

    def texture_image(self, texture: np.ndarray, offset: float = 0.5, gain: float = 0.18) -> np.ndarray:
        """A normalised texture as a displayable uint8 image in the reference frame."""
        t = np.asarray(texture).reshape(self.frame.n_pixels, self.channels) * gain + offset
        img = self.frame.to_image(np.clip(t * 255, 0, 255).astype(np.uint8), fill=0)
        return img[..., 0] if self.channels == 1 else img

    def to_frame_points(self, aligned_shape: np.ndarray) -> np.ndarray:
        """Aligned-frame shape -> reference-frame pixel coordinates."""
        scale, lo, margin = self.frame.shape_to_frame
        return (np.asarray(aligned_shape) - lo) * scale + margin


def build_appearance_model(kind: str, scheme: Scheme, frame: ReferenceFrame, channels: int, mean_shape: np.ndarray,
                           shapes: np.ndarray, textures: np.ndarray, variance: float = DEFAULT_VARIANCE,
                           shape_variance: float | None = None, texture_variance: float | None = None,
                           max_texture_modes: int | None = None, min_shape_modes: int = 0) -> AppearanceModel:
    """Fit the three PCAs of §2 to aligned ``shapes`` (N, n, 2) and normalised ``textures`` (N, D).

    ``min_shape_modes``: keep at least this many shape modes, whatever share of the variance they explain.
    """
    shape_vectors = shapes.reshape(len(shapes), -1)
    shape_pca = fit_pca(shape_vectors, shape_variance or variance)
    if shape_pca.n_modes < min_shape_modes:
        shape_pca = fit_pca(shape_vectors, 1.0, max_modes=min_shape_modes)
    texture_pca = fit_pca(textures, texture_variance or variance, max_modes=max_texture_modes, dtype=np.float32)
    # W: the ratio of total texture variance to total shape variance, so a unit of
    # shape parameter counts like a unit of texture (Cootes et al.).
    shape_weight = float(np.sqrt(texture_pca.variances.sum() / max(shape_pca.variances.sum(), 1e-300)))
    b_shape = shape_pca.project(shape_vectors)
    b_texture = np.asarray(texture_pca.project(textures), dtype=np.float64)
    b = np.concatenate([shape_weight * b_shape, b_texture], axis=1)
    combined = fit_pca(b, variance)
    combined.mean = np.zeros_like(combined.mean)  # b has zero mean by construction
    return AppearanceModel(kind=kind, scheme=scheme, frame=frame, channels=channels, mean_shape=mean_shape,
                           shape_pca=shape_pca, texture_pca=texture_pca, shape_weight=shape_weight,
                           combined_pca=combined)
