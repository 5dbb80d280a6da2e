"""How each engine carries out lines 3 and 6-12 of Algorithm 1 (winner, neighbourhood update, e): one ``run`` call.

:meth:`agents.som.gsom.GSOM.train` reads Algorithm 1 top to bottom and hands every pass's picks to
one of these, chosen by ``GSOMConfig.engine`` (:data:`ENGINE_STEPS`):

* ``"direct"``: the node weights themselves, w_j -= κ·h_j·(w_j - x) in place;
* ``"coef"``: coefficient space over a basis of inputs (:mod:`agents.som.engine_coef`), its step
  compiled unless ``EVOBOT_SOM_KERNEL=0`` (:mod:`agents.som.coef_kernel`, the same numbers);
* ``"coef_compiled"``: "coef" with whole passes in one compiled call (:func:`agents.som.coef_kernel.run_pass`);
* ``"span"``: inside the span of the inputs (:mod:`agents.som.engine_span`).

Every engine keeps the exact norm refresh every ``REFRESH`` updates (coef: at least every M).
"""

from __future__ import annotations

import numpy as np

from agents.som import coef_kernel
from agents.som.engine_coef import CoefEngine
from agents.som.engine_span import SpanEngine

__all__ = ["ENGINE_STEPS", "REFRESH"]

REFRESH = 128  # exact norm refresh every this many updates (coef engine: at least every M)
_BLOCK = 32  # coefficient basis = the next _BLOCK draws when the input set is large


class _DirectSteps:
    """Lines 3, 6-12 on the node weights themselves (w_j -= κ·h_j·(w_j - x) in place)."""

    def __init__(self, som, X: np.ndarray, xn2: np.ndarray):
        self.som, self.X, self.xn2, self.since = som, X, xn2, 0

    def run(self, picks: np.ndarray, start: int, count: int, sigma: float, kappa: float) -> None:
        som = self.som
        R, T = som._tables(sigma, kappa)
        for m in picks[start: start + count].tolist():
            som._present(self.X[m], self.xn2[m], R, T)
            self.tick()

    def tick(self) -> None:
        """Count one update; refresh the node norms exactly every REFRESH (coef: at least every M)."""
        self.since += 1
        coef = self.som._coef
        if self.since >= (REFRESH if coef is None else max(REFRESH, coef.X.shape[0])):
            self.som._refresh_norms()
            self.since = 0


class _CoefSteps(_DirectSteps):
    """Lines 3, 6-12 in coefficient space over a basis of inputs (:mod:`agents.som.engine_coef`); compiled: "coef_compiled"."""

    def __init__(self, som, X: np.ndarray, xn2: np.ndarray, compiled: bool = False):
        super().__init__(som, X, xn2)
        M, D = X.shape
        self.col, self.kernel, self.compiled = np.full(M, -1, dtype=np.int64), coef_kernel.enabled(), compiled
        if M <= D // 2:
            self.start_basis(np.arange(M))  # basis = all inputs; else blocks of upcoming draws

    def start_basis(self, idx: np.ndarray) -> None:
        """Coefficient space spanned by the inputs X[idx]."""
        som, X = self.som, self.X
        som._materialise()
        self.col.fill(-1)
        u = np.unique(idx)
        self.col[u] = np.arange(u.size)
        som._coef = CoefEngine(som._W, X[u], np.einsum("ik,jk->ij", X[u], X[u]))

    def run(self, picks: np.ndarray, start: int, count: int, sigma: float, kappa: float) -> None:
        som, col = self.som, self.col
        if self.compiled and (col >= 0).all():
            R, A, B = som._window(sigma, kappa)
            return coef_kernel.run_pass(self, picks[start: start + count], R, A, B, max(REFRESH, som._coef.X.shape[0]))
        if self.kernel:
            R, A, B = som._window(sigma, kappa)  # a = κh and 1-a; the kernel forms the other factors
        else:
            R, T = som._tables(sigma, kappa)
        for pos, m in enumerate(picks[start: start + count].tolist(), start):
            if col[m] < 0:
                self.start_basis(picks[pos: pos + _BLOCK])
            if self.kernel:
                coef_kernel.present(som, som._coef, int(col[m]), R, A, B)
            else:
                som._coef.present(int(col[m]), R, T, som._step, som._dots)
            self.tick()


class _SpanSteps:
    """Lines 3, 6-12 inside the span of the inputs (:mod:`agents.som.engine_span`)."""

    def __init__(self, som, X: np.ndarray, xn2: np.ndarray):
        self.som = som
        som._span = SpanEngine(som._W, X, som.config.h_cutoff)

    def run(self, picks: np.ndarray, start: int, count: int, sigma: float, kappa: float) -> None:
        som = self.som
        som._span.run(picks[start: start + count].tolist(), sigma, kappa, som._e, som.rng)


ENGINE_STEPS = {"direct": _DirectSteps, "coef": _CoefSteps, "span": _SpanSteps, "coef_compiled": lambda *a: _CoefSteps(*a, compiled=True)}
