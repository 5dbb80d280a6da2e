"""One agent's Q(λ) step over many features, compiled: the dense engine's numbers in one call.

:meth:`agents.qlearning.dense.ParallelQLambda._update_single` is the reference (the update of
:mod:`agents.qlearning.qlambda` for one agent and T tasks, its trace columns kept live);
:func:`single_step` makes the same floating-point operations in the same order, in one
compiled call instead of some twenty numpy calls — what a robot target run pays per control
step, between two physics steps that leave the caches cold.

The same numbers, because every operation is the reference's, elementwise:

* Q(s, ·) and Q(s′, ·): for every (task, action) row k, ``0.0 + W[k, f₁]φ(f₁) + W[k, f₂]φ(f₂) + …``
  over the active features in ascending order — :func:`agents.qlearning.dense.active_sum`'s
  ``np.add.at`` order;
* the divergence test on max |Q| over both (nothing is written when it fails; the caller raises);
* ``δ_t = (r_t + γ q′_t) − Q_t(s, a)`` with ``q′_t = 0`` at a terminal task, Watkins' cut
  where ``Q_t(s, a) < max_a Q_t(s, ·)``;
* the trace write ``e_t[a, f] ← φ(f)`` (or ``+=``), then ``w ← w + (αδ_t)·e`` and
  ``e ← e·γλ`` (``e·0`` at a terminal task) on the live columns, or on every column when the
  reference would take its dense branch (a −0.0 weight, a non-finite step, a long list);
* α is the caller's (the step cap's ‖φ‖² is numpy's ``einsum``, whose summation order is its own).

:func:`active_q` is the greedy action's Q(s, ·) of one agent the same way.

No fast-math: numba leaves a product and a sum two roundings (no fused multiply-add), as numpy
does.  ``tests/test_single_step.py`` runs both on long random streams and requires identical
TD errors, weights, traces and live columns.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["active_q", "single_step"]


@njit(cache=True)
def single_step(W2, E2, phi, phi_next, a, reward, term, gamma, gl, alpha, cut_traces, accumulating,
                max_abs, negative_zero, sparse_share, prune_every, live, idx, state, delta):
    """One Q(λ) step of one agent over T tasks, in place; returns max |Q| of the step.

    ``W2``, ``E2`` (T, A·F) weights and traces; ``phi``, ``phi_next`` (F,) features; ``reward``
    (T,), ``term`` (T,) bool; ``live`` (A·F,) bool and ``idx`` (A·F,) int64, its first
    ``state[0]`` entries the live trace columns; ``state[1]`` steps to the next prune; ``delta``
    (T,) receives δ.  If max |Q| is not ≤ ``max_abs`` (or is NaN) nothing is written.
    """
    T, AF = W2.shape
    F = phi.shape[0]
    A = AF // F
    K = T * A
    # Q(s, ·) and Q(s', ·): row k = t·A + b of W2 reshaped (T·A, F) is W2[t, b·F : (b+1)·F]
    q_s = np.zeros(K)
    q_n = np.zeros(K)
    n_act = 0
    for f in range(F):
        v = phi[f]
        if v != 0:
            n_act += 1
            for k in range(K):
                q_s[k] += W2[k // A, (k % A) * F + f] * v
    for f in range(F):
        v = phi_next[f]
        if v != 0:
            for k in range(K):
                q_n[k] += W2[k // A, (k % A) * F + f] * v
    worst = 0.0
    for k in range(K):
        x, y = abs(q_s[k]), abs(q_n[k])
        if x != x or y != y:
            return np.nan
        worst = max(worst, x, y)
    if not worst <= max_abs:
        return worst
    # δ per task, Watkins' cut
    n = state[0]
    cut_all = cut_traces
    for t in range(T):
        q_sa = q_s[t * A + a]
        m_s, m_n = q_s[t * A], q_n[t * A]
        for b in range(1, A):
            m_s = max(m_s, q_s[t * A + b])
            m_n = max(m_n, q_n[t * A + b])
        q_next = 0.0 if term[t] else m_n
        delta[t] = reward[t] + gamma * q_next - q_sa
        if cut_traces:
            if q_sa < m_s:
                for j in range(n):
                    E2[t, idx[j]] = 0.0
            else:
                cut_all = False
    if cut_traces and cut_all:
        for j in range(n):
            live[idx[j]] = False
        n = 0
    # the trace of the taken action at the active features of s
    for f in range(F):
        v = phi[f]
        if v != 0:
            c = a * F + f
            for t in range(T):
                if accumulating:
                    E2[t, c] += v
                else:
                    E2[t, c] = v
            if not live[c]:
                live[c] = True
                idx[n] = c
                n += 1
    finite = True
    for t in range(T):
        s = alpha * delta[t]
        if not (s - s == 0.0):  # inf or NaN
            finite = False
    if n * sparse_share > AF or negative_zero or not finite:
        for t in range(T):
            s = alpha * delta[t]
            g = 0.0 if term[t] else gl
            for c in range(AF):
                W2[t, c] += E2[t, c] * s
            for c in range(AF):
                E2[t, c] *= g
    else:
        for t in range(T):
            s = alpha * delta[t]
            g = 0.0 if term[t] else gl
            for j in range(n):
                c = idx[j]
                e = E2[t, c]
                W2[t, c] += e * s
                E2[t, c] = e * g
    state[1] -= 1
    if state[1] == 0:  # drop the columns whose traces have all decayed to exactly 0, keeping the order
        state[1] = prune_every
        m = 0
        for j in range(n):
            c = idx[j]
            alive = False
            for t in range(T):
                if E2[t, c] != 0:
                    alive = True
            if alive:
                idx[m] = c
                m += 1
            else:
                live[c] = False
        n = m
    state[0] = n
    return worst


@njit(cache=True)
def active_q(Wk, phi):
    """Q of every row k of ``Wk`` (K, F) at features ``phi`` (F,): ``0.0 + Wk[k, f₁]φ(f₁) + …`` over the
    active features in ascending order — :func:`agents.qlearning.dense.active_sum` for one agent."""
    K, F = Wk.shape
    q = np.zeros(K)
    for f in range(F):
        v = phi[f]
        if v != 0:
            for k in range(K):
                q[k] += Wk[k, f] * v
    return q
