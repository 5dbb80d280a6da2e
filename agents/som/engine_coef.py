"""The "coef" engine of Algorithm 1 (:mod:`agents.som.gsom`): nodes as coefficients over a basis of inputs.

Each update of Algorithm 1 (line 9, w_j += κ·h_j·(x - w_j)) is a convex combination, so
during one :meth:`agents.som.gsom.GSOM.train` call every node is exactly

    w_j = β_j·w0_j + Σ_m C_jm·x_m          (w0: the nodes when the basis started)

over a basis of inputs x_m, and a step costs O(N·M) given X·Xᵀ and X·W0ᵀ:

* the winner search (Eq. 1) needs w_j·x_m = β_j·w0_j·x_m + Σ_k C_jk·x_k·x_m;
* line 9 with a_j = κ·h_j: β_j ← (1-a_j)·β_j, C_j ← (1-a_j)·C_j + a_j·e_m;
* |w_j|² = β_j²|w0_j|² + 2β_j·C_j·(X·w0_j) + C_j·(X·Xᵀ)·C_jᵀ, exactly every max(128, M)
  steps (the O(N) update in between is the GSOM's own, shared with "direct").

The basis is all inputs if M ≤ D/2 (the knowledge base), else blocks of the next 32
draws; growth (Section 3.1) acts on the real weights, W = β·W0 + C·X, and restarts the
engine over the same basis.  Per-step products use ``np.einsum`` (see :mod:`agents.som.gsom`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["CoefEngine"]


class CoefEngine:
    """The nodes of a map as β·W0 + C·X over one basis of inputs X (module docstring).

    Parameters
    ----------
    W0 : array (N, D)
        The map's nodes when this basis starts (row-major grid order, N = side²); kept,
        not copied.
    X : array (M, D)
        The basis inputs.
    K : array (M, M)
        Their Gram matrix X·Xᵀ.
    """

    def __init__(self, W0: np.ndarray, X: np.ndarray, K: np.ndarray):
        N, M = W0.shape[0], X.shape[0]
        self.W0, self.X, self.K, self.side = W0, X, K, math.isqrt(N)
        self.G0T, self.beta, self.C = np.einsum("mk,nk->mn", X, W0), np.ones(N), np.zeros((N, M))  # G0ᵀ = X·W0ᵀ, β, C
        self._w0n2: np.ndarray | None = None  # |w0_j|², computed at the first exact refresh (W0 never changes)

    def weights(self) -> np.ndarray:
        """Leave coefficient space: w_j = β_j·w0_j + Σ_m C_jm·x_m (a new array)."""
        W = self.beta[:, None] * self.W0
        W += np.einsum("nm,mk->nk", self.C, self.X)
        return W

    def present(self, m: int, R: int, T: tuple, step, out: np.ndarray) -> None:
        """One inner step of Algorithm 1 (lines 3, 6-12) for basis input ``m``.

        ``step(dots, |x|², R, T)`` is the engine-independent part (winner, error, norm
        update: :meth:`agents.som.gsom.GSOM._step`), returning (win, cos, grid window, table
        window); ``out`` (N,) receives the dot products w_j·x_m; ``T`` = (κh, 1-κh, ...).
        """
        K, G0T, beta, C = self.K, self.G0T, self.beta, self.C
        dots = np.einsum("ij,j->i", C, K[m], out=out)  # w_j·x_m = β_j·w0_j·x_m + Σ_k C_jk·x_k·x_m
        dots += beta * G0T[m]
        win, c, grid, tab = step(dots, K[m, m], R, T)
        s = self.side
        beta.reshape(s, s)[grid] *= T[1][tab]
        Cw = C.reshape(s, s, -1)[grid]
        Cw *= T[1][tab][..., None]
        Cw[..., m] += T[0][tab]

    def norms(self) -> np.ndarray:
        """Exact |w_j|² = β_j²|w0_j|² + 2β_j·C_j·(X·w0_j) + C_j·K·C_jᵀ (a new array)."""
        K, G0, beta, C = self.K, self.G0T, self.beta, self.C
        if self._w0n2 is None:
            self._w0n2 = np.einsum("ij,ij->i", self.W0, self.W0)
        w0 = self._w0n2
        return beta * beta * w0 + 2.0 * beta * np.einsum("ij,ji->i", C, G0) + np.einsum("ij,ij->i", np.einsum("nm,ml->nl", C, K), C)
