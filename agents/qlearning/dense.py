"""Linear Q(λ), dense engine: Q_t(s, a) = w_t[a]·φ(s) for many tasks at once (Sections 3.3 and 4).

:class:`ParallelQLambda` applies the textbook update of every task t of every agent b
(δ_t = r_t + γ(1 − terminal_t) max_a' Q_t(s', a') − Q_t(s, a), e_t[a] ← φ(s),
w_t ← w_t + α δ_t e_t, e_t ← γλ e_t) to the whole (B, T, A, F) weight array per step;
:class:`QLambdaConfig` holds α, γ, λ (Section 4.1) and the named choices, and
:class:`DivergenceError` reports a diverged learner.  The choices, the step cap and the
deferred engine that subclasses this one (:mod:`agents.qlearning.deferred`) are described
in :mod:`agents.qlearning.qlambda`, which re-exports everything here beside
:func:`~agents.qlearning.qlambda.make_learner`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from agents.features import nonzero_features
from agents.qlearning.single_step import active_q, single_step

__all__ = ["QLambdaConfig", "ParallelQLambda", "DivergenceError", "active_sum"]

#: the single-agent path updates only the live trace columns while they are fewer than 1/SPARSE_SHARE of all
SPARSE_SHARE = 8
#: ... and drops the columns whose traces decayed to exactly 0 every PRUNE_EVERY steps
PRUNE_EVERY = 32


class DivergenceError(FloatingPointError):
    """The learner's weights or TD errors became non-finite or exploded."""


@dataclass(frozen=True)
class QLambdaConfig:
    """Hyperparameters of linear Q(λ); defaults are the paper's (Section 4.1)."""

    alpha: float = 0.3
    gamma: float = 0.9
    lam: float = 0.9
    trace: str = "replacing"  # or "accumulating"
    cut_traces: bool = False  # Watkins' cut after non-greedy actions
    apply: str = "all"  # or "taken" (authors' code)
    init: str = "uniform"  # or "zeros"
    step_cap: bool = True  # α_eff = min(α, 1/‖φ(s)‖²): see the agents.qlearning.qlambda docstring
    max_abs_value: float = 1e6  # |Q| beyond this counts as divergence
    engine: str = "auto"  # "dense", "deferred", or "auto" (deferred when F >= 1000)

    def __post_init__(self) -> None:
        for name in ("alpha", "gamma", "lam"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {v}")
        if self.trace not in ("replacing", "accumulating"):
            raise ValueError(f"trace must be 'replacing' or 'accumulating', got {self.trace!r}")
        if self.apply not in ("all", "taken"):
            raise ValueError(f"apply must be 'all' or 'taken', got {self.apply!r}")
        if self.engine not in ("auto", "dense", "deferred"):
            raise ValueError(f"engine must be 'auto', 'dense' or 'deferred', got {self.engine!r}")
        if self.init not in ("uniform", "zeros"):
            raise ValueError(f"init must be 'uniform' or 'zeros', got {self.init!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def active_sum(W: np.ndarray, phi: np.ndarray, nz: tuple | None = None) -> np.ndarray:
    """Q = W·φ row by row: Σ_f W[b, k, f]·φ[b, f] over the non-zero f of each row, added in ascending f from 0.

    ``W`` (B, K, F), ``phi`` (B, F) → (B, K).  No BLAS: the rounding of a BLAS product depends
    on the kernel OpenBLAS picks for the CPU (Haswell and SkylakeX differ in the last bits),
    and a last-bit difference at a near-tie sends a seeded run elsewhere, so the same seed
    gave different runs on different machines (``docs/deviations.md``, "Results that do not
    depend on the CPU").  This is the order of the compiled loops
    (:func:`agents.qlearning.kernels.q_active`) and of :class:`~agents.qlearning.deferred.DeferredQLambda`
    (``np.add.at`` adds in index order).  ``nz``: ``np.nonzero(phi)`` if the caller has it
    (:func:`agents.features.nonzero_features` otherwise).
    Measured cost: 10–18 µs more per reference step than the matmul (two sums of 4–5 active
    features; B = 1 … 10 agents).
    """
    rows, cols = nonzero_features(phi) if nz is None else nz
    q = np.zeros(W.shape[:2])
    np.add.at(q, rows, W[rows, :, cols] * phi[rows, cols][:, None])
    return q


def _raise_if_diverged(cfg: QLambdaConfig, worst: float) -> None:
    """Divergence check on this step's largest |Q| (|δ| ≤ |r| + 2 max|Q|; NaN fails too)."""
    if not worst <= cfg.max_abs_value:
        raise DivergenceError(f"Q(λ) diverged: max |Q| = {worst!r} > {cfg.max_abs_value:g} "
                              f"(α={cfg.alpha}, trace={cfg.trace}, cut_traces={cfg.cut_traces})")


def _step_size(cfg: QLambdaConfig, rows: np.ndarray, vals: np.ndarray, B: int):
    """α, or with ``step_cap`` the per-agent α_eff = min(α, 1/‖φ(s)‖²) as a (B, 1) column."""
    if not cfg.step_cap:
        return cfg.alpha
    if B == 1:  # one agent: a Python scalar (the same number for binary features; ~10x cheaper)
        return min(cfg.alpha, 1.0 / max(float(np.einsum("i,i->", vals, vals)), 1e-12))  # no BLAS (active_sum)
    sq = np.bincount(rows, weights=vals * vals, minlength=B)  # ‖φ(s)‖² per agent
    return np.minimum(cfg.alpha, 1.0 / np.maximum(sq, 1e-12))[:, None]


class ParallelQLambda:
    """Linear Q(λ) for ``n_agents`` independent agents × ``n_tasks`` tasks (dense engine).

    Parameters
    ----------
    n_agents, n_tasks, n_actions, n_features : int
        Sizes B, T, A, F.  ``W`` and the traces ``E`` have shape (B, T, A, F).
    config : QLambdaConfig
    rng : numpy.random.Generator
        Draws the initial weights (and those of tasks added later).
    """

    #: one agent's step as one compiled call (:mod:`agents.qlearning.single_step`, the same numbers);
    #: ``False`` runs the numpy reference of :meth:`_update_single`
    compiled = True

    def __init__(self, n_agents: int, n_tasks: int, n_actions: int, n_features: int,
                 config: QLambdaConfig = QLambdaConfig(), rng: np.random.Generator | None = None):
        self._sizes(n_agents, n_actions, n_features, config, rng)
        self.W = self._init_weights(int(n_tasks))
        self.E = np.zeros_like(self.W)
        self._alloc()

    # ------------------------------------------------------------------ setup
    def _sizes(self, n_agents, n_actions, n_features, config, rng) -> None:
        """What both engines share: the config, the generator and B, A, F."""
        self.config = config
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.B, self.A, self.F = int(n_agents), int(n_actions), int(n_features)
        self._b = np.arange(self.B)

    def _init_weights(self, n_tasks: int) -> np.ndarray:
        shape = (self.B, n_tasks, self.A, self.F)
        if self.config.init == "zeros":
            return np.zeros(shape)
        return self.rng.random(shape)

    def _alloc(self) -> None:
        self._tmp = np.empty_like(self.W)
        BT, AF = self.B * self.W.shape[1], self.A * self.F
        # (B·T, A·F) views for the single-agent path (W and E are replaced only by add_tasks, which calls _alloc)
        self._W2, self._E2, self._tmp2 = self.W.reshape(BT, AF), self.E.reshape(BT, AF), self._tmp.reshape(BT, AF)
        self._rows = list(zip(self._E2, self._tmp2))  # per-task row views: a scalar multiply per row beats a broadcast column
        # the single-agent path's trace columns: every column of E2 that may hold a non-zero trace is in _idx
        self._state = np.array([0, PRUNE_EVERY], np.int64)  # live columns, steps to the next prune
        self._find_columns()
        self._check_signed_zeros()

    def _find_columns(self) -> None:
        """The live trace columns read off the traces (after the batched update, which does not keep them)."""
        self._live = (self._E2 != 0).any(axis=0)
        live = np.flatnonzero(self._live)
        self._idx_buf = np.zeros(self._live.size, np.int64)
        self._idx_buf[:len(live)] = live
        self._state[0] = len(live)
        self._columns_known = True

    @property
    def _idx(self) -> np.ndarray:
        """The live trace columns of the single-agent path (a view)."""
        return self._idx_buf[:self._state[0]]

    def _check_signed_zeros(self) -> None:
        """Whether a weight is −0.0: then the single-agent path keeps the dense update (see :meth:`_update_single`)."""
        self._negative_zero = bool((np.signbit(self.W) & (self.W == 0)).any())

    @property
    def T(self) -> int:
        return self.W.shape[1]

    def add_tasks(self, n: int = 1) -> None:
        """Append ``n`` newly discovered tasks (fresh weights, zero traces) to every agent."""
        self.W = np.concatenate([self.W, self._init_weights(n)], axis=1)
        self.E = np.concatenate([self.E, np.zeros((self.B, n, self.A, self.F))], axis=1)
        self._alloc()

    def reset_traces(self, mask: np.ndarray | None = None) -> None:
        """Zero the traces of the agents in ``mask`` (all if None) — call at episode start."""
        if mask is None:
            self.E.fill(0.0)
        else:
            self.E[np.asarray(mask, bool)] = 0.0
        if self.B == 1 and (mask is None or np.asarray(mask, bool).any()):
            self._clear_columns()

    def _clear_columns(self) -> None:
        """Every trace of the single agent is 0: no trace column is live."""
        if self._columns_known:
            self._live[self._idx] = False
            self._state[0] = 0

    # ------------------------------------------------------------------ values
    def q(self, phi: np.ndarray) -> np.ndarray:
        """Q of every task and action: (B, T, A) for features ``phi`` (B, F)."""
        B, T = self.B, self.T
        if B == 1 and self.compiled:
            return active_q(self._W2.reshape(T * self.A, self.F), np.asarray(phi[0], np.float64)).reshape(1, T, self.A)
        return active_sum(self.W.reshape(B, T * self.A, self.F), phi).reshape(B, T, self.A)

    def q_task(self, phi: np.ndarray, task: int) -> np.ndarray:
        """Q of one task: (B, A)."""
        if self.B == 1 and self.compiled:
            return active_q(self.W[0, task], np.asarray(phi[0], np.float64))[None]
        return active_sum(self.W[:, task], phi)

    def weights(self, task: int) -> np.ndarray:
        """The (B, A, F) weights of one task (a view: treat it as read-only)."""
        return self.W[:, task]

    def set_weights(self, W: np.ndarray) -> None:
        """Overwrite all weights (B, T, A, F); traces are kept."""
        self.W[...] = W
        self._check_signed_zeros()

    def check_finite(self) -> None:
        """Raise :class:`DivergenceError` if any weight is non-finite."""
        if not np.isfinite(self.W).all():
            bad = np.argwhere(~np.isfinite(self.W).all(axis=(2, 3)))
            raise DivergenceError(f"non-finite Q weights for (agent, task) {bad[:5].tolist()}")

    # ------------------------------------------------------------------ learning
    def update(self, phi: np.ndarray, action: np.ndarray, reward: np.ndarray, phi_next: np.ndarray,
               terminal: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
        """One Q(λ) step for every agent and task; returns the TD errors δ (B, T).

        Parameters
        ----------
        phi, phi_next : (B, F) features of s and s'.
        action : (B,) int, the action taken in s.
        reward : (B, T) reward of each task for this transition.
        terminal : (B, T) bool, s' ends the episode *for that task* (its goal):
            no bootstrap, and that task's traces are cleared afterwards.
        active : (B,) bool or None — agents that did not step (already finished) learn nothing:
            their weights are untouched; their traces decay (time passes for the whole batch).
        """
        cfg = self.config
        if self.B == 1 and active is None and cfg.apply == "all":
            return self._update_single(phi, int(action[0]), reward, phi_next, terminal)
        b, a = self._b, np.asarray(action)
        W, E = self.W, self.E
        self._columns_known = False  # this path writes traces without keeping the single-agent path's columns
        B, T, A, F = W.shape
        terminal = np.asarray(terminal, bool)
        # Q(s, .) and Q(s', .) of every task: (B, T, A, 2)
        Wr, nz = W.reshape(B, T * A, F), nonzero_features(phi)
        qq = np.stack((active_sum(Wr, phi, nz), active_sum(Wr, phi_next)), axis=-1).reshape(B, T, A, 2)
        # divergence: every Q(s, .), Q(s', .) of this step is checked (|δ| ≤ |r| + 2 max|Q|);
        # a NaN reward shows up in the next step's Q values, before anything is returned for storage
        _raise_if_diverged(cfg, np.abs(qq).max())
        q_s = qq[..., 0]
        q_sa = q_s[b, :, a]  # (B, T)
        q_max = qq.max(axis=2)  # (B, T, 2): max_a Q(s, a) and max_a' Q(s', a') in one reduction
        any_term = terminal.any()
        q_next = q_max[..., 1]
        if any_term:
            q_next = np.where(terminal, 0.0, q_next)
        delta = reward + cfg.gamma * q_next - q_sa
        if active is not None:
            active = np.asarray(active, bool)
            delta = np.where(active[:, None], delta, 0.0)

        if cfg.cut_traces:  # Watkins: a non-greedy action for task t cuts t's trace
            cut = q_sa < q_max[..., 0]
            if active is not None:
                cut &= active[:, None]
            if cut.any():
                E[cut] = 0.0

        # trace of the taken action: e_t[a] <- phi (replacing) or += phi (accumulating),
        # written only at the non-zero features (one fancy assignment of shape (k, T))
        rows, cols = nz if active is None else nonzero_features(phi * active[:, None])
        vals = phi[rows, cols]
        acts = a[rows]
        if cfg.trace == "replacing":
            E[rows, :, acts, cols] = vals[:, None]
        else:
            E[rows, :, acts, cols] += vals[:, None]  # (row, col) pairs are unique

        alpha = _step_size(cfg, rows, vals, B)
        step = (alpha * delta).reshape(B * T, 1)
        E2, W2 = E.reshape(B * T, A * F), W.reshape(B * T, A * F)
        if cfg.apply == "all":
            np.multiply(E2, step, out=self._tmp.reshape(B * T, A * F))
            W2 += self._tmp.reshape(B * T, A * F)
        else:
            W[b, :, a] += step.reshape(B, T, 1) * E[b, :, a]

        if active is None and not any_term:
            E2 *= cfg.gamma * cfg.lam
        else:
            # inactive agents' traces decay too (time passes; the production engine's clock is shared)
            decay = np.where(terminal & (True if active is None else active[:, None]), 0.0, cfg.gamma * cfg.lam)
            E2 *= decay.reshape(B * T, 1)
        return delta

    def _update_single(self, phi, a, reward, phi_next, terminal) -> np.ndarray:
        """:meth:`update` for one agent, every agent active: the same arithmetic in the same
        order (bit-identical, ``tests/test_qlearning.py``) with fewer numpy calls — at
        5 tasks × 9 actions × 204 features the per-call overhead, not the arithmetic, is
        most of a step.

        The traces are kept dense (``E``), and beside them the list of the columns of
        ``E`` (an action's feature) that may hold a non-zero trace.  While that list is short
        (a Watkins cut of every task and a trace reset empty it; traces decayed to exactly 0
        leave it every ``PRUNE_EVERY`` steps) ``w ← w + αδe`` and ``e ← γλe`` are computed on those
        columns only: every other trace is exactly 0, so the dense update adds
        ``αδ·0 = ±0`` to its weight, which leaves every weight unchanged bit for bit — a
        weight of −0.0 is the one exception (−0.0 + 0.0 = +0.0), and a non-finite step
        (0·∞ is NaN) the other, so then, or when the list is long, the dense update runs.
        """
        cfg, E = self.config, self.E
        T, A, F = self.W.shape[1], self.A, self.F
        if not self._columns_known:
            self._find_columns()
        if self.compiled:
            return self._update_compiled(phi, a, reward, phi_next, terminal)
        Wr, cols = self._W2.reshape(1, T * A, F), nonzero_features(phi[0])[0]
        qq = np.stack((active_sum(Wr, phi[:1], (np.zeros_like(cols), cols)), active_sum(Wr, phi_next[:1])),
                      axis=-1)[0]  # (T*A, 2)
        _raise_if_diverged(cfg, np.abs(qq).max())
        qq = qq.reshape(T, A, 2)
        q_sa = qq[:, a, 0]  # (T,)
        q_max = qq.max(axis=1)  # (T, 2)
        term = terminal[0] if isinstance(terminal, np.ndarray) and terminal.dtype == bool else np.asarray(terminal, bool)[0]
        any_term = term.any()
        q_next = np.where(term, 0.0, q_max[:, 1]) if any_term else q_max[:, 1]
        delta = reward[0] + cfg.gamma * q_next - q_sa
        E2, W2 = self._E2, self._W2
        if cfg.cut_traces:
            cut = (q_sa < q_max[:, 0]).nonzero()[0].tolist()
            for t in cut:
                E2[t, self._idx] = 0.0  # the rest of the row is 0 already
            if len(cut) == T:
                self._clear_columns()
        vals = phi[0, cols]
        if cfg.trace == "replacing":
            E[0, :, a, cols] = vals[:, None]
        else:
            E[0, :, a, cols] += vals[:, None]
        new = cols + a * F  # the columns of E2 just set
        new = new[~self._live[new]]
        if len(new):
            self._live[new] = True
            n = self._state[0]
            self._idx_buf[n:n + len(new)] = new
            self._state[0] = n + len(new)
        alpha = _step_size(cfg, None, vals, 1)
        steps = (alpha * delta).tolist()
        idx = self._idx
        if (len(idx) * SPARSE_SHARE > A * F or self._negative_zero
                or not all(math.isfinite(x) for x in steps)):  # the dense update (the reference)
            for (e, out), step in zip(self._rows, steps):
                np.multiply(e, step, out=out)
            W2 += self._tmp2
            if any_term:
                E2 *= np.where(term, 0.0, cfg.gamma * cfg.lam)[:, None]
            else:
                E2 *= cfg.gamma * cfg.lam
        else:  # the same products and sums on the live columns only
            Ei = E2[:, idx]
            W2[:, idx] += Ei * np.array(steps)[:, None]
            if any_term:
                E2[:, idx] = Ei * np.where(term, 0.0, cfg.gamma * cfg.lam)[:, None]
            else:
                E2[:, idx] = Ei * (cfg.gamma * cfg.lam)
        self._state[1] -= 1
        if not self._state[1]:  # drop the columns whose traces have all decayed to exactly 0
            self._state[1] = PRUNE_EVERY
            dead = ~(E2[:, idx] != 0).any(axis=0)
            if dead.any():
                self._live[idx[dead]] = False
                kept = idx[~dead]
                self._idx_buf[:len(kept)] = kept
                self._state[0] = len(kept)
        return delta[None, :]

    def _update_compiled(self, phi, a, reward, phi_next, terminal) -> np.ndarray:
        """:meth:`_update_single` in one compiled call (:func:`agents.qlearning.single_step.single_step`):
        the same numbers; α (the step cap's ‖φ‖² is numpy's einsum) is computed here."""
        cfg, T = self.config, self.W.shape[1]
        p, pn = np.asarray(phi[0], np.float64), np.asarray(phi_next[0], np.float64)
        alpha = _step_size(cfg, None, p[nonzero_features(p)[0]], 1)
        delta = np.empty(T)
        worst = single_step(self._W2, self._E2, p, pn, a, np.asarray(reward, np.float64)[0],
                            np.asarray(terminal, bool)[0], cfg.gamma, cfg.gamma * cfg.lam, float(alpha),
                            cfg.cut_traces, cfg.trace == "accumulating", cfg.max_abs_value, self._negative_zero,
                            SPARSE_SHARE, PRUNE_EVERY, self._live, self._idx_buf, self._state, delta)
        _raise_if_diverged(cfg, np.float64(worst))  # the reference's message, to the repr
        return delta[None, :]
