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

#: The share an action-specific model keeps when it has regions beyond R1-R4 (the mouth, an eye): their
#: samples' many small modes take up the discarded 5 % and push out the small modes of Table 1's regions
#: (person C's smile read at r 0.56 instead of 0.62 once his eyes were labelled; docs/method.md).
EXTENDED_VARIANCE = 0.97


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


def _randomised_svd(x: np.ndarray, rank: int, power_iterations: int = 2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Top singular values and right singular vectors of x (N, D) (Halko, Martinsson and Tropp)."""
    rng = np.random.default_rng(seed)
    n, d = x.shape
    oversample = min(rank + 16, min(n, d))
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


def _exact_small_side(x: np.ndarray, limit: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact singular values and right singular vectors through the smaller Gram matrix."""
    n, d = x.shape
    x64 = x.astype(np.float64, copy=False)
    if n <= d:
        evals, evecs = np.linalg.eigh(x64 @ x64.T)
        order = np.argsort(evals)[::-1][:limit]
        s = np.sqrt(np.maximum(evals[order], 0.0))
        v = (x64.T @ evecs[:, order]) / np.maximum(s, 1e-300)
    else:
        evals, evecs = np.linalg.eigh(x64.T @ x64)
        order = np.argsort(evals)[::-1][:limit]
        s = np.sqrt(np.maximum(evals[order], 0.0))
        v = evecs[:, order]
    return s, v


#: Above this many samples and dimensions, PCA uses a randomised SVD of growing rank.
EXACT_LIMIT = 1500
#: The randomised SVD starts at this rank and doubles until the variance is reached (or the cap).
START_RANK = 128
MAX_RANK = 1024


def fit_pca(data: np.ndarray, variance: float = DEFAULT_VARIANCE, max_modes: int | None = None,
            dtype: type = np.float64) -> PCA:
    """PCA of ``data`` (N, D) keeping ``variance`` of the total (0 < variance <= 1).

    Exact (through the smaller Gram matrix) while min(N, D) <= 1500; beyond
    that a randomised SVD whose rank starts at max(128, N / 8) and doubles until the kept modes
    explain ``variance`` of the total, capped at ``max_modes`` (default 1024).
    """
    if not 0.0 < variance <= 1.0:
        raise ValueError(f"variance fraction must be in (0, 1], got {variance}")
    x: np.ndarray = np.asarray(data, dtype=dtype)
    mean = x.mean(axis=0)
    x = x - mean
    n, d = x.shape
    denom = max(n - 1, 1)
    total = float(np.einsum("ij,ij->", x, x, dtype=np.float64) / denom)
    limit = max(1, min(n - 1, d) if max_modes is None else min(max_modes, n - 1, d))
    if min(n, d) <= EXACT_LIMIT:
        s, v = _exact_small_side(x, limit)
    else:
        cap = min(limit, MAX_RANK)
        rank = min(max(START_RANK, n // 8), cap)  # most sets need about n / 12 modes: usually one pass
        while True:
            s, v = _randomised_svd(x, rank)
            if (s.astype(np.float64) ** 2).sum() / denom >= variance * total or rank >= cap:
                break
            rank = min(cap, rank * 2)
    var = (s.astype(np.float64) ** 2) / denom
    cum = np.cumsum(var) / max(total, 1e-300)
    k = int(np.searchsorted(cum, variance - 1e-12) + 1)
    k = max(1, min(k, len(var)))
    comps = np.asarray(v[:, :k], dtype=np.float64)
    # fix the sign: the largest-magnitude entry of each mode is positive (deterministic output)
    signs = np.sign(comps[np.abs(comps).argmax(axis=0), np.arange(k)])
    comps *= np.where(signs == 0, 1.0, signs)
    return PCA(mean.astype(np.float64), comps, var[:k], total)
