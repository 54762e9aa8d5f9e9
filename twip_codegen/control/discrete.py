"""Sampled-data helpers of the sliding-mode and LQR designs: the zero-order hold, the sampled
equivalent control and the sampled sliding poles (numpy only, no SciPy)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["zoh", "sampled_gains", "sliding_poles_sampled"]


def _expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a batch (..., n, n): scaling and squaring with an order-16 Taylor
    series (relative error near 1e-16 once the scaled norm is below 1/2); vectorised over the
    batch, unlike ``scipy.linalg.expm``, which loops over it."""
    norm = float(np.abs(M).sum(axis=-2).max()) if M.size else 0.0
    squarings = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    X = M / 2.0 ** squarings
    term = np.broadcast_to(np.eye(M.shape[-1]), M.shape).copy()
    out = term.copy()
    for k in range(1, 17):
        term = term @ X / k
        out += term
    for _ in range(squarings):
        out = out @ out
    return out


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation ``(Phi, Gamma)``; ``A`` (..., n, n), ``B`` (..., n, m)."""
    n, m = A.shape[-1], B.shape[-1]
    aug = np.zeros(A.shape[:-2] + (n + m, n + m))
    aug[..., :n, :n], aug[..., :n, n:] = A * dt, B * dt
    E = _expm(aug)
    return E[..., :n, :n], E[..., :n, n:]


def sampled_gains(C, Phi, Gamma, dt) -> tuple[np.ndarray, np.ndarray]:
    """Sampled equivalent control ``K = (C Gamma)^-1 C (Phi - I)``, ``M = dt (C Gamma)^-1``."""
    CG = C @ Gamma
    K, M = np.linalg.solve(CG, C @ (Phi - np.eye(len(Phi)))), dt * np.linalg.inv(CG)
    # Entries below 1e-12 of the largest are the rounding of structural zeros (the forward/pitch
    # and yaw channels decouple): keep them zero, as the continuous law's are.
    for G in (K, M):
        G[np.abs(G) < 1e-12 * np.abs(G).max()] = 0.0
    return K, M


def _null_space(C: np.ndarray) -> np.ndarray:
    """Orthonormal basis (n, n - rank) of ``C x = 0`` from the SVD, with ``scipy.linalg.null_space``'s
    rank rule (singular values above ``max(s) * eps * max(C.shape)``), without importing SciPy."""
    _, s, vh = np.linalg.svd(C, full_matrices=True)
    tol = (s.max() if s.size else 0.0) * np.finfo(float).eps * max(C.shape)
    return vh[int(np.sum(s > tol)):].T.conj()


def sliding_poles_sampled(C, K, A, B, dt) -> np.ndarray:
    """Eigenvalues (z-plane, 4) of the nominal sampled loop ``Phi - Gamma K`` on ``sigma = 0``.

    ``C (Phi - Gamma K) = C`` for the sampled equivalent control, so two eigenvalues are 1 (sigma
    held without the reaching term); the other four, those of the loop restricted to
    ``C x = 0``, are the sampled sliding poles.
    """
    Phi, G = zoh(A, B, dt)
    Acl = Phi - G @ K
    N = _null_space(C)                              # (6, 4) basis of C x = 0
    restricted = np.linalg.lstsq(N, Acl @ N, rcond=None)[0]
    return np.sort_complex(np.linalg.eigvals(restricted))
