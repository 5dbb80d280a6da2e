"""The "coef" engine's step (:mod:`agents.som.engine_coef`) as two compiled (numba) calls, opt-in.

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

Opt-in: ``GSOM.train`` uses it for the "coef" engine when the environment variable
``EVOBOT_SOM_KERNEL=1`` is set (:func:`enabled`); ``tests/test_coef_kernel.py`` checks the
maps, errors and draws against the numpy code bit for bit.

:func:`run_pass` (the engine ``"coef_compiled"``, chosen by ``GSOMConfig.engine``) runs a whole
pass of draws in one compiled call when every input is in the basis (the knowledge base's
case, M ≤ D/2), returning to Python only for the exact norm refresh: there the product
w_j·x_m is summed as ``np.einsum("ij,j->i")`` sums it (:func:`_lane_dot`: two lanes, blocks
of eight taken as positions 6, 4, 2, 0 and 7, 5, 3, 1, the tail in pairs, then lane 0 + lane
1; ``tests/test_coef_kernel.py`` compares it with ``np.einsum`` and the maps with the numpy
code's), and a tie is drawn by the map's generator as numpy draws it (``rng.integers(n)``).
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit

__all__ = ["enabled", "winner", "update", "present", "run_pass"]

ENV_VAR = "EVOBOT_SOM_KERNEL"


def enabled() -> bool:
    """Whether the compiled step is switched on (``EVOBOT_SOM_KERNEL=1``)."""
    return os.environ.get(ENV_VAR, "") == "1"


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


@njit(cache=True)
def _lane_dot(x, y):
    """Σ_i x_i y_i in numpy einsum's order for a contiguous product (module docstring)."""
    n = x.shape[0]
    l0 = 0.0
    l1 = 0.0
    i = 0
    while n - i >= 8:
        for o in (6, 4, 2, 0):
            l0 = x[i + o] * y[i + o] + l0
            l1 = x[i + o + 1] * y[i + o + 1] + l1
        i += 8
    while i < n:
        l0 = x[i] * y[i] + l0
        if i + 1 < n:
            l1 = x[i + 1] * y[i + 1] + l1
        else:
            l1 = 0.0 * 0.0 + l1
        i += 2
    return l0 + l1


@njit(cache=True)
def _dots(C, y, out):  # pragma: no cover - compiled
    """out_j = :func:`_lane_dot` (C[j], y) for every row, four rows interleaved (each row's order is unchanged)."""
    N, n = C.shape
    j = 0
    while j + 4 <= N:
        a0 = a1 = a2 = a3 = 0.0
        b0 = b1 = b2 = b3 = 0.0
        i = 0
        while n - i >= 8:
            for o in (6, 4, 2, 0):
                k = i + o
                yk, yl = y[k], y[k + 1]
                a0 = C[j, k] * yk + a0
                b0 = C[j, k + 1] * yl + b0
                a1 = C[j + 1, k] * yk + a1
                b1 = C[j + 1, k + 1] * yl + b1
                a2 = C[j + 2, k] * yk + a2
                b2 = C[j + 2, k + 1] * yl + b2
                a3 = C[j + 3, k] * yk + a3
                b3 = C[j + 3, k + 1] * yl + b3
            i += 8
        while i < n:
            yk = y[i]
            a0 = C[j, i] * yk + a0
            a1 = C[j + 1, i] * yk + a1
            a2 = C[j + 2, i] * yk + a2
            a3 = C[j + 3, i] * yk + a3
            if i + 1 < n:
                yl = y[i + 1]
                b0 = C[j, i + 1] * yl + b0
                b1 = C[j + 1, i + 1] * yl + b1
                b2 = C[j + 2, i + 1] * yl + b2
                b3 = C[j + 3, i + 1] * yl + b3
            else:
                b0 = 0.0 * 0.0 + b0
                b1 = 0.0 * 0.0 + b1
                b2 = 0.0 * 0.0 + b2
                b3 = 0.0 * 0.0 + b3
            i += 2
        out[j], out[j + 1], out[j + 2], out[j + 3] = a0 + b0, a1 + b1, a2 + b2, a3 + b3
        j += 4
    while j < N:
        out[j] = _lane_dot(C[j], y)
        j += 1


@njit(cache=True)
def _run(C, K, beta, G0T, n2, nrm, cos, dots, e, col, picks, pos, side, R, A, B, B2, AB2, A2, since, every, rng,
         tiny):  # pragma: no cover - compiled
    """:func:`present` for ``picks[pos:]`` until the pass ends or a norm refresh is due; returns (pos, since)."""
    N = C.shape[0]
    while pos < picks.shape[0]:
        m = col[picks[pos]]
        _dots(C, K[m], dots)  # w_j·x_m = Σ_k C_jk·K_km (einsum's order)
        win, ties = winner(dots, beta, G0T[m], n2, nrm, cos, tiny)
        mval = cos[win]
        if ties > 1:  # ties at random: tied[rng.integers(tied.size)], the numpy code's draw
            k = rng.integers(0, ties)
            for j in range(N):
                if cos[j] == mval:
                    if k == 0:
                        win = j
                        break
                    k -= 1
        update(win, mval, K[m, m], R, side, m, e, n2, dots, beta, C, A, B, B2, AB2, A2)
        pos += 1
        since += 1
        if since >= every:
            break
    return pos, since


def run_pass(steps, picks, R: int, T: tuple, every: int) -> None:
    """One pass of the "coef" engine's steps (``steps``: the GSOM's coefficient-space steps) over ``picks``, compiled.

    The same numbers as :meth:`CoefEngine.present` with :meth:`GSOM._step` and the exact norm
    refresh every ``every`` updates (``steps.since`` counts them across passes).
    """
    som = steps.som
    eng = som._coef
    picks = np.ascontiguousarray(picks, dtype=np.int64)
    pos = 0
    while pos < picks.shape[0]:
        pos, steps.since = _run(eng.C, eng.K, eng.beta, eng.G0T, som._n2, som._nrm, som._cos, som._dots, som._e,
                                steps.col, picks, pos, som._side, R, *T, steps.since, every, som.rng, 1e-300)
        if steps.since >= every:
            som._refresh_norms()
            steps.since = 0
