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
  paper's "mean" is the option, and the 2D study reports both (issue 6).
* Cut-off: h < ``h_cutoff`` (1e-6) counts as 0 and only the grid box of radius
  ⌊σ·√(2 ln(1/h_cutoff))⌋ around the winner is touched (σ0=50: it pays late in training).

Grid layout: nodes are stored row-major on a side×side grid, node k ↔ (row, col) =
divmod(k, side); row 0 is north, column 0 is west.  The authors' MATLAB index is
column-major (k ↔ (k mod side, k div side)), i.e. the transposed picture; growth adds
a row and a column symmetrically, so both layouts give the same map up to transposition.

Speed (both engines give the same map up to rounding; near-ties may resolve differently):
``"direct"`` updates w in place (w_j -= κh_j(w_j - x) via a preallocated buffer, an exact
no-op where h = 0), norms updated in O(N) from the winner-search dot products (exact
refresh every 128 steps).  ``"coef"``: each update is a convex combination, so
w_j = β_j·w0_j + Σ_m C_jm·x_m exactly and a step costs O(N·M) given X·Xᵀ and X·W0ᵀ; the
basis is all inputs if M ≤ D/2 (the knowledge base), else blocks of the next 32 draws.
Per-step products use ``np.einsum``: threaded OpenBLAS made small products up to 3.6×
slower on this shared 2-core machine.  64 nodes × 4015-dim, 65 inputs, 1000 passes:
"coef" ≈ 3 s, "direct" ≈ 60 s.  ``"span"`` (:mod:`agents.gsom_span`, opt-in through
``GSOMConfig.engine``): coefficients over [initial nodes; inputs] with the node·input
products kept up to date, one small matrix product per step; for small maps with few
inputs (the knowledge base's 4-16 nodes: ≈ 0.45-0.5× the "coef" time, ``evobot-sim bench
kb``); its cost grows as N²·(N+2M) per step, so "auto" never picks it.  Figure 6 uses it;
the other studies keep "auto", so their numbers stay those already reported.
"""

from __future__ import annotations

import json
import math
import numbers
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .growth_analysis import de_a_max_dN, e_a_max, square_growth  # noqa: F401  (re-exported)
from .similarity import cosine_to_rows, row_norms

__all__ = ["GSOMConfig", "TrainLog", "GSOM", "ENGINES", "grow_square_rows", "e_a_max", "de_a_max_dN", "square_growth"]

_TINY = 1e-300
_REFRESH = 128  # exact norm refresh every this many updates (coef engine: at least every M)
_BLOCK = 32  # coefficient basis = the next _BLOCK draws when the input set is large
ENGINES = ("auto", "direct", "coef", "span")


@dataclass(frozen=True)
class GSOMConfig:
    """Every hyperparameter of Algorithm 1 (defaults: paper + ``GSOM_add_new.m``).

    Parameters
    ----------
    initial_nodes : int
        N, a perfect square (4 = 2×2).
    sigma0, tau1, kappa0, tau2 : float
        σ = σ0·exp(-i/τ1), κ = κ0·exp(-i/τ2).
    growth_threshold : float
        G_T of Eq. 3 (``inf`` disables growth).
    n_iter : int
        N_iter.
    schedule : {"pass", "sample"}, new_error : {"mean", "zero"}
        See the module docstring.
    max_nodes : int or None
        No growth beyond this many nodes (memory limit).
    h_cutoff : float
        Neighbourhood values h below this are treated as 0.
    engine : {"auto", "direct", "coef", "span"}
        How :meth:`GSOM.train` computes (not a hyperparameter: the engines give the same
        map up to rounding; module docstring).
    """

    initial_nodes: int = 4
    sigma0: float = 50.0
    tau1: float = 1000.0 / math.log(50.0)
    kappa0: float = 0.1
    tau2: float = 1000.0
    growth_threshold: float = 0.3
    n_iter: int = 1000
    schedule: str = "pass"
    new_error: str = "zero"
    max_nodes: int | None = None
    h_cutoff: float = 1e-6
    engine: str = "auto"

    def __post_init__(self) -> None:
        n, cap = self.initial_nodes, self.max_nodes
        real, integral = numbers.Real, numbers.Integral
        pos = lambda v: isinstance(v, real) and math.isfinite(v) and v > 0  # noqa: E731
        checks = {
            "initial_nodes": (isinstance(n, integral) and n >= 1 and math.isqrt(n) ** 2 == n,
                              "a positive perfect square"),
            "sigma0": (pos(self.sigma0), "finite and > 0"), "tau1": (pos(self.tau1), "finite and > 0"),
            "kappa0": (pos(self.kappa0) and self.kappa0 <= 1, "in (0, 1]"), "tau2": (pos(self.tau2), "finite and > 0"),
            "growth_threshold": (isinstance(self.growth_threshold, real) and self.growth_threshold >= 0, ">= 0"),
            "n_iter": (isinstance(self.n_iter, integral) and self.n_iter >= 1, "a positive integer"),
            "schedule": (self.schedule in ("pass", "sample"), "'pass' or 'sample'"),
            "new_error": (self.new_error in ("mean", "zero"), "'mean' or 'zero'"),
            "max_nodes": (cap is None or isinstance(cap, integral) and cap >= n, "None or an integer >= initial_nodes"),
            "h_cutoff": (isinstance(self.h_cutoff, real) and 0 <= self.h_cutoff < 1, "in [0, 1)"),
            "engine": (self.engine in ENGINES, f"one of {ENGINES}"),
        }
        for name, (ok, what) in checks.items():
            if not ok:
                raise ValueError(f"{name} must be {what}, got {getattr(self, name)!r}")

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "GSOMConfig":
        d = json.loads(text)
        if not isinstance(d, dict):
            raise ValueError("GSOM config JSON must be an object")
        if set(d) - set(cls.__dataclass_fields__):
            raise ValueError(f"unknown GSOM config keys: {sorted(set(d) - set(cls.__dataclass_fields__))}")
        return cls(**d)


@dataclass
class TrainLog:
    """What happened in one :meth:`GSOM.train` call, one entry per growth check.

    ``n_nodes[k]`` is the map size after check k (size during step k is
    ``n_nodes[k-1]``, or ``initial_nodes`` for k = 0); ``total_error[k]`` is E_k;
    ``delta_per_node[k]`` = (E_k - E_{k-1})/N (Eq. 3); ``grew[k]`` whether the map grew;
    ``cap_blocked[k]`` whether Eq. 3 held but ``max_nodes`` prevented growth.
    """

    schedule: str
    initial_nodes: int
    engine: str
    n_nodes: np.ndarray
    total_error: np.ndarray
    delta_per_node: np.ndarray
    grew: np.ndarray
    cap_blocked: np.ndarray
    seconds: float = 0.0
    growth_steps: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.growth_steps = np.flatnonzero(self.grew)

    @property
    def final_nodes(self) -> int:
        return int(self.n_nodes[-1]) if len(self.n_nodes) else int(self.initial_nodes)

    def to_dict(self, full: bool = False) -> dict:
        d = {"schedule": self.schedule, "engine": self.engine, "initial_nodes": int(self.initial_nodes),
             "final_nodes": self.final_nodes, "growth_steps": self.growth_steps.tolist(),
             "cap_hits": int(self.cap_blocked.sum()), "seconds": round(self.seconds, 4)}
        if full:
            d.update(n_nodes=self.n_nodes.tolist(), total_error=self.total_error.tolist(),
                     delta_per_node=self.delta_per_node.tolist())
        return d


def grow_square_rows(rows: np.ndarray, side: int) -> np.ndarray:
    """Square growth (Section 3.1) of per-node rows (side², L) → ((side+1)², L).

    A column east and a row south; a new node is the mean of its *existing*
    8-neighbours in the old map (``neighbour_indices.m``), the new corner the old corner.
    Linear in the rows, so it applies to weights and to coefficients alike.
    """
    s, L = side, rows.shape[1]
    old = rows.reshape(s, s, L)
    new = np.empty((s + 1, s + 1, L))
    new[:s, :s] = old

    def neighbour_mean(line: np.ndarray) -> np.ndarray:  # mean of line[k-1..k+1] that exist
        p, o = np.pad(line, ((1, 1), (0, 0))), np.pad(np.ones(len(line)), 1)
        return (p[:-2] + p[1:-1] + p[2:]) / (o[:-2] + o[1:-1] + o[2:])[:, None]

    new[:s, s] = neighbour_mean(old[:, s - 1])  # east column: old neighbours in column s-1
    new[s, :s] = neighbour_mean(old[s - 1, :])  # south row: old neighbours in row s-1
    new[s, s] = old[s - 1, s - 1]  # new corner: only the old corner exists
    return new.reshape((s + 1) ** 2, L)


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
        self._coef = None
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
        """Window radius R and, over grid offsets (2s-1)², a = κ·h, 1-a, (1-a)², 2a(1-a), a².

        h = exp(-d²/2σ²) = exp(-Δr²/2σ²)·exp(-Δc²/2σ²) (separable); h < h_cutoff ⇒ h = 0.
        """
        s, cut = self._side, self.config.h_cutoff
        k = np.arange(1 - s, s, dtype=np.float64)
        g = np.exp(k * k * (-0.5 / (sigma * sigma)))
        H = np.multiply.outer(g, g)
        R = s - 1
        if cut > 0.0:
            H[H < cut] = 0.0
            R = min(R, int(sigma * math.sqrt(2.0 * math.log(1.0 / cut)) + 1e-9))
        A = H * kappa
        B = 1.0 - A
        return R, (A, B, B * B, 2.0 * A * B, A * A)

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
        return self._present(x, float(x @ x), R, T)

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

    # ------------------------------------------------------------------ coefficient engine
    def _coef_start(self, X: np.ndarray, K: np.ndarray) -> None:
        N, M = self._W.shape[0], X.shape[0]
        self._coef = (X, K, X @ self._W.T, np.ones(N), np.zeros((N, M)))  # X, K, G0ᵀ, β, C

    def _materialise(self) -> None:
        """Leave coefficient space: w_j = β_j·w0_j + Σ_m C_jm·x_m (span engine: W = C·b)."""
        if self._span is not None:
            self._set_nodes(self._span.weights())
            return
        if self._coef is None:
            return
        X, K, _, beta, C = self._coef
        W = beta[:, None] * self._W
        W += C @ X
        self._W, self._buf, self._coef = W, None, None

    def _coef_present(self, m: int, R: int, T: tuple) -> None:
        X, K, G0T, beta, C = self._coef
        dots = np.einsum("ij,j->i", C, K[m], out=self._dots)  # w_j·x_m = β_j·w0_j·x_m + Σ_k C_jk·x_k·x_m
        dots += beta * G0T[m]
        win, c, grid, tab = self._step(dots, K[m, m], R, T)
        s = self._side
        beta.reshape(s, s)[grid] *= T[1][tab]
        Cw = C.reshape(s, s, -1)[grid]
        Cw *= T[1][tab][..., None]
        Cw[..., m] += T[0][tab]

    def _refresh_norms(self) -> None:
        if self._coef is None:
            np.einsum("ij,ij->i", self._W, self._W, out=self._n2)
            return
        X, K, G0, beta, C = self._coef
        w0 = np.einsum("ij,ij->i", self._W, self._W)
        self._n2[:] = beta * beta * w0 + 2.0 * beta * np.einsum("ij,ji->i", C, G0) + np.einsum("ij,ij->i", C @ K, C)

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
            if coef is not None:
                self._coef_start(coef[0], coef[1])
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
        (coefficient space, module docstring), "span" (:mod:`agents.gsom_span`) or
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
        col = np.full(M, -1, dtype=np.int64)  # coef engine: column of each input in the basis

        def start_basis(idx: np.ndarray) -> None:  # coefficient space spanned by the inputs X[idx]
            self._materialise()
            col.fill(-1)
            u = np.unique(idx)
            col[u] = np.arange(u.size)
            self._coef_start(X[u], X[u] @ X[u].T)

        self._materialise()
        if engine == "coef" and M <= D // 2:
            start_basis(np.arange(M))  # basis = all inputs; else blocks of upcoming draws
        if engine == "span":
            from .gsom_span import SpanEngine

            self._span = SpanEngine(self._W, X, cfg.h_cutoff)
        self._e = np.zeros(self.n_nodes)  # e: zero vector of length N (Algorithm 1 inputs)
        log = {k: [] for k in ("n", "E", "d", "grew", "cap")}
        N0, E_prev, since = self.n_nodes, 0.0, 0
        order = None if cfg.schedule == "pass" else self.rng.integers(0, M, size=cfg.n_iter)
        it = range(cfg.n_iter)
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc="GSOM", unit="pass" if cfg.schedule == "pass" else "it")
        for i in it:  # line 1
            sigma = cfg.sigma0 * math.exp(-i / cfg.tau1)  # line 4: σ = σ0 exp(-i/τ1)
            kappa = cfg.kappa0 * math.exp(-i / cfg.tau2)  # line 5: κ = κ0 exp(-i/τ2)
            R, T = self._tables(sigma, kappa)
            future = self.rng.integers(0, M, size=M) if order is None else order  # line 2: random picks
            start = 0 if order is None else i
            if self._span is not None:
                self._span.run(future[start: start + (M if order is None else 1)].tolist(), sigma, kappa, self._e,
                               self.rng)
            for pos, m in enumerate([] if self._span is not None else
                                    future[start: start + (M if order is None else 1)].tolist(), start):
                if engine == "direct":  # lines 3, 6-12
                    self._present(X[m], xn2[m], R, T)
                else:
                    if col[m] < 0:
                        start_basis(future[pos: pos + _BLOCK])
                    self._coef_present(int(col[m]), R, T)
                since += 1
                if since >= (_REFRESH if self._coef is None else max(_REFRESH, self._coef[0].shape[0])):
                    self._refresh_norms()
                    since = 0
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
