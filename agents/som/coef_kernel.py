"""The "coef" engine's step (:mod:`agents.som.engine_coef`) as two compiled (numba) calls, the default.

One inner step of Algorithm 1 of Karimpanal & Bouffanais (lines 3, 6-12: the cosine
winner of Eq. 1, the error of Eq. 2, the Gaussian-neighbourhood update of line 9) in
coefficient space, element by element in the order of the numpy code of
:meth:`agents.som.engine_coef.CoefEngine.present` and :meth:`agents.som.gsom.GSOM._step`:
the same IEEE operations on the same operands (no fast-math, no fused multiply-add), so
the same numbers.  The one product, w_j·x_m = Σ_k C_jk·K_km, stays ``np.einsum``: its
summation order is numpy's, and a compiled sum in another order would change the map.

* :func:`winner`: ``dots += β·G0ᵀ[m]``, ``c_j = dots_j / sqrt(max(|w_j|², tiny))``, the
  first maximum and how many nodes tie with it (ties are drawn by the caller's
  generator, as the numpy code draws them);
* :func:`update`: the winner's error, then over the grid window the norm update
  ``|w'|² = (1-a)²|w|² + 2a(1-a)·w·x + a²|x|²`` and ``β ← (1-a)·β``, ``C ← (1-a)·C``,
  ``C[:, m] += a``.

Default: ``GSOM.train`` uses it for the "coef" engine unless the environment variable
``EVOBOT_SOM_KERNEL=0`` is set (:func:`enabled`), which runs the numpy code of
:class:`~agents.som.engine_coef.CoefEngine` instead, the reference a reader follows;
``tests/test_coef_kernel.py`` checks the maps, errors and draws of the two against each other
bit for bit, and the goldens (``tests/golden/``) give the same cells with either.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit

__all__ = ["enabled", "winner", "update", "present"]

ENV_VAR = "EVOBOT_SOM_KERNEL"


def enabled() -> bool:
    """Whether the compiled step runs: yes unless ``EVOBOT_SOM_KERNEL=0`` (any other value, or none: yes)."""
    return os.environ.get(ENV_VAR, "").strip() != "0"


@njit(cache=True)
def winner(dots, beta, G0Tm, n2, nrm, cos, tiny):  # pragma: no cover - compiled
    N = dots.shape[0]
    for j in range(N):
        dots[j] = dots[j] + beta[j] * G0Tm[j]
    best, win = 0.0, -1
    for j in range(N):
        v = n2[j]
        v = tiny if not (v >= tiny) and not math.isnan(v) else v  # np.maximum: NaN propagates
        nrm[j] = math.sqrt(v)
        cos[j] = dots[j] / nrm[j]
    for j in range(N):  # np.argmax: the first maximum, the first NaN if any
        c = cos[j]
        if math.isnan(c):
            win = j
            break
        if win < 0 or c > best:
            best, win = c, j
    m = cos[win]
    ties = 0
    for j in range(N):
        if cos[j] == m:
            ties += 1
    return win, ties


@njit(cache=True)
def update(win, mval, xn2, R, side, m, e, n2, dots, beta, C, A, B, B2, AB2, A2):  # pragma: no cover
    if xn2 > 0:
        q = mval / math.sqrt(xn2)
        q = q if q > -1.0 else -1.0  # max(-1.0, q)
        c = q if q < 1.0 else 1.0  # min(1.0, q)
    else:
        c = 0.0
    e[win] = e[win] + (1.0 - c)
    rw, cw = win // side, win % side
    r0, c0 = max(0, rw - R), max(0, cw - R)
    r1, c1 = min(side, rw + R + 1), min(side, cw + R + 1)
    tr0, tc0 = side - 1 - rw, side - 1 - cw
    M = C.shape[1]
    for r in range(r0, r1):
        for cc in range(c0, c1):
            j = r * side + cc
            tr, tc = tr0 + r, tc0 + cc
            v = n2[j] * B2[tr, tc]
            v = v + AB2[tr, tc] * dots[j]
            n2[j] = v + A2[tr, tc] * xn2
            b = B[tr, tc]
            beta[j] = beta[j] * b
            for k in range(M):
                C[j, k] = C[j, k] * b
            C[j, m] = C[j, m] + A[tr, tc]
    return c


def present(som, eng, m: int, R: int, T: tuple) -> None:
    """:meth:`CoefEngine.present` with ``som._step`` for basis input ``m``, compiled (same numbers)."""
    dots = np.einsum("ij,j->i", eng.C, eng.K[m], out=som._dots)
    win, ties = winner(dots, eng.beta, eng.G0T[m], som._n2, som._nrm, som._cos, 1e-300)
    cos = som._cos
    mval = cos[win]
    if ties > 1:  # ties at random, the numpy code's draw
        tied = np.flatnonzero(cos == mval)
        win = int(tied[som.rng.integers(tied.size)])
    update(win, mval, eng.K[m, m], R, som._side, m, som._e, som._n2, dots, eng.beta, eng.C, *T)
