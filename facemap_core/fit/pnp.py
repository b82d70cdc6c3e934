"""Perspective-n-point for many frames at once: the head pose's yaw and pitch (§5's future work).

:func:`solve_pnp` minimises the same reprojection error as ``cv2.solvePnP``'s iterative method
(Levenberg-Marquardt over rotation and translation, pinhole camera, no distortion), from the same
start (no rotation; the translation that puts the object's centre on the image points' centre at
the depth their spread implies), but for a stack of frames in one set of array operations. One
OpenCV call per frame cost more than the search's refinement on a webcam take; the batch costs a
few array operations per iteration for all of them. ``tests/test_headpose.py`` checks it against
``cv2.solvePnP``.
"""

from __future__ import annotations

import numpy as np


def _skew(v: np.ndarray) -> np.ndarray:
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = np.zeros_like(x)
    return np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)


def rotation_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors ``w`` (..., 3) (Rodrigues' formula)."""
    th = np.sqrt(np.einsum("...i,...i->...", w, w))[..., None, None]
    k = _skew(w)
    small = th < 1e-12
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0, np.sin(ths) / ths)
    b = np.where(small, 0.5, (1.0 - np.cos(ths)) / ths**2)
    return np.eye(3) + a * k + b * (k @ k)


def _project(obj: np.ndarray, r: np.ndarray, t: np.ndarray, cam: np.ndarray,
             img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    y = obj @ r.transpose(0, 2, 1) + t[:, None]
    res = np.concatenate([cam[0, 0] * y[..., 0] / y[..., 2] + cam[0, 2] - img[..., 0],
                          cam[1, 1] * y[..., 1] / y[..., 2] + cam[1, 2] - img[..., 1]], 1)
    return y, res, np.einsum("fi,fi->f", res, res)


def solve_pnp(object_points: np.ndarray, image_points: np.ndarray, camera: np.ndarray,
              max_iterations: int = 30, tol: float = 1e-8) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (F, 3, 3) and translations (F, 3) taking ``object_points`` (k, 3) onto each frame's
    ``image_points`` (F, k, 2) through the pinhole ``camera`` (3, 3), least squares in pixels.

    Stops when no frame's rotation step exceeds ``tol`` radians, or after ``max_iterations``.
    """
    obj = np.asarray(object_points, dtype=np.float64)
    img = np.asarray(image_points, dtype=np.float64)
    n_frames, k = img.shape[:2]
    fx, fy = camera[0, 0], camera[1, 1]
    centre = img.mean(axis=1)
    d = img - centre[:, None]
    spread = np.sqrt(np.einsum("fkj,fkj->f", d, d))
    tz = fx * float(np.linalg.norm(obj - obj.mean(axis=0))) / np.maximum(spread, 1e-9)
    t = np.stack([(centre[:, 0] - camera[0, 2]) * tz / fx, (centre[:, 1] - camera[1, 2]) * tz / fy, tz], -1)
    r = np.broadcast_to(np.eye(3), (n_frames, 3, 3)).copy()
    y, res, cost = _project(obj, r, t, camera, img)
    lam = np.full(n_frames, 1e-3)
    jac = np.zeros((n_frames, 2 * k, 6))  # d(residual)/d(rotation step, translation step)
    for _ in range(max_iterations):
        iz = 1.0 / y[..., 2]
        fu, fv = fx * iz, fy * iz  # d(u)/d(y) = (fu, 0, gu); d(v)/d(y) = (0, fv, gv)
        gu, gv = -fu * y[..., 0] * iz, -fv * y[..., 1] * iz
        z0, z1, z2 = (y - t[:, None]).transpose(2, 0, 1)  # the rotated object; a step w moves y by w x z
        ju, jv = jac[:, :k], jac[:, k:]
        ju[..., 0], ju[..., 1], ju[..., 2] = z1 * gu, z2 * fu - z0 * gu, -z1 * fu  # (z x d(u)/d(y))
        jv[..., 0], jv[..., 1], jv[..., 2] = z1 * gv - z2 * fv, -z0 * gv, z0 * fv
        ju[..., 3], ju[..., 5] = fu, gu
        jv[..., 4], jv[..., 5] = fv, gv
        jt = jac.transpose(0, 2, 1)
        a = jt @ jac
        g = (jt @ res[..., None])[..., 0]
        damped = a + (lam[:, None] * a.diagonal(0, 1, 2))[..., None] * np.eye(6)
        step = -np.linalg.solve(damped, g[..., None])[..., 0]
        r_new = rotation_exp(step[:, :3]) @ r
        t_new = t + step[:, 3:]
        y_new, res_new, cost_new = _project(obj, r_new, t_new, camera, img)
        ok = cost_new <= cost
        r = np.where(ok[:, None, None], r_new, r)
        t = np.where(ok[:, None], t_new, t)
        y = np.where(ok[:, None, None], y_new, y)
        res = np.where(ok[:, None], res_new, res)
        cost = np.where(ok, cost_new, cost)
        lam = np.clip(np.where(ok, lam * 0.1, lam * 10.0), 1e-12, 1e12)
        if float(np.abs(step[:, :3]).max(initial=0.0)) < tol:
            break
    return r, t


__all__ = ["rotation_exp", "solve_pnp"]
