"""Sliding surfaces by pole placement in regular form.

For a single-input system ``x' = A x + b u`` (or its sampled form ``x[k+1] = Phi x[k] + gamma u[k]``)
an orthogonal ``T`` with ``T b = [0, ..., 0, b2]`` splits the state into ``z1`` (``n - 1`` entries,
not driven by ``u``) and ``z2`` (one).  On the surface ``z2 = -k z1`` the reduced dynamics are
``z1' = (A11 - A12 k) z1``, so placing the poles of the pair ``(A11, A12)`` places the sliding
dynamics (the paper's eq. 20), and ``c = [k, 1] T`` is the surface in the original coordinates.

The single-input placement is hand-written (Ackermann's formula in the orthogonal Hessenberg form
of the shifted and scaled pair, :func:`place_single_input`) rather than python-control's ``place``:
importing python-control takes 1.5-2 s (it loads scipy.signal and matplotlib), longer than the whole
design, and every default run designs a surface.  ``tests/test_startup.py`` checks it against
``control.place`` and ``scipy.signal.place_poles``.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError

__all__ = ["place_surface", "place_single_input"]


def place_surface(A: np.ndarray, b: np.ndarray, poles, what: str = "subsystem") -> np.ndarray:
    """Surface row ``c`` (n,) whose sliding dynamics on ``c x = 0`` have ``poles`` (n - 1 of them).

    Parameters
    ----------
    A : array (n, n)
        State matrix (continuous, 1/s) or transition matrix (sampled).
    b : array (n,)
        Input column.
    poles : sequence of n - 1 complex
        Wanted eigenvalues of the sliding dynamics (1/s, or points of the z-plane when ``A`` is a
        transition matrix); complex ones in conjugate pairs.
    what : str
        Name of the subsystem for error messages.
    """
    A, b = np.asarray(A, float), np.asarray(b, float).reshape(-1)
    n = A.shape[0]
    poles = np.asarray(poles, dtype=complex).reshape(-1)
    if poles.size != n - 1:
        raise InputError(f"the {what} surface needs {n - 1} sliding poles, got {poles.size}")
    Q, _ = np.linalg.qr(b.reshape(-1, 1), mode="complete")
    T = np.vstack([Q[:, 1:].T, Q[:, :1].T])          # last row along b, the others span its null space
    At = T @ A @ T.T
    A11, A12 = At[:n - 1, :n - 1], At[:n - 1, n - 1:]
    k = place_single_input(A11, A12.reshape(-1), poles)
    if k is None:
        raise InputError(f"the {what} is not controllable: no surface can place its sliding poles")
    return np.concatenate([k, [1.0]]) @ T


def place_single_input(A: np.ndarray, b: np.ndarray, poles) -> np.ndarray | None:
    """Gain ``k`` (n,) with ``eig(A - b k) = poles``, or None when ``(A, b)`` is not controllable.

    ``F = (A - s I) / h`` (``s`` the mean eigenvalue, ``h`` the 2-norm of ``A - s I``) has its
    eigenvalues in the unit disc even for a transition matrix close to ``I``; Arnoldi on ``(F, b)``
    gives an orthogonal ``Q`` with ``Q^T F Q = H`` upper Hessenberg and ``Q^T b = beta e1``, where
    the controllability matrix is upper triangular, and Ackermann's formula there gives
    ``k = h e_n^T R^-1 p(H) Q^T`` for the shifted and scaled poles.  Controllable means no
    subdiagonal of ``H`` below 1e-10 (of ``|F| = 1``).

    Parameters
    ----------
    A : array (n, n)
    b : array (n,)
    poles : sequence of n complex, complex ones in conjugate pairs
    """
    A, b = np.asarray(A, float), np.asarray(b, float).reshape(-1)
    n = A.shape[0]
    poles = np.asarray(poles, complex).reshape(-1)
    s = float(np.trace(A)) / n
    h = float(np.linalg.norm(A - s * np.eye(n), 2)) or 1.0
    F = (A - s * np.eye(n)) / h
    beta = float(np.linalg.norm(b))
    if beta == 0.0:
        return None
    Q = np.zeros((n, n))
    Q[:, 0] = b / beta
    for j in range(n - 1):
        w = F @ Q[:, j]
        for _ in range(2):                                   # Gram-Schmidt, twice for orthogonality
            w = w - Q[:, :j + 1] @ (Q[:, :j + 1].T @ w)
        norm = float(np.linalg.norm(w))
        if norm < 1e-10:
            return None
        Q[:, j + 1] = w / norm
    H = Q.T @ F @ Q
    R = np.zeros((n, n))                                    # [e1 beta, H e1 beta, ...]: triangular
    R[:, 0] = beta * np.eye(n)[0]
    for j in range(1, n):
        R[:, j] = H @ R[:, j - 1]
    coeffs = np.real(np.poly((poles - s) / h))
    p_of_H = np.zeros((n, n))
    for c in coeffs:                                         # Horner: p(H)
        p_of_H = p_of_H @ H + c * np.eye(n)
    row = np.linalg.solve(R.T, np.eye(n)[-1]) @ p_of_H
    return h * row @ Q.T
