"""Cosine similarity between value-function weight vectors (Eq. 1 of the paper).

    c(w1, w2) = w1 . w2 / (|w1| |w2|)

The paper defines it for non-zero vectors only.  Convention here: if either vector has
zero norm the similarity is **0.0** (a zero vector carries no direction, so it is treated
as orthogonal to everything; it is then never preferred over a node with positive
similarity, and ``1 - c = 1`` counts as a full quantisation error in Eq. 2).
Results are clipped to [-1, 1] so rounding never leaves the bound.  A vector so small that
its squared norm underflows (|w| < ~1e-150; found by the property tests) is first scaled by
its largest magnitude, so its cosine is that of its direction like any other vector's;
vectors of ordinary size take the plain formula, bit for bit.
"""

from __future__ import annotations

import numpy as np

_TINY_NORM = 1e-150  # below this, |w|² is near or in the subnormal range: rescale first

__all__ = ["cosine", "cosine_to_rows", "row_norms"]


def cosine(w1: np.ndarray, w2: np.ndarray) -> float:
    """Eq. 1: cosine similarity of two vectors of the same length (0.0 if either is zero)."""
    a = np.ravel(np.asarray(w1, dtype=np.float64))
    b = np.ravel(np.asarray(w2, dtype=np.float64))
    if a.shape != b.shape:
        raise ValueError(f"cosine: shapes differ {a.shape} vs {b.shape}")
    na = float(np.sqrt(a @ a))
    nb = float(np.sqrt(b @ b))
    if na < _TINY_NORM or nb < _TINY_NORM:
        sa, sb = float(np.abs(a).max(initial=0.0)), float(np.abs(b).max(initial=0.0))
        if sa == 0.0 or sb == 0.0:
            return 0.0
        a, b = a / sa, b / sb
        na, nb = float(np.sqrt(a @ a)), float(np.sqrt(b @ b))
    if na == 0.0 or nb == 0.0:
        return 0.0
    return float(min(1.0, max(-1.0, (a @ b) / (na * nb))))


def row_norms(W: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of a 2-D array (cache these for repeated winner searches)."""
    W = np.asarray(W, dtype=np.float64)
    return np.sqrt(np.einsum("ij,ij->i", W, W))


def _rescale_tiny(M: np.ndarray, norms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows whose norm is below ``_TINY_NORM`` (but not zero) divided by their largest magnitude."""
    tiny = norms < _TINY_NORM
    if not tiny.any():
        return M, norms
    M, norms = M.copy(), norms.copy()
    scale = np.abs(M[tiny]).max(axis=1)
    ok = scale > 0.0
    idx = np.flatnonzero(tiny)[ok]
    M[idx] /= scale[ok][:, None]
    norms[idx] = np.sqrt(np.einsum("ij,ij->i", M[idx], M[idx]))
    norms[np.flatnonzero(tiny)[~ok]] = 0.0
    return M, norms


def cosine_to_rows(W: np.ndarray, x: np.ndarray, W_norms: np.ndarray | None = None) -> np.ndarray:
    """Eq. 1 between every row of ``W`` (N, D) and ``x`` (D,) or each row of ``x`` (B, D).

    Returns shape (N,) for a single ``x`` and (B, N) for a batch.  Zero-norm rows or inputs
    give 0.0.  ``W_norms`` may be passed to avoid recomputing the row norms.
    """
    W = np.asarray(W, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if W_norms is None:
        W_norms = row_norms(W)
    W, W_norms = _rescale_tiny(W, np.asarray(W_norms, dtype=np.float64))
    single = x.ndim == 1
    X = x[None, :] if single else x
    X, x_norms = _rescale_tiny(X, np.sqrt(np.einsum("ij,ij->i", X, X)))
    dots = X @ W.T  # (B, N)
    denom = x_norms[:, None] * W_norms[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(denom > 0.0, dots / np.where(denom > 0.0, denom, 1.0), 0.0)
    np.clip(c, -1.0, 1.0, out=c)
    return c[0] if single else c
