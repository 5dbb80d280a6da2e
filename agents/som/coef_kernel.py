"""The "coef" engine's step (:mod:`agents.som.engine_coef`) compiled (numba), the default.

One inner step of Algorithm 1 of Karimpanal & Bouffanais (lines 3, 6-12: the cosine
winner of Eq. 1, the error of Eq. 2, the Gaussian-neighbourhood update of line 9) in
coefficient space, element by element in the order of the numpy code of
:meth:`agents.som.engine_coef.CoefEngine.present` and :meth:`agents.som.gsom.GSOM._step`:
the same IEEE operations on the same operands (no fast-math, no fused multiply-add), so
the same numbers.

* :func:`row_dot`: the one product, w_j·x_m = Σ_k C_jk·K_km, in the summation order of the
  numpy code's ``np.einsum("ij,j->i", C, K[m])`` (not BLAS, so no machine's BLAS kernel
  enters): einsum reduces a contiguous row with the two double lanes of its baseline
  128-bit SIMD (no FMA), each unrolled block of 8 elements taken as the lane pairs 6, 4, 2, 0,
  then the remaining pairs, then lane 0 + lane 1 (the order of
  :func:`agents.sf.kernels.npy_dot`); :func:`products` runs it over four rows at a time.
  ``tests/test_coef_kernel.py`` checks both against ``np.einsum`` on random rows of every
  length class: a numpy build that reduced differently fails there, not silently in a map;
* :func:`winner`: those dots, ``dots += β·G0ᵀ[m]``, ``c_j = dots_j / sqrt(max(|w_j|², tiny))``,
  the first maximum and how many nodes tie with it (ties are drawn by the caller's
  generator, as the numpy code draws them);
* :func:`update`: the winner's error, then over the grid window the norm update
  ``|w'|² = (1-a)²|w|² + 2a(1-a)·w·x + a²|x|²`` and ``β ← (1-a)·β``, ``C ← (1-a)·C``,
  ``C[:, m] += a`` (the three factors from a and 1-a as the numpy code's tables form them);
* :func:`step`: both in one call when no nodes tie (the usual case).

Default: ``GSOM.train`` uses it for the "coef" engine unless the environment variable
``EVOBOT_SOM_KERNEL=0`` is set (:func:`enabled`), which runs the numpy code of
:class:`~agents.som.engine_coef.CoefEngine` instead, the reference a reader follows;
``tests/test_coef_kernel.py`` checks the maps, errors and draws of the two against each other
bit for bit, and the goldens (``tests/golden/``) give the same cells with either.

:func:`run_pass` (the engine ``"coef_compiled"``, chosen by ``GSOMConfig.engine``) runs a whole
pass of draws in one compiled call when every input is in the basis (the knowledge base's
case, M ≤ D/2), returning to Python only for the exact norm refresh: the same :func:`winner`
and :func:`update` per step, and a tie drawn by the map's generator as numpy draws it
(``rng.integers(n)``); ``tests/test_coef_kernel.py`` compares its maps with the numpy code's.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit

__all__ = ["enabled", "row_dot", "products", "winner", "update", "step", "present", "run_pass"]

ENV_VAR = "EVOBOT_SOM_KERNEL"


def enabled() -> bool:
    """Whether the compiled step runs: yes unless ``EVOBOT_SOM_KERNEL=0`` (any other value, or none: yes)."""
    return os.environ.get(ENV_VAR, "").strip() != "0"


@njit(cache=True)
def row_dot(C, j, y):  # pragma: no cover - compiled
    """Σ_k C[j, k]·y[k] in ``np.einsum``'s order for a contiguous row (module docstring)."""
    n = y.shape[0]
    l0 = 0.0
    l1 = 0.0
    i = 0
    while n - i >= 8:
        for blk in (3, 2, 1, 0):
            k = i + 2 * blk
            l0 = C[j, k] * y[k] + l0
            l1 = C[j, k + 1] * y[k + 1] + l1
        i += 8
    while i < n:
        l0 = C[j, i] * y[i] + l0
        if i + 1 < n:
            l1 = C[j, i + 1] * y[i + 1] + l1
        else:
            l1 = 0.0 * 0.0 + l1
        i += 2
    return l0 + l1


@njit(cache=True)
def products(C, y, out):  # pragma: no cover - compiled
    """out = ``np.einsum("ij,j->i", C, y, out=out)``: :func:`row_dot` for each row, four rows at a time.

    Each row keeps its own two lanes and their order (so each sum is :func:`row_dot`'s); only
    the rows are interleaved, for eight independent sums in flight.  einsum adds each sum to
    its zeroed output (0.0 + s).
    """
    N, n = C.shape
    j = 0
    while j + 3 < N:
        a0, a1, b0, b1, c0, c1, d0, d1 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        i = 0
        while n - i >= 8:
            for blk in (3, 2, 1, 0):
                k = i + 2 * blk
                y0, y1 = y[k], y[k + 1]
                a0 = C[j, k] * y0 + a0
                a1 = C[j, k + 1] * y1 + a1
                b0 = C[j + 1, k] * y0 + b0
                b1 = C[j + 1, k + 1] * y1 + b1
                c0 = C[j + 2, k] * y0 + c0
                c1 = C[j + 2, k + 1] * y1 + c1
                d0 = C[j + 3, k] * y0 + d0
                d1 = C[j + 3, k + 1] * y1 + d1
            i += 8
        while n - i >= 2:
            y0, y1 = y[i], y[i + 1]
            a0 = C[j, i] * y0 + a0
            a1 = C[j, i + 1] * y1 + a1
            b0 = C[j + 1, i] * y0 + b0
            b1 = C[j + 1, i + 1] * y1 + b1
            c0 = C[j + 2, i] * y0 + c0
            c1 = C[j + 2, i + 1] * y1 + c1
            d0 = C[j + 3, i] * y0 + d0
            d1 = C[j + 3, i + 1] * y1 + d1
            i += 2
        if i < n:  # an odd last element: lane 1 adds 0·0
            y0 = y[i]
            a0 = C[j, i] * y0 + a0
            b0 = C[j + 1, i] * y0 + b0
            c0 = C[j + 2, i] * y0 + c0
            d0 = C[j + 3, i] * y0 + d0
            a1, b1, c1, d1 = 0.0 * 0.0 + a1, 0.0 * 0.0 + b1, 0.0 * 0.0 + c1, 0.0 * 0.0 + d1
        out[j] = 0.0 + (a0 + a1)
        out[j + 1] = 0.0 + (b0 + b1)
        out[j + 2] = 0.0 + (c0 + c1)
        out[j + 3] = 0.0 + (d0 + d1)
        j += 4
    while j < N:
        out[j] = 0.0 + row_dot(C, j, y)
        j += 1


@njit(cache=True)
def winner(C, Km, dots, beta, G0Tm, n2, nrm, cos, tiny):  # pragma: no cover - compiled
    N = dots.shape[0]
    products(C, Km, dots)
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
def update(win, mval, xn2, R, side, m, e, n2, dots, beta, C, A, B):  # pragma: no cover - compiled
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
            a, b = A[tr, tc], B[tr, tc]
            v = n2[j] * (b * b)  # the numpy code's tables (1-a)², 2a(1-a) = (2·a)·(1-a), a²
            v = v + ((2.0 * a) * b) * dots[j]
            n2[j] = v + (a * a) * xn2
            beta[j] = beta[j] * b
            for k in range(M):
                C[j, k] = C[j, k] * b
            C[j, m] = C[j, m] + a
    return c


@njit(cache=True)
def step(C, Km, dots, beta, G0Tm, n2, nrm, cos, tiny, xn2, R, side, m, e, A, B):  # pragma: no cover - compiled
    """:func:`winner`, then :func:`update` unless nodes tie (the caller draws among them and updates)."""
    win, ties = winner(C, Km, dots, beta, G0Tm, n2, nrm, cos, tiny)
    if ties <= 1:
        update(win, cos[win], xn2, R, side, m, e, n2, dots, beta, C, A, B)
    return win, ties


def present(som, eng, m: int, R: int, A: np.ndarray, B: np.ndarray) -> None:
    """:meth:`CoefEngine.present` with ``som._step`` for basis input ``m``, compiled (same numbers).

    ``A``, ``B``: a = κ·h and 1 - a over the grid offsets (:meth:`agents.som.gsom.GSOM._window`).
    """
    dots, cos, xn2 = som._dots, som._cos, eng.K[m, m]
    win, ties = step(eng.C, eng.K[m], dots, eng.beta, eng.G0T[m], som._n2, som._nrm, cos, 1e-300, xn2, R,
                     som._side, m, som._e, A, B)
    if ties > 1:  # ties at random, the numpy code's draw
        mval = cos[win]
        tied = np.flatnonzero(cos == mval)
        win = int(tied[som.rng.integers(tied.size)])
        update(win, mval, xn2, R, som._side, m, som._e, som._n2, dots, eng.beta, eng.C, A, B)


@njit(cache=True)
def _run(C, K, beta, G0T, n2, nrm, cos, dots, e, col, picks, pos, side, R, A, B, since, every, rng,
         tiny):  # pragma: no cover - compiled
    """:func:`present` for ``picks[pos:]`` until the pass ends or a norm refresh is due; returns (pos, since)."""
    N = C.shape[0]
    while pos < picks.shape[0]:
        m = col[picks[pos]]
        win, ties = winner(C, K[m], dots, beta, G0T[m], n2, nrm, cos, tiny)
        mval = cos[win]
        if ties > 1:  # ties at random: tied[rng.integers(tied.size)], the numpy code's draw
            k = rng.integers(0, ties)
            for j in range(N):
                if cos[j] == mval:
                    if k == 0:
                        win = j
                        break
                    k -= 1
        update(win, mval, K[m, m], R, side, m, e, n2, dots, beta, C, A, B)
        pos += 1
        since += 1
        if since >= every:
            break
    return pos, since


def run_pass(steps, picks, R: int, A: np.ndarray, B: np.ndarray, every: int) -> None:
    """One pass of the "coef" engine's steps (``steps``: the GSOM's coefficient-space steps) over ``picks``, compiled.

    The same numbers as :meth:`CoefEngine.present` with :meth:`GSOM._step` and the exact norm
    refresh every ``every`` updates (``steps.since`` counts them across passes); ``A``, ``B``: a = κ·h
    and 1 - a over the grid offsets (:meth:`agents.som.gsom.GSOM._window`).
    """
    som = steps.som
    eng = som._coef
    picks = np.ascontiguousarray(picks, dtype=np.int64)
    pos = 0
    while pos < picks.shape[0]:
        pos, steps.since = _run(eng.C, eng.K, eng.beta, eng.G0T, som._n2, som._nrm, som._cos, som._dots, som._e,
                                steps.col, picks, pos, som._side, R, A, B, steps.since, every, som.rng, 1e-300)
        if steps.since >= every:
            som._refresh_norms()
            steps.since = 0
