"""The GPI policy's greedy evaluation (:func:`evobot_sim.paper2d.sfql.evaluate_gpi`), compiled.

:func:`evaluate_gpi_compiled` is :func:`~evobot_sim.paper2d.sfql.evaluate_gpi` number for
number — the paper's protocol (random starts × a horizon, greedy, "contains" goals) of the
policy argmax_a max_j W_j[a]·φ(s) — as :func:`~evobot_sim.paper2d.greedy_rollouts.evaluate_greedy_compiled`
is the world's greedy evaluation: the Q rows and the tabulated stimulus rows come from the
reference's own :class:`~evobot_sim.paper2d.world._SparseLinearQ` (of all R·J weight
matrices), Q_j is summed in the reference's order and the max over j taken per action as
``np.maximum`` does, the start points and tie draws come from ``rng`` in the reference's
order, and the mean over the starts is numpy's.  ``tests/test_sfql_kernel.py`` checks it.
At the paper's scale (10 runs × 1000 episodes × 5 tasks, one evaluation after every
episode) the numpy evaluation would take longer than the compiled learning itself.
"""

from __future__ import annotations


import numpy as np
from numba import njit

from agents.qlearning.kernels import greedy_batch

from evobot_sim.paper2d.world_kernel import active_features, evaluation_inputs, rollout_starts, step_live

__all__ = ["evaluate_gpi_compiled"]


def evaluate_gpi_compiled(world, W, spec, patterns, rng, n_starts: int = 100, horizon: int = 100) -> np.ndarray:
    """:func:`~evobot_sim.paper2d.sfql.evaluate_gpi` compiled; W (R, J, A, F) → (R,).  No obstacle boxes."""
    W = np.asarray(W, dtype=np.float64)
    R, J, A, F = W.shape
    q_of, feat, req, arena = evaluation_inputs(world, spec, W.reshape(R * J, A, F), patterns, R, n_starts)
    env_rows = q_of.env_rows if q_of.n_env else np.zeros((1, world.n_actions))
    ret = _evaluate_gpi(q_of.rows, env_rows, q_of.F, J, q_of.n_env, *feat, req, *arena, R, n_starts, horizon, rng)
    return ret.reshape(R, n_starts).mean(axis=1)


@njit(cache=True)
def _evaluate_gpi(rows, env_rows, F, J, n_env, onehot, low, scale, top, offset, req, moves, free_lo, free_hi, centers,
                  radii, rewards, R, n_starts, horizon, rng):
    """The rollouts of :func:`evaluate_gpi_compiled`: each rollout's return (R·n_starts,)."""
    N = R * n_starts
    A = rows.shape[1]
    pos, bits, n_req = rollout_starts(N, req, free_lo, free_hi, centers, radii, rng)
    live = np.arange(N)
    n_live = N
    ret = np.zeros(N)
    q = np.zeros((N, A))
    acts = np.zeros(N, np.int64)
    act = np.zeros(8, np.int64)
    qj = np.zeros(A)
    for _ in range(horizon):
        for jj in range(n_live):
            i = live[jj]
            na = active_features(pos, bits, i, low, scale, top, offset, onehot, 0, act)  # the state rows only
            code = 0
            if n_env:
                for s in range(n_env):
                    if bits[i, s] != 0.0:
                        code += 1 << s
            base = (i // n_starts) * J
            for j in range(J):  # Q_j(s, ·) as _SparseLinearQ sums it (state rows in order, then the stimulus row)
                r0 = (base + j) * F
                for a in range(A):
                    qj[a] = rows[r0 + act[0], a]
                for m in range(1, na):
                    for a in range(A):
                        qj[a] += rows[r0 + act[m], a]
                if n_env:
                    e0 = (base + j) * (1 << n_env) + code
                    for a in range(A):
                        qj[a] += env_rows[e0, a]
                if j == 0:
                    for a in range(A):
                        q[jj, a] = qj[a]
                else:  # np.maximum(q, q_j): the larger, NaN-propagating
                    for a in range(A):
                        if qj[a] > q[jj, a] or qj[a] != qj[a]:
                            q[jj, a] = qj[a]
        greedy_batch(q[:n_live], rng, acts[:n_live])
        n_live = step_live(live, n_live, acts, pos, bits, moves, free_lo, free_hi, centers, radii, req, n_req, rewards,
                           ret)
        if n_live == 0:
            break
    return ret
