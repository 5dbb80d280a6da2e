"""Compiled (numba) pieces of the four-room world shared by its two compiled loops.

The readable reference of each piece:

* :func:`world_step` — :meth:`evobot_sim.fourroom.world.FourRoomWorld.step` for one agent
  (walls, objects collected once per episode, the goal terminal; φ(s, a, s′) as the index of
  the feature that fires);
* :func:`state_features` — :class:`evobot_sim.fourroom.features.StateFeatures`: the active
  entries of one-hot(cell) ⊕ one-hot(cell) ⊗ remaining objects, all of the one value
  1/√(1 + n_remaining), indices ascending;
* :func:`q_row` — Q(s, ·) = W[a]·φ(s) summed over the active features in ascending order from
  0.0, as :func:`agents.qlearning.dense.active_sum` sums it (``np.add.at``);
* :func:`lane_order` and :func:`lane_dot` — a dense ``np.einsum`` contraction of a weight row
  with φ(s) (SOM advice's and PPR's Q of a stored policy, ``einsum("baf,bf->ba")``): numpy
  reduces a contiguous product with two SIMD lanes, blocks of eight taken as positions 6, 4,
  2, 0 (lane 0) and 7, 5, 3, 1 (lane 1), the tail in pairs, then lane 0 + lane 1 — the order of
  :func:`agents.sf.kernels.npy_dot`.  The products with φ's zeros add ±0 and change nothing
  but the sign of an exact zero, so only the active features are visited, in that order;
* :func:`cosines` — Eq. 1 of Karimpanal & Bouffanais (``agents.similarity.cosine_to_rows``)
  between an agent's flattened target weights and every node of its knowledge base.  Here
  the one number that is *not* the reference's bit for bit: the reference's node·x products
  are a BLAS matrix product (whose rounding depends on the CPU's OpenBLAS kernel); these are
  summed in einsum's lane order (:func:`lane_order`), and |x|² as ``einsum("ij,ij->i")`` sums
  it.  They agree to the last bits; a winner could differ only at a near-tie of two nodes'
  cosines (``tests/test_fourroom_compiled.py`` compares the logs of every arm).

Why here and not in :mod:`agents`: these pieces know the four-room features' shape (one
shared value on the active entries, the cell-major layout), so they belong to the world;
from :mod:`agents` they use only public kernels (:func:`agents.qlearning.kernels.greedy_batch`,
:func:`agents.sf.kernels.npy_dot`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["world_step", "state_features", "q_row", "lane_order", "lane_dot", "cosines", "draw_tie_rows",
           "TINY_NORM"]

#: below this |x| the reference first rescales x (agents.similarity); the compiled loop stops instead
TINY_NORM = 1e-150


@njit(cache=True)
def world_step(cell, coll, b, a, move, obj_at, obj_cls, goal, n_classes):
    """Agent ``b``'s transition under action ``a`` (updates ``cell``, ``coll`` in place).

    Returns the index of the reward feature φ(s, a, s′) that fires (object class k, or
    ``n_classes`` for the goal; −1 for none) and whether the goal was entered (terminal).
    """
    c = cell[b]
    nxt = move[c, a]
    fired = -1
    terminal = False
    if nxt != c:
        o = obj_at[nxt]
        if o >= 0:
            bit = np.int64(1) << o
            if coll[b] & bit == 0:
                coll[b] |= bit
                fired = obj_cls[o]
        if nxt == goal:
            terminal = True
            fired = n_classes
    cell[b] = nxt
    return fired, terminal


@njit(cache=True)
def state_features(cell, coll, b, n_cells, n_obj, act):
    """Active entries of agent ``b``'s state features into ``act`` (ascending); returns (count, value)."""
    c = cell[b]
    act[0] = c
    n = 1
    base = n_cells + c * n_obj
    for i in range(n_obj):
        if coll[b] & (np.int64(1) << i) == 0:
            act[n] = base + i
            n += 1
    v = 1.0 / math.sqrt(1.0 + float(n - 1))  # StateFeatures: 1 / sqrt(1 + n_remaining)
    return n, v


@njit(cache=True)
def q_row(W, b, act, n, v, out):
    """Q(s, ·) of agent ``b`` (W (B, A, F)) at features with active entries ``act[:n]`` of value ``v``."""
    for a in range(W.shape[1]):
        s = 0.0
        for i in range(n):
            s += W[b, a, act[i]] * v
        out[a] = s


@njit(cache=True)
def lane_order(act, n, length, out):
    """``act[:n]`` (ascending indices into a row of ``length``) in einsum's lane order (module docstring)."""
    full = length - length % 8
    k = 0
    i = 0
    while i < n:
        f = act[i]
        if f >= full:  # the tail: pairs, ascending
            out[k] = f
            k += 1
            i += 1
            continue
        j = i
        while j + 1 < n and act[j + 1] < full and act[j + 1] // 8 == f // 8:
            j += 1
        for m in range(j, i - 1, -1):  # one block of eight: descending
            out[k] = act[m]
            k += 1
        i = j + 1


@njit(cache=True)
def lane_dot(M, a, order, n, v):
    """Σ_f M[a, f]·φ_f over the active features ``order[:n]`` (lane order, all of value ``v``)."""
    l0 = 0.0
    l1 = 0.0
    for i in range(n):
        f = order[i]
        if f & 1:
            l1 = M[a, f] * v + l1
        else:
            l0 = M[a, f] * v + l0
    return l0 + l1


@njit(cache=True)
def cosines(x, nodes_t, norms, n_nodes, d0, d1, out):
    """Eq. 1 between ``x`` (D,) and the nodes (columns of ``nodes_t`` (D, N)); returns (winner, |x|).

    ``out[:n_nodes]`` the cosines (0 where a norm is 0; clipped to [−1, 1]); the winner is the
    first maximum.  Returns winner −1 if 0 < |x| < :data:`TINY_NORM` (the reference rescales x).
    """
    D = x.shape[0]
    full = D - D % 8
    for m in range(n_nodes):
        d0[m] = 0.0
        d1[m] = 0.0
    s0 = 0.0
    s1 = 0.0
    for blk in range(0, full, 8):
        for o in (6, 4, 2, 0):
            f = blk + o
            x0 = x[f]
            x1 = x[f + 1]
            if x0 != 0.0:
                s0 = x0 * x0 + s0
                for m in range(n_nodes):
                    d0[m] = x0 * nodes_t[f, m] + d0[m]
            if x1 != 0.0:
                s1 = x1 * x1 + s1
                for m in range(n_nodes):
                    d1[m] = x1 * nodes_t[f + 1, m] + d1[m]
    for f in range(full, D):
        xf = x[f]
        if xf != 0.0:
            if (f - full) & 1:
                s1 = xf * xf + s1
                for m in range(n_nodes):
                    d1[m] = xf * nodes_t[f, m] + d1[m]
            else:
                s0 = xf * xf + s0
                for m in range(n_nodes):
                    d0[m] = xf * nodes_t[f, m] + d0[m]
    xn = math.sqrt(s0 + s1)
    if 0.0 < xn < TINY_NORM:
        return -1, xn
    win = 0
    for m in range(n_nodes):
        den = xn * norms[m]
        c = (d0[m] + d1[m]) / den if den > 0.0 else 0.0
        c = max(-1.0, min(1.0, c))
        out[m] = c
        if c > out[win]:
            win = m
    return win, xn


@njit(cache=True)
def draw_tie_rows(q, rows, n_rows, rng, out):
    """The tie draw of :func:`agents.exploration.strategies.greedy_actions` on a block of ``q.shape[0]`` rows.

    One (B, A) block of uniforms in row order; ``out[b]`` ← argmax of u·(q[b] == max q[b]) for
    the rows listed in ``rows[:n_rows]`` (the others' draws are consumed and unused).
    """
    B, A = q.shape
    k = 0
    for b in range(B):
        use = k < n_rows and rows[k] == b
        m = q[b, 0]
        for j in range(1, A):
            if q[b, j] > m:
                m = q[b, j]
        best, best_v = 0, -1.0
        for j in range(A):
            u = rng.random()
            if use:
                v = u if q[b, j] == m else 0.0
                if v > best_v:
                    best, best_v = j, v
        if use:
            out[b] = best
            k += 1
