"""Head pose per frame from fitted landmarks: the re-inclusion of head pose the paper leaves to future work (§5).

The paper's model removes the head's pose by Procrustes alignment (§2) and never gives it back;
its conclusion names "the re-inclusion of head pose variation" as future work. FaceMap writes it
beside the action trajectories (``io.trajectories.HEAD_COLUMNS``):

* ``head_roll`` (degrees), ``head_x``, ``head_y`` (pixels) and ``head_scale`` (pixels) come from
  the fit's 2-D similarity (§2's alignment, ``model.shapes.fit_similarity``) taking the model's
  neutral shape onto the frame's landmarks: the angle, the image position of the shape's centre,
  and the scale as the neutral eye-corner distance (``scheme.inter_ocular``) in pixels.
* ``head_yaw`` and ``head_pitch`` (degrees) come from a perspective-n-point solution of the nose and
  eye points against :func:`generic_landmarks_3d`, FaceMap's own generic 3-D face, with a focal
  length guessed from the image size (the larger side) and the principal point at the image centre:
  ``cv2.solvePnP``'s iterative method, done for many frames at once (``fit.pnp.solve_pnp``).

Zero is the model's rest: the neutral face of its training take (the mean shape of its neutral
frames, ``neutral_c``; the mean shape for a model without actions). Roll is measured from that
shape's upright eye line; yaw and pitch are the rotation of this frame's solution relative to the
solution for the neutral shape placed by the same similarity (where this face is, at its scale and
roll), so the generic 3-D face's mismatch with the person cancels and the angles are those of the
head against the camera's line of sight to it: a face that moves across the image while facing the
camera keeps yaw and pitch 0 (one that moves without turning reads the change of viewing angle,
atan(offset / focal length)). docs/formats.md says why.

Signs (the subject's own sides, as everywhere in FaceMap): yaw > 0 turns the face towards the
subject's left, pitch > 0 lifts the chin (looks up), roll > 0 tilts the head towards the subject's
left shoulder (clockwise in the image). Design notes: docs/formats.md and docs/blender.md.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..io.trajectories import HEAD_COLUMNS
from .pnp import solve_pnp

if TYPE_CHECKING:
    from ..model.appearance import AppearanceModel

#: iBUG-68 points solved for yaw and pitch: the nose (27-35) and the eyes (36-47). Rigid on the
#: skull; the jaw line slides round the silhouette as the head turns, and the brows and the mouth
#: move with the actions, so they are left out.
PNP_POINTS: tuple[int, ...] = tuple(range(27, 48))
#: The generic face's file (written by ``scripts/make_generic_face.py`` from ``targets.generic_face``).
GENERIC_FACE_FILE = Path(__file__).resolve().parents[1] / "data" / "generic_face_3d.json"


@lru_cache(maxsize=1)
def generic_landmarks_3d() -> np.ndarray:
    """The 68 iBUG points of FaceMap's generic face in 3-D, (68, 3), OpenCV object axes (x right, y down,
    z away); FaceMap derives it from its own geometry (``targets.generic_face``), nothing downloaded."""
    d = json.loads(GENERIC_FACE_FILE.read_text())
    if d.get("format") != "facemap-generic-face" or d.get("version") != 1:
        raise ValueError(f"{GENERIC_FACE_FILE}: not a version-1 FaceMap generic face")
    return np.asarray(d["points"], dtype=np.float64).reshape(68, 3)


def _camera(size: tuple[int, int]) -> np.ndarray:
    w, h = float(size[0]), float(size[1])
    f = max(w, h)
    return np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])


def camera_to_blender(r_cam: np.ndarray) -> np.ndarray:
    """A rotation (..., 3, 3) in OpenCV camera axes as the same rotation in the head's Blender axes
    (x left, y back, z up)."""
    m = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # Blender -> camera
    return m.T @ r_cam @ m


def euler_xyz(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blender's ``XYZ`` Euler angles (radians) of rotations (..., 3, 3), ``R = Rz(z) @ Ry(y) @ Rx(x)``: (x, y, z)."""
    x = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    y = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    z = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return x, y, z


class HeadPose:
    """Head pose of stored-scheme landmarks against a neutral shape (module docstring); numpy only."""

    def __init__(self, neutral: np.ndarray, inter_ocular: tuple[int, int], size: tuple[int, int],
                 pnp_points: tuple[int, ...] = PNP_POINTS):
        self.neutral = np.asarray(neutral, dtype=np.float64)
        self.n = len(self.neutral)
        i, j = inter_ocular
        self.iod = float(np.linalg.norm(self.neutral[i] - self.neutral[j]))
        self._centre = self.neutral.mean(axis=0)[None]
        self._denom = max(float(np.sum((self.neutral - self._centre) ** 2)), 1e-18)
        self.size = (int(size[0]), int(size[1]))
        self.camera = _camera(self.size)
        self.pnp = [k for k in pnp_points if k < self.n] if self.n >= 48 else []
        self.object = generic_landmarks_3d()[self.pnp] if self.pnp else np.zeros((0, 3))

    @classmethod
    def from_model(cls, model: AppearanceModel, size: tuple[int, int]) -> HeadPose:
        """The pose against ``model``'s neutral face, for frames of ``size`` (width, height) pixels."""
        n = model.scheme.n_points
        nc = model.actions.neutral_c if model.actions is not None else None
        shape = model.shape_from_params(np.asarray(nc, dtype=np.float64)) if nc is not None else model.mean_shape
        a, b = model.scheme.inter_ocular
        return cls(np.asarray(shape)[:n], (int(a), int(b)), size)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``(roll, yaw, pitch, x, y, scale)`` of one frame's landmarks (n, 2); all NaN if any is not finite."""
        return self.frames(np.asarray(points, dtype=np.float64)[None])[0]

    def frames(self, points: np.ndarray) -> np.ndarray:
        """(F, 6) for landmarks (F, n, 2), all frames at once: NaN rows where a frame's points are not all finite."""
        pts = np.asarray(points, dtype=np.float64)
        out = np.full((len(pts), len(HEAD_COLUMNS)), np.nan)
        if pts.ndim != 3 or pts.shape[1] < self.n or not len(pts):
            return out
        pts = pts[:, : self.n]
        good = np.isfinite(pts).all(axis=(1, 2))
        if not good.any():
            return out
        p = pts[good]
        # The least-squares similarity from the neutral shape to each frame (model.shapes.fit_similarity).
        s0 = self.neutral - self._centre
        mu = p.mean(axis=1)
        d0 = p - mu[:, None]
        a = np.einsum("kj,fkj->f", s0, d0) / self._denom
        b = (d0[..., 1] @ s0[:, 0] - d0[..., 0] @ s0[:, 1]) / self._denom
        out[good, 0] = np.degrees(np.arctan2(b, a))
        out[good, 3:5] = mu  # the neutral shape's centre, placed by the similarity
        out[good, 5] = np.hypot(a, b) * self.iod
        if self.pnp:
            m = np.stack([np.stack([a, -b], -1), np.stack([b, a], -1)], -2)  # (F, 2, 2) scaled rotations
            rest = (s0[self.pnp] @ m.transpose(0, 2, 1)) + mu[:, None]  # the rest where this face is
            r, _ = solve_pnp(self.object, np.concatenate([p[:, self.pnp], rest]), self.camera)
            now, at_rest = r[: len(p)], r[len(p):]
            ax, _, az = euler_xyz(camera_to_blender(now @ at_rest.transpose(0, 2, 1)))
            out[good, 1], out[good, 2] = np.degrees(az), -np.degrees(ax)
        return out

    def columns(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """``{name: (F,)}`` of :func:`frames`, in ``HEAD_COLUMNS`` order (for ``Trajectories.extra``)."""
        v = self.frames(points)
        return {k: v[:, j] for j, k in enumerate(HEAD_COLUMNS)}


__all__ = ["HEAD_COLUMNS", "PNP_POINTS", "HeadPose", "camera_to_blender", "euler_xyz", "generic_landmarks_3d"]
