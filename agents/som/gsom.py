"""The growing self-organising map of Section 3.1 (Algorithm 1, Eqs. 1-3, Section 3.1.1).

Algorithm 1, as implemented by :meth:`GSOM.train` (line numbers of the printed algorithm)::

    for i = 0 .. N_iter-1:                             line 1 (0-based, authors: n-1)
        σ = σ0·exp(-i/τ1);  κ = κ0·exp(-i/τ2)          lines 4-5
        for each of the M draws x (with replacement):  line 2
            win = argmax_j c(x, w_j)     (Eq. 1)       line 3, ties at random (rng)
            e[win] += 1 - c(x, w_win)    (Eq. 2)       line 12, pre-update cosine (authors)
            h_j = exp(-d_j²/(2σ²)),  w_j += κ·h_j·(x - w_j)      lines 6-10
        E_i = Σ e;  grow if (E_i - E_{i-1})/N > G_T    (Eq. 3)   lines 13-17

Choices and corrections (tie-breaker: the authors' MATLAB ``GSOM_add_new.m``)
-----------------------------------------------------------------------------
* ``schedule="pass"`` (default, authors): iteration i is one pass of M random draws
  (``rng.integers(0, M, size=M)`` at its start); σ, κ follow the pass index, growth is
  checked once per pass.  ``"sample"`` (paper-literal): one draw per iteration (all
  N_iter drawn at the start), growth checked every iteration.  Ties use the same rng.
* κ0=0.1, τ2=1000: the printed τ2=0.1 is a typo (κ would vanish after one iteration);
  τ1 = 1000/ln 50 ≈ 255.6, so σ decays from σ0=50 to 1 over 1000 iterations.
* Line 9's ``κ·h·‖x - w_j‖`` is the vector difference x - w_j; line 8's
  ``exp(-d/2σ²)`` is the Gaussian exp(-d²/2σ²) of the authors (d: Euclidean grid distance).
* e is zero at the start of every :meth:`train` call and cumulative within it (never
  reset per pass).  Eq. 3: E_{i-1} sums the N nodes *before* the growth at check i-1
  and E_i all current nodes, so new error entries count at the next check (what
  Section 3.1.1 analyses); the denominator is the node count during iteration i.
* Growth: a column east and a row south, N' = (√N+1)²; a new node = mean of its
  *existing* 8-neighbours (``neighbour_indices.m``; the new corner's is the old
  corner); new error entries = mean of the old e (paper) or 0 (``new_error="zero"``,
  authors).  Caveat: with cumulative e, "mean" re-triggers growth while ē > e_a_max(N)
  (Section 3.1.1), so maps can grow every pass (20 inputs in 4 groups: 41×41 with
  "mean", 7×7 with "zero"); ``max_nodes`` caps growth and cap hits are logged.
  **Default: "zero"** — what the authors ran (their code is the tie-breaker); the
  paper's "mean" is the option, and the 2D study reports both.
* Cut-off: h < ``h_cutoff`` (1e-6) counts as 0 and only the grid box of radius
  ⌊σ·√(2 ln(1/h_cutoff))⌋ around the winner is touched (σ0=50: it pays late in training).
  Once σ² underflows (σ ≲ 5e-155: a tiny σ0 or τ1, or N_iter ≳ 96,000 with the default
  τ1) h is its limit σ → 0, 1 at the winner and 0 elsewhere, instead of a division by 0.

Grid layout: nodes are stored row-major on a side×side grid, node k ↔ (row, col) =
divmod(k, side); row 0 is north, column 0 is west.  The authors' MATLAB index is
column-major (k ↔ (k mod side, k div side)), i.e. the transposed picture; growth adds
a row and a column symmetrically, so both layouts give the same map up to transposition.

Speed (both engines give the same map up to rounding; near-ties may resolve differently):
``"direct"`` updates w in place (w_j -= κh_j(w_j - x) via a preallocated buffer, an exact
no-op where h = 0), norms updated in O(N) from the winner-search dot products (exact
refresh every 128 steps).  ``"coef"`` (:mod:`agents.som.engine_coef`): the nodes as
w_j = β_j·w0_j + Σ_m C_jm·x_m over a basis of inputs, O(N·M) per step; its step runs
compiled (:mod:`agents.som.coef_kernel`, the same numbers as the numpy code, which
``EVOBOT_SOM_KERNEL=0`` selects).  ``"coef_compiled"``: "coef" with whole passes compiled
(:func:`agents.som.coef_kernel.run_pass`), bit for bit.  Per-step products use ``np.einsum`` (a fixed summation order, so the map does not depend on the
machine's BLAS kernel; threaded BLAS is also slower on products this small).  On 64 nodes × 4015
dimensions, 65 inputs, 1000 passes "coef" is about 20× faster than "direct" (``evobot-sim bench som``).  ``"span"`` (:mod:`agents.som.engine_span`, opt-in through
``GSOMConfig.engine``): coefficients over [initial nodes; inputs] with the node·input
products kept up to date, one small matrix product per step; for small maps with few
inputs (the knowledge base's 4-16 nodes: ≈ 0.45-0.5× the "coef" time, ``evobot-sim bench
kb``); its cost grows as N²·(N+2M) per step, so "auto" never picks it.  Figure 6 uses it;
the other studies keep "auto", so their numbers stay those already reported.
"""

from __future__ import annotations

import math
import time

import numpy as np
from tqdm import tqdm

from agents.som.growth_analysis import de_a_max_dN, e_a_max, square_growth  # noqa: F401  (re-exported)
from agents.som.engine_coef import CoefEngine
from agents.som.config import ENGINES, GSOMConfig, TrainLog
from agents.som.grid import grow_square_rows  # noqa: F401  (re-exported)
from agents.som.engine_span import gaussian_profile
from agents.som.engine_steps import ENGINE_STEPS
from agents.similarity import cosine_to_rows, row_norms

__all__ = ["GSOMConfig", "TrainLog", "GSOM", "ENGINES", "grow_square_rows", "e_a_max", "de_a_max_dN", "square_growth"]

_TINY = 1e-300


class GSOM:
    """A square growing SOM with cosine winners (Algorithm 1).

    Parameters
    ----------
    nodes : array (N, D)
        Initial node weights, N a perfect square, row-major grid order.
    config : GSOMConfig
    rng : numpy Generator, int or None
        Source of all randomness (draws, ties).
    errors : array (N,), optional
        The error vector e to report (training restarts it at zero).
    """

    def __init__(self, nodes: np.ndarray, config: GSOMConfig | None = None, rng=None, errors=None):
        W = np.array(nodes, dtype=np.float64, order="C")
        side = math.isqrt(W.shape[0]) if W.ndim == 2 else 0
        if W.ndim != 2 or side < 1 or side * side != W.shape[0] or W.shape[1] < 1:
            raise ValueError(f"nodes must have shape (side², D), got {W.shape}")
        if not np.isfinite(W).all():
            raise ValueError("nodes contain non-finite values")
        self.config = config or GSOMConfig()
        self.rng = np.random.default_rng(rng)
        self._set_nodes(W)
        self._e = np.zeros(W.shape[0]) if errors is None else np.array(errors, dtype=np.float64).reshape(W.shape[0])

    @classmethod
    def random(cls, dim: int, config: GSOMConfig | None = None, rng=None) -> "GSOM":
        """A fresh map of ``config.initial_nodes`` nodes drawn uniform in [0, 1) (authors)."""
        config = config or GSOMConfig()
        rng = np.random.default_rng(rng)
        return cls(rng.random((config.initial_nodes, int(dim))), config, rng)

    # ------------------------------------------------------------------ state
    def _set_nodes(self, W: np.ndarray) -> None:
        self._W, self._side = W, math.isqrt(W.shape[0])
        self._n2 = np.einsum("ij,ij->i", W, W)
        N = W.shape[0]
        self._dots, self._nrm, self._cos = np.empty(N), np.empty(N), np.empty(N)
        self._buf = None  # allocated lazily by the direct engine
        self._coef = None  # a CoefEngine while "coef" trains (self._W is then its W0)
        self._span = None  # a SpanEngine while "span" trains (self._W is then stale)

    @property
    def nodes(self) -> np.ndarray:
        """Node weights (N, D), read-only view."""
        self._materialise()
        v = self._W.view()
        v.flags.writeable = False
        return v

    @property
    def node_norms(self) -> np.ndarray:
        return row_norms(self.nodes)

    @property
    def errors(self) -> np.ndarray:
        """Cumulative error e of each node (Eq. 2) after the last training."""
        return self._e.copy()

    side = property(lambda self: self._side, doc="Grid side √N.")
    n_nodes = property(lambda self: self._side * self._side, doc="N.")
    dim = property(lambda self: self._W.shape[1], doc="D.")

    def grid_position(self, k: int) -> tuple[int, int]:
        """(row, col) of node ``k`` (row-major)."""
        return divmod(int(k), self._side)

    def node_index(self, row: int, col: int) -> int:
        return int(row) * self._side + int(col)

    def winner(self, x: np.ndarray) -> tuple[int, float]:
        """Eq. 1 winner of ``x`` (lowest index on ties) and its cosine."""
        c = cosine_to_rows(self.nodes, np.ravel(x))
        k = int(c.argmax())
        return k, float(c[k])

    # ------------------------------------------------------------------ one step
    def _tables(self, sigma: float, kappa: float):
        """Window radius R and, over grid offsets (2s-1)², a = κ·h, 1-a, (1-a)², 2a(1-a), a²."""
        R, A, B = self._window(sigma, kappa)
        return R, (A, B, B * B, 2.0 * A * B, A * A)

    def _window(self, sigma: float, kappa: float):
        """Window radius R and, over grid offsets (2s-1)², a = κ·h and 1-a.

        h = exp(-d²/2σ²) = exp(-Δr²/2σ²)·exp(-Δc²/2σ²) (separable); h < h_cutoff ⇒ h = 0.
        Once σ² underflows h is 1 at the winner and 0 elsewhere (:func:`gaussian_profile`).
        """
        s, cut = self._side, self.config.h_cutoff
        k = np.arange(1 - s, s, dtype=np.float64)
        g = gaussian_profile(k, sigma)
        H = np.multiply.outer(g, g)
        R = s - 1
        if cut > 0.0:
            H[H < cut] = 0.0
            r = sigma * math.sqrt(2.0 * math.log(1.0 / cut)) + 1e-9
            if r < R:  # not if r is inf or NaN (huge σ, subnormal cut-off): whole grid, h < cut is 0 anyway
                R = int(r)
        A = H * kappa
        return R, A, 1.0 - A

    def _step(self, dots: np.ndarray, xn2: float, R: int, T: tuple):
        """Winner (Eq. 1), error (Eq. 2), norm update; returns (win, cos, grid window, table window)."""
        np.maximum(self._n2, _TINY, out=self._nrm)
        np.sqrt(self._nrm, out=self._nrm)
        cos = np.divide(dots, self._nrm, out=self._cos)  # c(x, w_j)·|x|
        win = int(cos.argmax())
        m = cos[win]
        if np.count_nonzero(cos == m) > 1:  # ties at random (authors: randi)
            tied = np.flatnonzero(cos == m)
            win = int(tied[self.rng.integers(tied.size)])
        c = min(1.0, max(-1.0, m / math.sqrt(xn2))) if xn2 > 0 else 0.0
        self._e[win] += 1.0 - c  # Eq. 2
        s = self._side
        rw, cw = divmod(win, s)
        r0, c0 = max(0, rw - R), max(0, cw - R)
        r1, c1 = min(s, rw + R + 1), min(s, cw + R + 1)
        grid = (slice(r0, r1), slice(c0, c1))
        tab = (slice(s - 1 - rw + r0, s - 1 - rw + r1), slice(s - 1 - cw + c0, s - 1 - cw + c1))
        # |w'|² = (1-a)²|w|² + 2a(1-a)·w·x + a²|x|² for w' = (1-a)·w + a·x (dots are pre-update)
        n2 = self._n2.reshape(s, s)[grid]
        n2 *= T[2][tab]
        n2 += T[3][tab] * dots.reshape(s, s)[grid]
        n2 += T[4][tab] * xn2
        return win, c, grid, tab

    def present(self, x: np.ndarray, sigma: float, kappa: float) -> tuple[int, float]:
        """One inner step of Algorithm 1 (lines 3, 6-12) for input ``x``: (winner, cosine)."""
        self._materialise()
        x = np.ascontiguousarray(x, dtype=np.float64).ravel()
        if x.shape != (self.dim,):
            raise ValueError(f"x must have {self.dim} elements, got {x.size}")
        R, T = self._tables(sigma, kappa)
        return self._present(x, float(np.einsum("i,i->", x, x)), R, T)

    def _present(self, x: np.ndarray, xn2: float, R: int, T: tuple) -> tuple[int, float]:
        if self._buf is None:
            self._buf = np.empty_like(self._W)
        dots = np.einsum("ij,j->i", self._W, x, out=self._dots)
        win, c, grid, tab = self._step(dots, xn2, R, T)
        s, D = self._side, self._W.shape[1]
        a = T[0][tab]
        Ww, buf = self._W.reshape(s, s, D)[grid], self._buf.reshape(s, s, D)[: a.shape[0], : a.shape[1]]
        np.subtract(Ww, x, out=buf)  # w_j -= κ·h·(w_j - x): exactly unchanged where h = 0
        buf *= a[..., None]
        Ww -= buf
        return win, c

    # ------------------------------------------------------------------ engine state
    def _materialise(self) -> None:
        """Leave coefficient space (coef engine: W = β·W0 + C·X; span engine: W = C·b)."""
        if self._span is not None:
            self._set_nodes(self._span.weights())
            return
        if self._coef is None:
            return
        self._W, self._buf, self._coef = self._coef.weights(), None, None

    def _refresh_norms(self) -> None:
        if self._coef is None:
            np.einsum("ij,ij->i", self._W, self._W, out=self._n2)
            return
        self._n2[:] = self._coef.norms()

    # ------------------------------------------------------------------ growth
    def can_grow(self) -> bool:
        cap = self.config.max_nodes
        return cap is None or (self._side + 1) ** 2 <= cap

    def grow(self) -> bool:
        """Square growth (Section 3.1): new column east, new row south.  False if capped."""
        if not self.can_grow():
            return False
        s = self._side
        e_old = self._e.reshape(s, s)
        fill = e_old.mean() if self.config.new_error == "mean" else 0.0
        e_new = np.full((s + 1, s + 1), fill)
        e_new[:s, :s] = e_old
        if self._span is not None:  # the span engine grows its coefficient rows (same rule)
            self._span.grow()
            self._side = s + 1
        else:
            coef = self._coef
            self._materialise()  # growth acts on the real weights
            self._set_nodes(grow_square_rows(self._W, s))
            if coef is not None:  # the coef engine restarts over the same basis
                self._coef = CoefEngine(self._W, coef.X, coef.K)
        self._e = e_new.ravel()
        return True

    # ------------------------------------------------------------------ Algorithm 1
    @staticmethod
    def auto_engine(M: int, D: int) -> str:
        """Engine used by ``train(engine="auto")`` for M inputs of length D."""
        return "coef" if D >= 64 or M <= D // 2 else "direct"

    def train(self, inputs: np.ndarray, progress: bool = False, engine: str | None = None) -> TrainLog:
        """Algorithm 1 on ``inputs`` (M, D); returns the growth log.

        ``engine`` (default: ``config.engine``): "direct" (update w in place), "coef"
        (coefficient space, module docstring), "span" (:mod:`agents.som.engine_span`) or
        "auto" ("coef" when D ≥ 64 or M ≤ D/2).  All give the same map up to rounding
        (but near-ties can resolve differently).
        """
        t_start = time.perf_counter()
        X = np.ascontiguousarray(inputs, dtype=np.float64)
        if X.ndim != 2 or X.shape[0] < 1 or X.shape[1] != self.dim:
            raise ValueError(f"inputs must have shape (M, {self.dim}), got {X.shape}")
        if not np.isfinite(X).all():
            raise ValueError("inputs contain non-finite values")
        cfg, (M, D) = self.config, X.shape
        engine = cfg.engine if engine is None else engine
        if engine == "auto":
            engine = self.auto_engine(M, D)
        if engine not in ENGINES[1:]:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        with np.errstate(over="ignore"):
            xn2 = np.einsum("ij,ij->i", X, X)
        if not np.isfinite(xn2).all():
            raise ValueError("inputs are too large: |x|² overflows")
        self._materialise()
        steps = ENGINE_STEPS[engine](self, X, xn2)  # the engine: how lines 3 and 6-12 are carried out
        self._e = np.zeros(self.n_nodes)  # e: zero vector of length N (Algorithm 1 inputs)
        log = {k: [] for k in ("n", "E", "d", "grew", "cap")}
        N0, E_prev = self.n_nodes, 0.0
        order = None if cfg.schedule == "pass" else self.rng.integers(0, M, size=cfg.n_iter)
        it = range(cfg.n_iter)
        if progress:
            it = tqdm(it, desc="GSOM", unit="pass" if cfg.schedule == "pass" else "it")
        for i in it:  # line 1
            sigma = cfg.sigma0 * math.exp(-i / cfg.tau1)  # line 4: σ = σ0 exp(-i/τ1)
            kappa = cfg.kappa0 * math.exp(-i / cfg.tau2)  # line 5: κ = κ0 exp(-i/τ2)
            if order is None:  # line 2: random picks (a "pass": M of them)
                picks, start, count = self.rng.integers(0, M, size=M), 0, M
            else:
                picks, start, count = order, i, 1
            steps.run(picks, start, count, sigma, kappa)  # lines 3, 6-12: winner, neighbourhood update, e
            N = self.n_nodes
            E = float(self._e.sum())  # line 13: E_i = Σ e_k
            delta = (E - E_prev) / N  # Eq. 3 (E_prev: sum before the last growth's new entries)
            want = delta > cfg.growth_threshold  # line 14
            grew = want and self.grow()  # lines 15-16
            E_prev = E
            for k, v in zip(("n", "E", "d", "grew", "cap"), (self.n_nodes, E, delta, grew, want and not grew)):
                log[k].append(v)
        self._materialise()
        self._refresh_norms()
        return TrainLog(cfg.schedule, N0, engine, np.array(log["n"], dtype=np.int64), np.array(log["E"]),
                        np.array(log["d"]), np.array(log["grew"], dtype=bool), np.array(log["cap"], dtype=bool),
                        time.perf_counter() - t_start)
