"""Compiled (numba) kernels of linear Q(λ) and greedy action selection over binary features.

The readable reference is :mod:`agents.qlearning.dense` (the update) and
:mod:`agents.exploration.strategies` (greedy ties, ε-greedy, SOM advice); this module does the same
arithmetic, one agent and one transition at a time, for loops that run millions of
steps (the 2D study at the paper's scale, :mod:`evobot_sim.paper2d.fast_learn`).  It knows
nothing of physics: features arrive as the indices of their active (= 1.0) entries.

What is the same as the reference
    * **The random stream.**  Kernels receive the caller's ``numpy.random.Generator``;
      numba's Generator methods read and advance the *same* bit generator state as numpy
      (``rng.random()`` is numpy's ``next_double``; ``rng.integers(0, A, size=B)`` is
      numpy's buffered bounded fill), and the kernels draw exactly the numbers the
      reference draws, in the same order: :func:`greedy_batch` draws a (B, A) block only
      when some row of the batch has a tie (:func:`agents.exploration.strategies.greedy_actions`).
    * **The update** (Sutton & Barto's Watkins/Peng Q(λ), :mod:`agents.qlearning.qlambda`)::

          δ   = r + γ (1 − terminal) max_a' Q(s', a') − Q(s, a)
          e   ← 0                     if cut_traces and a is not greedy   (Watkins' cut)
          e[a, f] ← 1 for the active features f of s          (replacing traces)
          w   ← w + α_eff δ e,  α_eff = min(α, 1/‖φ(s)‖²)    (the step cap, a documented deviation)
          e   ← 0 if terminal else γλ e

      in the reference's floating-point order: ``(r + γ q') − q``, ``(α δ)·e``, then ``w +=``.
    * **Q(s, ·)**, summed over the active features in ascending index order from 0.0, as the
      reference sums it (:func:`agents.qlearning.dense.active_sum`; until 2026-12-24 the
      reference used a BLAS matmul, whose grouping of the products depends on the CPU's
      OpenBLAS kernel, and the two sums could differ in the last bit).

What differs
    * **Traces are sparse** (a list of the (action, feature) entries that are non-zero)
      instead of the dense (A, F) array: the same values, multiplied by γλ in the same
      order.  An entry is dropped (set to exactly 0) once it falls to ``trace_floor`` or
      below.  With ``trace_floor = 0`` that is exactly when the dense array holds 0.0,
      after ~3500 decays through subnormal floats (which cost ~7x a normal multiply here,
      in numpy as well).  The default :data:`TRACE_FLOOR` = 1e-30 (a deviation,
      ``docs/deviations.md``) changes a weight by at most
      α|δ|·1e-30/(1 − γλ) ≈ 3e-28 over the rest of the episode — less than half an ulp of
      any weight larger than ~1e-12 in magnitude, i.e. in practice not at all: measured,
      the weights and logs are bit-identical to ``trace_floor = 0`` on the benchmark's
      seeds, and the step is ~4x faster at ε = 1 (``evobot-sim bench kernel``).

Sparse traces of B agents (all int64/float64 arrays, owned by :class:`SparseTraces`)::

    slot[b, j]   position of flat entry j = a·F + f in agent b's list, or −1
    idx[b, s]    flat entry of list position s;   val[b, s] its trace value
    n[b]         length of agent b's list
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["TRACE_FLOOR", "leaf", "SparseTraces", "clear_traces_of", "decay_trace", "drop_trace", "greedy_batch", "q_active", "qlambda_step", "set_trace", "traces_clear"]

#: traces at or below this are set to exactly 0 (dropped); see the module docstring
TRACE_FLOOR = 1e-30

#: The decorator of a compiled *leaf*: a kernel that allocates nothing, compiled without numba's
#: reference counting, so its array arguments are borrowed from the caller.  A call then costs
#: no pair of atomic count updates per array argument — in a step called once per agent, with
#: ten or more arrays, those cost several times the arithmetic.  The arithmetic is unchanged.
leaf = njit(cache=True, _nrt=False)


class SparseTraces:
    """The eligibility traces of ``B`` agents over ``A·F`` weights, as per-agent lists."""

    def __init__(self, n_agents: int, n_weights: int):
        self.slot = np.full((n_agents, n_weights), -1, np.int64)
        self.idx = np.zeros((n_agents, n_weights), np.int64)
        self.val = np.zeros((n_agents, n_weights))
        self.n = np.zeros(n_agents, np.int64)

    def clear(self, mask: np.ndarray | None = None) -> None:
        """Zero the traces of the agents in ``mask`` (all if None): a new episode."""
        m = np.ones(len(self.n), bool) if mask is None else np.asarray(mask, bool)
        traces_clear(self.slot, self.idx, self.n, m)

    def dense(self, b: int, n_actions: int, n_features: int) -> np.ndarray:
        """Agent ``b``'s traces as the reference's dense (A, F) array (for tests)."""
        E = np.zeros(n_actions * n_features)
        k = self.n[b]
        E[self.idx[b, :k]] = self.val[b, :k]
        return E.reshape(n_actions, n_features)


@leaf
def traces_clear(slot, idx, n, mask):
    """e ← 0 for the agents in ``mask`` (episode start, terminal step, Watkins' cut)."""
    for b in range(n.shape[0]):
        if mask[b]:
            for s in range(n[b]):
                slot[b, idx[b, s]] = -1
            n[b] = 0


@leaf
def clear_traces_of(slot, idx, n, b):
    """Empty agent ``b``'s sparse trace list (every entry's slot back to -1)."""
    for s in range(n[b]):
        slot[b, idx[b, s]] = -1
    n[b] = 0


@njit(cache=True)
def greedy_batch(q, rng, out):
    """Row-wise argmax of ``q`` (B, A) with uniform tie-breaking: :func:`agents.exploration.strategies.greedy_actions`.

    The first maximum of each row; if *any* row has a tie, one (B, A) block of uniforms is
    drawn and every row takes the argmax of ``u * (q == max)`` — the reference's numbers,
    from the same generator state.
    """
    B, A = q.shape
    any_tie = False
    for b in range(B):
        best = 0
        for j in range(1, A):
            if q[b, j] > q[b, best]:
                best = j
        out[b] = best
        m = q[b, best]
        c = 0
        for j in range(A):
            if q[b, j] == m:
                c += 1
        if c > 1:
            any_tie = True
    if any_tie:
        for b in range(B):
            m = q[b, out[b]]
            best, best_v = 0, -1.0
            for j in range(A):
                u = rng.random()
                v = u if q[b, j] == m else 0.0
                if v > best_v:
                    best, best_v = j, v
            out[b] = best
    return any_tie


@njit(cache=True)
def q_active(W, b, act, n_act, out_row):
    """Q(s, ·) of agent ``b`` (weights W (B, A, F)) at binary features with active indices ``act[:n_act]``.

    Summed in ascending feature order from 0.0, as :func:`agents.qlearning.dense.active_sum` sums it.
    """
    A = W.shape[1]
    for a in range(A):
        s = 0.0
        for i in range(n_act):
            s += W[b, a, act[i]]
        out_row[a] = s


@njit(cache=True, inline="always")  # a hot-loop helper: inlined, not called
def set_trace(b, j, accumulating, slot, idx, val, n):
    """e[j] ← 1 in agent ``b``'s sparse trace list (a new entry if absent; += 1 if ``accumulating``)."""
    s = slot[b, j]
    if s < 0:
        s = n[b]
        slot[b, j] = s
        idx[b, s] = j
        val[b, s] = 1.0
        n[b] = s + 1
    elif accumulating:
        val[b, s] += 1.0
    else:
        val[b, s] = 1.0


@njit(cache=True, inline="always")  # a hot-loop helper: inlined, not called
def decay_trace(b, s, decay, trace_floor, slot, idx, val, n):
    """e ← γλ e for entry ``s`` of agent ``b``'s list, dropped (:func:`drop_trace`) at or below the floor."""
    v = val[b, s] * decay
    if v <= trace_floor and v >= -trace_floor:
        drop_trace(b, s, slot, idx, val, n)
    else:
        val[b, s] = v


@leaf
def drop_trace(b, s, slot, idx, val, n):
    """Remove entry ``s`` of agent ``b``'s sparse trace list (swap with the last entry; ``slot`` maps back)."""
    last = n[b] - 1
    slot[b, idx[b, s]] = -1
    if s != last:
        jl = idx[b, last]
        idx[b, s] = jl
        val[b, s] = val[b, last]
        slot[b, jl] = s
    n[b] = last


@leaf
def qlambda_step(W, b, a, act, n_act, q_s, q_next, reward, terminal, alpha, gamma, gl, cut_traces, step_cap,
                 accumulating, trace_floor, slot, idx, val, n):
    """One Q(λ) update of agent ``b`` (W (B, A, F), sparse traces); returns δ.

    ``q_s``, ``q_next`` are Q(s, ·) and Q(s', ·) (A,) from the same weights; ``act[:n_act]``
    are the active features of s (value 1.0); ``gl`` is γλ as the reference computes it
    (``gamma * lam``).  The divergence check is the caller's (on the same q values).
    """
    A, F = W.shape[1], W.shape[2]
    # δ = r + γ (1 − terminal) max_a' Q(s', a') − Q(s, a)
    qmax_next = q_next[0]
    qmax_s = q_s[0]
    for j in range(1, A):
        if q_next[j] > qmax_next:
            qmax_next = q_next[j]
        if q_s[j] > qmax_s:
            qmax_s = q_s[j]
    qn = 0.0 if terminal else qmax_next
    delta = reward + gamma * qn - q_s[a]
    # Watkins: a non-greedy action cuts the trace
    if cut_traces and q_s[a] < qmax_s:
        clear_traces_of(slot, idx, n, b)
    # e[a, f] ← φ_f (= 1) at the active features (replacing; or += for accumulating)
    for i in range(n_act):
        set_trace(b, a * F + act[i], accumulating, slot, idx, val, n)
    # α_eff = min(α, 1/‖φ‖²) with ‖φ‖² = the number of active features
    a_eff = alpha
    if step_cap:
        sq = max(float(n_act), 1e-12)
        a_eff = min(alpha, 1.0 / sq)
    step = a_eff * delta
    Wb = W[b].reshape(A * F)  # a view of the C-contiguous agent block
    decay = 0.0 if terminal else gl
    s = n[b] - 1
    while s >= 0:  # w += (α δ) e; e ← γλ e, dropping entries at or below the floor
        j = idx[b, s]
        Wb[j] += val[b, s] * step
        decay_trace(b, s, decay, trace_floor, slot, idx, val, n)
        s -= 1
    return delta
