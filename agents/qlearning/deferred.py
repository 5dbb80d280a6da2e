"""Linear Q(λ) with deferred traces: the engine for many features (see :mod:`agents.qlearning.qlambda`).

Per weight it keeps the trace value ``C`` at its last touch τ and the running sum
``S_t = Σ_{k≤t} α_k δ_k (γλ)^k`` at that time; the weight's pending change is
``C (γλ)^{-τ} (S_t − S_τ)``, exact because a trace only decays between touches.  A step
reads and writes only the weights of the active features of s and s'; pending changes are
folded in every ``rebase`` steps (so (γλ)^{-τ} ≤ 1e3), at a terminal transition, a
Watkins cut or a trace reset, and whenever all weights are read.
"""

from __future__ import annotations

import numpy as np

from agents.features import nonzero_features
from agents.qlearning.dense import ParallelQLambda, QLambdaConfig, _raise_if_diverged, _step_size

__all__ = ["DeferredQLambda"]


class DeferredQLambda(ParallelQLambda):
    """Linear Q(λ) for ``n_agents`` agents × ``n_tasks`` tasks with deferred traces (same API as ParallelQLambda).

    Parameters
    ----------
    n_agents, n_tasks, n_actions, n_features : int
        Sizes B, T, A, F.  :attr:`W` and :attr:`E` have shape (B, T, A, F).
    config : QLambdaConfig
    rng : numpy.random.Generator
        Draws the initial weights (and those of tasks added later).
    """

    def __init__(self, n_agents: int, n_tasks: int, n_actions: int, n_features: int,
                 config: QLambdaConfig = QLambdaConfig(), rng: np.random.Generator | None = None):
        self._sizes(n_agents, n_actions, n_features, config, rng)
        self.g = config.gamma * config.lam  # trace decay per step
        # rebase period: (γλ)^-K ≤ 1e3 keeps the deferred sums well conditioned (32 steps at γλ = 0.81)
        self.rebase = 1 if self.g < 1e-3 else int(min(64, max(1, np.floor(3.0 / -np.log10(self.g))))) if self.g < 1 else 64
        self._gneg = self.g ** -np.arange(self.rebase + 1.0) if self.g > 0 else np.ones(self.rebase + 1)
        self._Ws = self._init_weights(int(n_tasks))  # stored weights (pending changes not yet folded in)
        self._alloc()

    # ------------------------------------------------------------------ setup
    def _alloc(self) -> None:
        shape = self._Ws.shape
        self._C = np.zeros(shape)  # trace value at the last touch
        self._Sb = np.zeros(shape)  # running sum S at the last touch
        self._tau = np.zeros((self.B, self.A, self.F), np.int64)  # last touch step (since rebase)
        self._S = np.zeros(shape[:3])  # (B, T, A) running sums Σ α δ (γλ)^k
        self._k = 0  # steps since the last rebase

    @property
    def T(self) -> int:
        return self._Ws.shape[1]

    def _pending(self, t=slice(None)) -> np.ndarray:
        """Pending weight changes C (γλ)^-τ (S − S_τ) of every agent for tasks ``t`` (dense)."""
        gneg = self._gneg[self._tau][:, None] if isinstance(t, slice) else self._gneg[self._tau]
        return self._C[:, t] * gneg * (self._S[:, t][..., None] - self._Sb[:, t])

    def _flush(self, b=slice(None), t=slice(None)) -> None:
        """Fold the pending changes of agents ``b`` × tasks ``t`` (slices, or paired index arrays)
        into the stored weights.  Trace values are unchanged (S_τ is moved to S)."""
        C = self._C[b, t]
        if not C.any():
            return
        gneg = self._gneg[self._tau[b]]
        if isinstance(t, slice):
            gneg = gneg[:, None]
        S = self._S[b, t][..., None]
        self._Ws[b, t] += C * gneg * (S - self._Sb[b, t])
        self._Sb[b, t] = S

    def _clear(self, b, t) -> None:
        """Flush, then zero the traces of agents ``b`` × tasks ``t`` (terminal, Watkins cut, reset)."""
        self._flush(b, t)
        self._C[b, t] = 0.0

    def _rebase(self) -> None:
        """Fold everything in and restart the clock: C ← current trace value, τ = 0, S = 0."""
        self._flush()
        self._C *= (self.g ** (self._k - self._tau))[:, None] if self.g > 0 else 0.0
        self._tau.fill(0)
        self._S.fill(0.0)
        self._Sb.fill(0.0)
        self._k = 0

    def add_tasks(self, n: int = 1) -> None:
        """Append ``n`` newly discovered tasks (fresh weights, zero traces) to every agent."""
        W = self.W
        self._Ws = np.concatenate([W, self._init_weights(n)], axis=1)
        self._alloc()

    def reset_traces(self, mask: np.ndarray | None = None) -> None:
        """Zero the traces of the agents in ``mask`` (all if None) — call at episode start."""
        self._clear(slice(None) if mask is None else np.flatnonzero(mask), slice(None))

    # ------------------------------------------------------------------ weights and values
    @property
    def W(self) -> np.ndarray:
        """All weights (B, T, A, F), with every pending change folded in (a fresh array)."""
        return self._Ws + self._pending()

    @property
    def E(self) -> np.ndarray:
        """The eligibility traces (B, T, A, F) as the next step will use them (a fresh array)."""
        return self._C * (self.g ** (self._k - self._tau))[:, None] if self.g > 0 else self._C * (self._k == self._tau)[:, None]

    def set_weights(self, W: np.ndarray) -> None:
        """Overwrite all weights (B, T, A, F); traces are kept."""
        self._flush()
        self._Ws[...] = W

    def weights(self, task: int) -> np.ndarray:
        """The (B, A, F) weights of one task (a fresh array with pending changes folded in)."""
        return self._Ws[:, task] + self._pending(task)

    def _gather(self, rows: np.ndarray, cols: np.ndarray, t=slice(None)) -> np.ndarray:
        """Effective weights W[rows, t, :, cols] → (k, T, A) (or (k, A) for one task)."""
        Ws, C, Sb, S = self._Ws[rows, t, :, cols], self._C[rows, t, :, cols], self._Sb[rows, t, :, cols], self._S[rows, t]
        gneg = self._gneg[self._tau[rows, :, cols]]  # (k, A)
        if not isinstance(t, slice):
            return Ws + C * gneg * (S - Sb)
        return Ws + C * gneg[:, None, :] * (S - Sb)

    def _q_sparse(self, rows, cols, vals, t=slice(None)) -> np.ndarray:
        G = self._gather(rows, cols, t) * vals.reshape((-1,) + (1,) * (2 if isinstance(t, slice) else 1))
        q = np.zeros((self.B,) + G.shape[1:])
        np.add.at(q, rows, G)
        return q

    def q(self, phi: np.ndarray) -> np.ndarray:
        """Q of every task and action: (B, T, A) for features ``phi`` (B, F)."""
        rows, cols = nonzero_features(phi)
        return self._q_sparse(rows, cols, phi[rows, cols])

    def q_task(self, phi: np.ndarray, task: int) -> np.ndarray:
        """Q of one task: (B, A)."""
        rows, cols = nonzero_features(phi)
        return self._q_sparse(rows, cols, phi[rows, cols], task)

    # ------------------------------------------------------------------ learning
    def update(self, phi: np.ndarray, action: np.ndarray, reward: np.ndarray, phi_next: np.ndarray,
               terminal: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
        """One Q(λ) step; same contract as :meth:`ParallelQLambda.update`."""
        cfg, a = self.config, np.asarray(action)
        B = self.B
        terminal = np.asarray(terminal, bool)
        rows, cols = nonzero_features(phi)
        vals = phi[rows, cols]
        rows2, cols2 = nonzero_features(phi_next)
        q_s = self._q_sparse(rows, cols, vals)  # (B, T, A)
        q_n = self._q_sparse(rows2, cols2, phi_next[rows2, cols2])
        # divergence: every Q(s, .), Q(s', .) of this step is checked (|δ| ≤ |r| + 2 max|Q|);
        # a NaN reward shows up in the next step's Q values, before anything is returned for storage
        _raise_if_diverged(cfg, max(np.abs(q_s).max(initial=0.0), np.abs(q_n).max(initial=0.0)))
        q_sa = q_s[self._b, :, a]  # (B, T)
        q_next = np.where(terminal, 0.0, q_n.max(axis=2))
        delta = reward + cfg.gamma * q_next - q_sa
        if active is not None:
            active = np.asarray(active, bool)
            delta = np.where(active[:, None], delta, 0.0)
            keep = active[rows]
            rows, cols, vals = rows[keep], cols[keep], vals[keep]

        if cfg.cut_traces:  # Watkins: a non-greedy action for task t cuts t's trace
            cut = q_sa < q_s.max(axis=2)
            if active is not None:
                cut &= active[:, None]
            if cut.any():
                self._clear(*np.nonzero(cut))

        # touch the taken action's active features: fold their pending change in, then set the trace
        k, acts = self._k, a[rows]
        Ws_old = self._gather(rows, cols)[np.arange(len(rows)), :, acts]  # (n, T) effective weights
        self._Ws[rows, :, acts, cols] = Ws_old
        cur = self._C[rows, :, acts, cols] * (self.g ** (k - self._tau[rows, acts, cols]))[:, None] if self.g > 0 else 0.0
        self._C[rows, :, acts, cols] = vals[:, None] if cfg.trace == "replacing" else cur + vals[:, None]
        self._Sb[rows, :, acts, cols] = self._S[rows, :, acts]
        self._tau[rows, acts, cols] = k

        alpha = _step_size(cfg, rows, vals, B)
        inc = alpha * delta * (self.g**k if self.g > 0 else 1.0)  # (B, T)
        if cfg.apply == "all":
            self._S += inc[:, :, None]
        else:
            self._S[self._b, :, a] += inc

        ended = terminal if active is None else terminal & active[:, None]
        if ended.any():
            self._clear(*np.nonzero(ended))
        self._k += 1
        if self._k >= self.rebase or self.g == 0:
            self._rebase()
        return delta
