"""Fitted Q iteration (FQI): batch off-policy learning of every task at once from one log.

Linear FQI (Ernst, Geurts & Wehenkel 2005, "Tree-based batch mode reinforcement learning",
JMLR 6; Riedmiller 2005, "Neural fitted Q iteration", ECML) with per-action ridge least
squares.  Q_t(s, a) = W[t, a] · φ(s), W (T, A, F) as in :mod:`agents.qlearning.qlambda` (a flat task
vector is ``W[t].reshape(A * F)``).  Iteration k, all T tasks at once (y is (N, T))::

    y_it    = clip(r_it + γ (1 − done_it) max_a' Q_k,t(s'_i, a'),  lo_t, hi_t)
    W[:, a] = argmin_w Σ_{i: a_i = a} (φ_i · w − y_i)² + λ_a |w|²,      λ_a = ridge · N_a
    stop when max |Q_k+1 − Q_k| over the logged s'_i, every a' and task < tol

lo_t, hi_t = min(0, r_t) / (1 − γ), max(0, r_t) / (1 − γ) bound every return: the clip never
moves a correct target and keeps linear FQI (which can diverge off-policy) bounded.  The ridge
is per sample (its pull does not change with the log's size).  Nothing is cut: every transition
bootstraps from max_a' Q.  Each distinct (φ(s), a) row enters the regressions once, weighted
by its count, and Q(s', ·) is evaluated on distinct next-state rows only.

Solvers (the design Φ_a is fixed, only y changes):
``direct`` (auto for F ≤ ``direct_max_features`` = 1000)
    M_a = Φ_aᵀΦ_a + λ_a I is built from the sparse rows (k² pairs a row, no dense N × F) and
    factorised once by Cholesky; numpy has no triangular solve, so M_a⁻¹ = L⁻ᵀL⁻¹ is stored
    (L⁻¹ by blocks) and an iteration is one (T × F)(F × F) product per action.  Its F³ setup
    and F² per iteration lose to CG early: 100 iterations, N = 10,800, one BLAS thread, direct
    vs cg: 1.8 vs 3.0 s at F = 803, 6.2 vs 4.3 s at 1,500, 30 vs 6.3 s at 3,000.
``cg`` (auto above)
    Jacobi-preconditioned conjugate gradient, vectorised over all (action, task) columns,
    with sparse mat-vecs Φᵀ(n Φx), warm-started from the last iterate with M x carried over.
    A column stops at |res| ≤ max(cg_tol |Φ_aᵀy|, cg_rtol |res₀|): inexact solves, since
    res₀ shrinks with the change of y the outer loop still converges (F = 7,747: 233
    mat-vecs instead of 1,248 for exact solves; W within 2e-5 of theirs, |W| ≤ 16).

No LSTDQ / LSPI (Lagoudakis & Parr 2003): a dense (A·F)² system per task and policy (4015²
for the paper's 803 features), and where both converge its fixed point Q = Π T* Q is FQI's.

Measured (:func:`evobot_sim.commands.bench_fqi.benchmark`: random walk in the unit square, k offset tilings
padded to F, A = 5, T = 4 goal discs (+100 terminal, −10 a step), γ = 0.9, ridge 1e-3, 100 iterations,
no early stop; 2-core Xeon 2.0 GHz shared with other jobs, 3 runs each, load average 1.4–2.5)::

    N       F      k  solver  OPENBLAS_NUM_THREADS=1        default (2) BLAS threads
    10,800    803   6  direct  1.5–1.7 s (setup 0.4–0.5 s)  7.9–18 s
    43,200    803   6  direct  2.4 s     (setup 0.5 s)      4.8–8.3 s
    10,800  7,747  11  cg      5.8–6.3 s (233 mat-vecs)     5.8–6.2 s

At load ≈ 3, one thread: 2.1–2.4, 2.6–3.4, 4.9–6.9 s.  Threaded OpenBLAS is erratic on shared
cores (one 803² Cholesky: 0.03–1 s); call this with one BLAS thread (the variable above or
``evobot_sim.blas_threads.single_threaded_blas``).  The default early stop (tol 1e-4) ends the three
cases after 85, 81 and 36 iterations.  Ridge: at N = 10,800, 1e-4 and 1e-5 made FQI oscillate
(max |ΔQ| ≈ 5 and 40 after 600 iterations, ``converged`` False); at N = 43,200 1e-4 converged
and its greedy policies reached the goals in 150 steps 74–81 % of the time (1e-3: 48–58 %,
random: 15–18 %).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

__all__ = ["SparseRows", "FQIConfig", "FQILog", "PerActionRidge", "fitted_q_iteration"]

_TINY = 1e-300  # |w| below this is flushed to 0 (no subnormal slowdowns)


def _fail(what: str) -> None:
    raise ValueError(f"fitted_q_iteration: {what}")


@dataclass(frozen=True, eq=False)
class SparseRows:
    """N sparse rows of width F as padded (N, k) arrays (padding: index 0, value 0); memory O(N·k).

    Parameters
    ----------
    indices : (N, k) int array in [0, n_features)
    values : (N, k) float array; row i is Σ_j values[i, j] · e_{indices[i, j]} (repeats add up)
    n_features : int
    """

    indices: np.ndarray
    values: np.ndarray
    n_features: int

    def __post_init__(self):
        idx, val = np.asarray(self.indices, dtype=np.int64), np.asarray(self.values, dtype=np.float64)
        if idx.ndim != 2 or idx.shape != val.shape:
            raise ValueError(f"SparseRows: indices {idx.shape} and values {val.shape} must be equal (N, k)")
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_features):
            raise ValueError(f"SparseRows: feature index out of range [0, {self.n_features})")
        if not np.isfinite(val).all():
            raise ValueError("SparseRows: values contain NaN or inf")
        for name, x in (("indices", idx), ("values", np.where(np.abs(val) < _TINY, 0.0, val)),
                        ("n_features", int(self.n_features))):
            object.__setattr__(self, name, x)

    @classmethod
    def _pack(cls, rows, cols, vals, n_rows: int, n_features: int) -> "SparseRows":
        """From (row, col, value) triples sorted by row."""
        counts = np.bincount(rows, minlength=n_rows)
        pos = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
        idx = np.zeros((n_rows, max(int(counts.max(initial=0)), 1)), np.int64)
        val = np.zeros(idx.shape)
        idx[rows, pos], val[rows, pos] = cols, vals
        return cls(idx, val, n_features)

    @classmethod
    def from_dense(cls, phi) -> "SparseRows":
        """From a dense (N, F) array (its non-zeros)."""
        phi = np.asarray(phi, dtype=np.float64)
        if phi.ndim != 2:
            raise ValueError(f"SparseRows.from_dense: need a 2-D array, got shape {phi.shape}")
        return cls._pack(*np.nonzero(phi), phi[np.nonzero(phi)], *phi.shape)

    @classmethod
    def from_lists(cls, indices, n_features: int, values=None) -> "SparseRows":
        """From per-row index sequences and their values (default 1)."""
        lens = np.array([len(ix) for ix in indices], dtype=np.int64)
        cols = np.concatenate([np.ravel(ix) for ix in indices] + [np.zeros(0)]).astype(np.int64)
        vals = np.ones(len(cols)) if values is None else np.concatenate([np.ravel(v) for v in values] + [np.zeros(0)])
        if len(vals) != len(cols):
            raise ValueError("SparseRows.from_lists: indices and values differ in length")
        return cls._pack(np.repeat(np.arange(len(lens)), lens), cols, vals, len(lens), n_features)

    def __len__(self) -> int:
        return self.indices.shape[0]

    def take(self, rows) -> "SparseRows":
        return SparseRows(self.indices[rows], self.values[rows], self.n_features)

    def to_dense(self) -> np.ndarray:
        out = np.zeros((len(self), self.n_features))
        np.add.at(out, (np.arange(len(self))[:, None], self.indices), self.values)
        return out

    def dot(self, X: np.ndarray) -> np.ndarray:
        """Φ X for X of shape (F,) or (F, C): (N,) or (N, C)."""
        out = np.einsum("nk,nkc->nc", self.values, np.take(X.reshape(self.n_features, -1), self.indices, axis=0))
        return out[:, 0] if X.ndim == 1 else out

    def tdot(self, U: np.ndarray) -> np.ndarray:
        """Φᵀ U for U of shape (N,) or (N, C): (F,) or (F, C)."""
        U2, flat = U.reshape(len(self), -1), self.indices.ravel()
        cols = [np.bincount(flat, (self.values * U2[:, [c]]).ravel(), self.n_features) for c in range(U2.shape[1])]
        return cols[0] if U.ndim == 1 else np.stack(cols, axis=1)

    def gram(self, weights: np.ndarray | None = None) -> np.ndarray:
        """Φᵀ diag(weights) Φ, dense (F, F), from the k² index pairs of each row."""
        F, i, v = self.n_features, self.indices, self.values
        w = v[:, :, None] * v[:, None, :] * (1.0 if weights is None else weights[:, None, None])
        return np.bincount((i[:, :, None] * F + i[:, None, :]).ravel(), w.ravel(), F * F).reshape(F, F)

    def unique(self):
        """(distinct rows, the first row of each, inverse: row i is distinct row inverse[i])."""
        key = np.concatenate([self.indices, self.values.view(np.int64)], axis=1)
        order = np.lexsort(key.T[::-1])  # stable, so a group's first row is its earliest
        new = np.ones(len(key), bool)
        new[1:] = (key[order[1:]] != key[order[:-1]]).any(axis=1)
        inverse = np.empty(len(key), np.int64)
        inverse[order] = np.cumsum(new) - 1
        return self.take(order[new]), order[new], inverse


@dataclass(frozen=True)
class FQIConfig:
    """Fitted Q iteration options (the algorithm is in the module docstring)."""

    gamma: float = 0.9            # the paper's γ
    n_iter: int = 100
    tol: float = 1e-4             # early stop: max |ΔQ| on the data (reward units) below this
    ridge: float = 1e-3           # per sample: λ_a = ridge · N_a
    solver: str = "auto"          # "auto" | "direct" | "cg"
    direct_max_features: int = 1000  # measured crossover (module docstring)
    cg_tol: float = 1e-8          # CG stop: |res| ≤ cg_tol · |Φ_aᵀ y| per (action, task) column,
    cg_rtol: float = 0.1          # ... or ≤ cg_rtol · its warm start's (inexact solves; 0: exact)
    cg_max_iter: int = 200
    clip_targets: bool = True
    init: str = "zeros"           # "zeros" | "uniform" ([0, 1), seeded, as agents.qlearning.qlambda)
    seed: int = 0

    def __post_init__(self):
        if not (0 <= self.gamma < 1 and self.ridge > 0 and self.cg_tol > 0 and self.tol >= 0
                and 0 <= self.cg_rtol < 1 and min(self.n_iter, self.cg_max_iter) >= 1):
            raise ValueError(f"FQIConfig: need 0 <= gamma < 1, ridge, cg_tol > 0, tol >= 0, 0 <= cg_rtol < 1, "
                             f"n_iter, cg_max_iter >= 1; got {self}")
        if self.solver not in ("auto", "direct", "cg") or self.init not in ("zeros", "uniform"):
            raise ValueError(f"FQIConfig: unknown solver {self.solver!r} or init {self.init!r}")


@dataclass(frozen=True)
class FQILog:
    """What a run did; ``max_delta[k]``: max |ΔQ| on the data made by solve k."""

    iterations: int
    converged: bool
    max_delta: tuple[float, ...]
    clipped: tuple[float, ...]          # fraction of targets clipped, per iteration
    cg_iterations: tuple[int, ...]      # mat-vecs per iteration (empty for direct)
    solver: str
    setup_seconds: float
    seconds: float                      # total wall time, setup included


def _check(phi, a, r, phi_next, done, n_actions: int):
    """Validated (phi, a, r (N, T), phi_next, done (N, T)); ValueError naming the problem."""
    try:
        phi, phi_next = (x if isinstance(x, SparseRows) else SparseRows.from_dense(x) for x in (phi, phi_next))
    except ValueError as e:
        _fail(f"phi / phi_next: {e}")
    a, r, done, N = np.asarray(a), np.asarray(r, dtype=np.float64), np.asarray(done, dtype=np.float64), len(phi)
    r, done = (r[:, None] if r.ndim == 1 else r), (done[:, None] if done.ndim == 1 else done)
    if phi_next.n_features != phi.n_features:
        _fail(f"phi_next has {phi_next.n_features} features, phi has {phi.n_features}")
    for name, n in (("phi_next", len(phi_next)), ("a", len(a)), ("r", len(r)), ("done", len(done))):
        if n != N:
            _fail(f"{name} has {n} rows but phi has {N}")
    if a.ndim != 1 or not np.issubdtype(a.dtype, np.integer):
        _fail(f"a must be a 1-D integer array, got shape {a.shape} dtype {a.dtype}")
    if N and (a.min() < 0 or a.max() >= n_actions):
        _fail(f"action out of range [0, {n_actions}): min {a.min()}, max {a.max()}")
    if r.ndim != 2 or done.shape != r.shape:
        _fail(f"r must be (N,) or (N, T) and done the same shape; got r {r.shape}, done {done.shape}")
    if not np.isfinite(r).all():
        _fail(f"r has {int((~np.isfinite(r)).sum())} non-finite (NaN/inf) entries")
    if not np.isin(done, (0.0, 1.0)).all():
        _fail("done must hold only 0/1 (or booleans)")
    return phi, a.astype(np.int64), r, phi_next, done


def _lower_inverse(L: np.ndarray) -> np.ndarray:
    """L⁻¹ of a lower-triangular L by 2 × 2 blocks (matrix products; 5x faster than inv(L))."""
    n = L.shape[0]
    if n <= 128:
        return np.linalg.inv(L)
    h, out = n // 2, np.zeros_like(L)
    out[:h, :h], out[h:, h:] = _lower_inverse(L[:h, :h]), _lower_inverse(L[h:, h:])
    out[h:, :h] = -out[h:, h:] @ (L[h:, :h] @ out[:h, :h])
    return out


def _pcg(matvec, b, x, Mx, dinv, tol: float, rtol: float, max_iter: int):
    """Jacobi-preconditioned CG on (A, F, T) blocks, one solve per (a, t); x (in place), mat-vecs, M x."""
    def dots(u, v):
        return np.einsum("aft,aft->at", u, v)[:, None, :]

    bb, res = dots(b, b), b - Mx
    stop = np.maximum(tol ** 2 * np.maximum(bb, 1e-6 * bb.max()), rtol ** 2 * dots(res, res))
    z = dinv * res
    p, rz = z.copy(), dots(res, z)
    for it in range(max_iter):
        live = dots(res, res) > stop
        if not live.any():
            return x, it, b - res
        q = matvec(p)
        alpha = np.where(live, rz / np.maximum(dots(p, q), 1e-300), 0.0)
        x += alpha * p
        res -= alpha * q
        np.multiply(dinv, res, out=z)
        rz, rz_old = dots(res, z), rz
        p *= np.where(live, rz / np.maximum(rz_old, 1e-300), 0.0)
        p += z
    return x, max_iter, b - res


class PerActionRidge:
    """The per-action ridge regressions of a fixed design, for C right-hand sides at once.

    W[:, a] = argmin_w Σ_{i: a_i = a} (φ(s_i) · w − y_i)² + λ_a |w|², λ_a = ridge · N_a, for
    every column of y (N, C); the solver of the module docstring (``direct``: M_a⁻¹ once;
    ``cg``: warm-started from the last solution).  Shared by :func:`fitted_q_iteration`
    (C = T tasks) and :func:`agents.sf.fitted.fitted_sf_evaluation` (C = J policies × d
    reward features): the Gram matrices depend on (φ(s_i), a_i) only.

    Parameters
    ----------
    phi : SparseRows -- features of s_i
    a : (N,) int array in [0, n_actions)
    n_actions : int
    X0 : (A, F, C) array -- the start (the warm start of ``cg``)
    config : FQIConfig -- ``ridge``, ``solver``, ``direct_max_features`` and the CG settings
    """

    def __init__(self, phi: SparseRows, a: np.ndarray, n_actions: int, X0: np.ndarray, config: FQIConfig):
        cfg, A, F = config, int(n_actions), phi.n_features
        self.cfg, self.A, self.F, self.C = cfg, A, F, X0.shape[2]
        self.X = X0
        self.sa, first, self.inv_sa = SparseRows(phi.indices + a[:, None] * F, phi.values, A * F).unique()  # φ(s, a)
        count, a_sa = np.bincount(self.inv_sa, minlength=len(self.sa)).astype(np.float64), a[first]
        lam = (cfg.ridge * np.maximum(np.bincount(a, minlength=A), 1))[:, None, None]
        self.solver = cfg.solver if cfg.solver != "auto" else ("direct" if F <= cfg.direct_max_features else "cg")
        self.cg_iterations = 0
        sa = self.sa
        if self.solver == "direct":
            s_rows, self.Minv = SparseRows(sa.indices - a_sa[:, None] * F, sa.values, F), np.empty((A, F, F))
            for act in range(A):
                M = s_rows.take(a_sa == act).gram(count[a_sa == act]) + lam[act, 0, 0] * np.eye(F)
                L_inv = _lower_inverse(np.linalg.cholesky(M))
                self.Minv[act] = L_inv.T @ L_inv
        else:
            self.dinv = 1.0 / (SparseRows(sa.indices, sa.values ** 2, A * F).tdot(count).reshape(A, F, 1) + lam)
            C = self.C

            def matvec(x):
                return sa.tdot(count[:, None] * sa.dot(x.reshape(A * F, C))).reshape(A, F, C) + lam * x

            self.matvec = matvec
            self.MX = matvec(self.X)

    def solve(self, y: np.ndarray) -> np.ndarray:
        """X (A, F, C): the regressions of the targets y (N, C); kept as the next warm start."""
        A, F, C, cfg = self.A, self.F, self.C, self.cfg
        y_sum = np.stack([np.bincount(self.inv_sa, y[:, t], len(self.sa)) for t in range(C)], axis=1)
        b = self.sa.tdot(y_sum).reshape(A, F, C)  # Φ_aᵀ y for every (a, column)
        if self.solver == "direct":
            X = (b.transpose(0, 2, 1) @ self.Minv).transpose(0, 2, 1)  # M_a⁻¹ is symmetric
        else:
            X, self.cg_iterations, self.MX = _pcg(self.matvec, b, self.X, self.MX, self.dinv, cfg.cg_tol,
                                                  cfg.cg_rtol, cfg.cg_max_iter)
        X[np.abs(X) < _TINY] = 0.0
        self.X = X
        return X


def fitted_q_iteration(phi, a, r, phi_next, done, n_actions: int,
                       config: FQIConfig = FQIConfig(), W0: np.ndarray | None = None):
    """Linear fitted Q iteration for T tasks sharing one log of N transitions.

    Parameters
    ----------
    phi, phi_next : SparseRows or (N, F) array -- features of s_i and s'_i
    a : (N,) int array in [0, n_actions)
    r, done : (N,) or (N, T) arrays -- reward per task; done = 1: task t's goal reached at s'_i
    n_actions : int
    config : FQIConfig
    W0 : (T, A, F) array, optional -- start weights (else ``config.init``)

    Returns
    -------
    W : (T, A, F) array
    log : FQILog
    """
    t0 = time.perf_counter()
    phi, a, r, phi_next, done = _check(phi, a, r, phi_next, done, n_actions)
    cfg, (N, T), A, F = config, r.shape, int(n_actions), phi.n_features
    if W0 is None:
        W0 = np.zeros((T, A, F)) if cfg.init == "zeros" else np.random.default_rng(cfg.seed).random((T, A, F))
    W0 = np.asarray(W0, dtype=np.float64)
    if W0.shape != (T, A, F) or not np.isfinite(W0).all():
        _fail(f"W0 must be finite with shape {(T, A, F)}, got {W0.shape}")
    fits = PerActionRidge(phi, a, A, np.ascontiguousarray(W0.transpose(1, 2, 0)), cfg)  # column (a, t): one regression
    X, nxt, _, inv_next = fits.X, *phi_next.unique()

    def q_next(x):  # Q(s', a') on the distinct next states, columns (a', t)
        return nxt.dot(x.transpose(1, 0, 2).reshape(F, A * T))

    lo, hi = r.min(0, initial=0.0) / (1.0 - cfg.gamma), r.max(0, initial=0.0) / (1.0 - cfg.gamma)
    keep, setup = cfg.gamma * (1.0 - done), time.perf_counter() - t0
    Qn = q_next(X)
    deltas, clipped, cg_its, converged = [], [], [], False
    for _ in range(cfg.n_iter):
        V = Qn[:, :T].copy()  # max over a' (a loop: numpy's max over a middle axis is slow)
        for act in range(1, A):
            np.maximum(V, Qn[:, act * T:(act + 1) * T], out=V)
        y = r + keep * V[inv_next]
        if cfg.clip_targets:
            clipped.append(float(((y < lo) | (y > hi)).mean()) if N else 0.0)
            np.minimum(np.maximum(y, lo, out=y), hi, out=y)
        X = fits.solve(y)
        if fits.solver == "cg":
            cg_its.append(fits.cg_iterations)
        Qn, d = q_next(X), Qn
        d -= Qn
        deltas.append(float(max(d.max(initial=0.0), -d.min(initial=0.0))))
        if deltas[-1] < cfg.tol:
            converged = True
            break
    log = FQILog(len(deltas), converged, tuple(deltas), tuple(clipped), tuple(cg_its), fits.solver,
                 setup, time.perf_counter() - t0)
    return np.ascontiguousarray(X.transpose(2, 0, 1)), log
