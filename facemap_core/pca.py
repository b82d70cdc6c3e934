"""Principal component analysis for the shape, texture and combined models (§2).

Large texture sets are decomposed with a randomised SVD (Halko et al.), which
needs only a few passes over the data; the number of modes kept is the
smallest that explains the requested fraction of the total variance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Fraction of variance kept by default, for shape, texture and combined models.
DEFAULT_VARIANCE = 0.95


@dataclass
class PCA:
    mean: np.ndarray  # (D,)
    components: np.ndarray  # (D, k), orthonormal columns
    variances: np.ndarray  # (k,), eigenvalues, descending
    total_variance: float

    @property
    def n_modes(self) -> int:
        return self.components.shape[1]

    @property
    def explained(self) -> float:
        return float(self.variances.sum() / max(self.total_variance, 1e-300))

    def project(self, data: np.ndarray) -> np.ndarray:
        """Parameters b = P^T (x - mean); data (D,) or (N, D)."""
        return (np.asarray(data) - self.mean) @ self.components

    def reconstruct(self, params: np.ndarray) -> np.ndarray:
        return self.mean + np.asarray(params) @ self.components.T


def _randomised_svd(x: np.ndarray, rank: int, power_iterations: int = 4, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Top singular values and right singular vectors of x (N, D)."""
    rng = np.random.default_rng(seed)
    n, d = x.shape
    oversample = min(rank + 20, min(n, d))
    omega = rng.standard_normal((d, oversample)).astype(x.dtype)
    y = x @ omega
    for _ in range(power_iterations):
        y, _ = np.linalg.qr(y)
        z, _ = np.linalg.qr(x.T @ y)
        y = x @ z
    q, _ = np.linalg.qr(y)
    b = q.T @ x  # (oversample, D)
    _, s, vt = np.linalg.svd(b, full_matrices=False)
    return s[:rank], vt[:rank].T


def fit_pca(data: np.ndarray, variance: float = DEFAULT_VARIANCE, max_modes: int | None = None,
            dtype: type = np.float64) -> PCA:
    """PCA of ``data`` (N, D) keeping ``variance`` of the total (0 < variance <= 1)."""
    if not 0.0 < variance <= 1.0:
        raise ValueError(f"variance fraction must be in (0, 1], got {variance}")
    x = np.asarray(data, dtype=dtype)
    mean = x.mean(axis=0)
    x = x - mean
    n, d = x.shape
    total = float(np.sum(x.astype(np.float64) ** 2) / max(n - 1, 1))
    limit = min(n - 1, d) if max_modes is None else min(max_modes, n - 1, d)
    limit = max(limit, 1)
    if min(n, d) <= 600 or limit > min(n, d) // 3:
        _, s, vt = np.linalg.svd(x, full_matrices=False)
        s, v = s[:limit], vt[:limit].T
    else:
        rank = min(limit, 300)
        s, v = _randomised_svd(x, rank)
        # grow the rank if the requested variance has not been reached yet
        while (s**2).sum() / max(n - 1, 1) < variance * total and rank < limit:
            rank = min(limit, rank * 2)
            s, v = _randomised_svd(x, rank)
    var = (s.astype(np.float64) ** 2) / max(n - 1, 1)
    cum = np.cumsum(var) / max(total, 1e-300)
    k = int(np.searchsorted(cum, variance - 1e-12) + 1)
    k = max(1, min(k, len(var)))
    comps = v[:, :k].astype(np.float64)
    # fix the sign: the largest-magnitude entry of each mode is positive (deterministic output)
    signs = np.sign(comps[np.abs(comps).argmax(axis=0), np.arange(k)])
    comps *= np.where(signs == 0, 1.0, signs)
    return PCA(mean.astype(np.float64), comps, var[:k], total)
