"""The four-room study's Q-learning arms, compiled: the steps of :func:`agents.episodes.learn` between episode ends.

:func:`run_q_steps` runs every step of B one-step linear Q-learners (the dense engine of
:mod:`agents.qlearning.dense` at λ = 0) on :class:`evobot_sim.fourroom.task_env.FourRoomTaskEnv`
until some agent's episode ends or the task's transition budget is spent, with the
exploration of one arm (``mode``):

====  =====================================================================================
0     ε-greedy (:class:`agents.exploration.EpsilonGreedy`; ε = 0 is the greedy arm)
1     SOM advice, the winner searched at every step (:class:`agents.exploration.SOMAdvice`, Algorithm 2)
2     ε-β-greedy (:class:`agents.exploration.EpsilonBetaGreedy`)
3     similarity-gated advice (:class:`agents.exploration.SimilarityGatedAdvice`)
4     π-reuse of PPR, one :class:`agents.exploration.PolicyReuse` per agent (the study's ``PerAgent``)
====  =====================================================================================

The reference's arithmetic, in its order (:mod:`evobot_sim.fourroom.kernels` for the sums):
Q(s, ·) and Q(s′, ·) from the weights before the update; δ = (r + γ max Q(s′, ·)) − Q(s, a)
(γ·0 at the goal); the step cap α_eff = min(α, 1/max(‖φ(s)‖², 1e-12)) with ‖φ‖² summed as
``np.bincount`` sums it; W[a, f] += φ_f·(α_eff δ).  The random draws are the reference's, in
its order: the batch's greedy tie block (:func:`agents.qlearning.kernels.greedy_batch`), B
uniforms, B random actions (ε-greedy, ε-β-greedy), the advice's tie block — which needs the
winner of *every* agent whose advised row could tie, so an agent that is not advised has its
winner searched only when some node of its knowledge base ties at its state; PPR draws agent
by agent (its tie draws, its uniform, its random action, its reuse uniform).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agents.qlearning.kernels import greedy_batch
from agents.sf.kernels import npy_dot
from evobot_sim.fourroom.kernels import cosines, draw_tie_rows, lane_dot, lane_order, q_row, state_features, world_step

__all__ = ["run_q_steps", "EPSILON_GREEDY", "SOM_ADVICE", "EPSILON_BETA", "GATED", "REUSE_MODE"]

EPSILON_GREEDY, SOM_ADVICE, EPSILON_BETA, GATED, REUSE_MODE = 0, 1, 2, 3, 4
_GREEDY, _RANDOM, _ADVICE, _REUSE = 0, 1, 2, 3  # agents.exploration.strategies' sources


@njit(cache=True)
def _greedy_row(q, b, rng):
    """:func:`agents.exploration.strategies.greedy_actions` of one row (PPR's single-agent strategies)."""
    A = q.shape[1]
    best = 0
    for j in range(1, A):
        if q[b, j] > q[b, best]:
            best = j
    m = q[b, best]
    c = 0
    for j in range(A):
        if q[b, j] == m:
            c += 1
    if c > 1:
        best, best_v = 0, -1.0
        for j in range(A):
            u = rng.random()
            v = u if q[b, j] == m else 0.0
            if v > best_v:
                best, best_v = j, v
    return best


@njit(cache=True)
def _row_ties(q, b):
    m = q[b, 0]
    for j in range(1, q.shape[1]):
        if q[b, j] > m:
            m = q[b, j]
    c = 0
    for j in range(q.shape[1]):
        if q[b, j] == m:
            c += 1
    return c > 1


@njit(cache=True)
def _some_node_ties(nodes, b, n_nodes, order, n, v, qm, memo, state):
    """Whether any node of agent ``b``'s knowledge base has tied greedy actions at ``state`` (remembered in ``memo``)."""
    if memo[b, state] >= 0:
        return memo[b, state] == 1
    A = nodes.shape[2]
    tie = False
    for m in range(n_nodes):
        for a in range(A):
            qm[0, a] = lane_dot(nodes[b, m], a, order, n, v)
        if _row_ties(qm, 0):
            tie = True
            break
    memo[b, state] = 1 if tie else 0
    return tie


@njit(cache=True)
def _advise(W, need, order, n_s, v_s, nodes, nodes_t, norms, n_nodes, qa, win, cosv, rng, a_adv, rows, d0, d1,
            cbuf, qm, memo, states):
    """The advice of :class:`agents.exploration.strategies._Advised` for the agents in ``need``.

    The winner s* = argmax_i c(w_i, w_T) (Algorithm 2, line 3) and the winner's greedy action;
    the tie block is drawn if any agent's advised row ties.  Returns −2 if a target's norm is tiny.
    """
    B, A, F = W.shape
    D = A * F
    any_tie = False
    k = 0
    for b in range(B):
        search = need[b] or _some_node_ties(nodes, b, n_nodes[b], order[b], n_s[b], v_s[b], qm, memo, states[b])
        if not search:
            continue
        w, xn = cosines(W[b].reshape(D), nodes_t[b], norms[b], n_nodes[b], d0, d1, cbuf)
        if w < 0:
            return -2
        win[b] = w
        cosv[b] = cbuf[w]
        for a in range(A):
            qa[b, a] = lane_dot(nodes[b, w], a, order[b], n_s[b], v_s[b])
        if _row_ties(qa, b):
            any_tie = True
        if need[b]:
            rows[k] = b
            k += 1
    if any_tie:
        draw_tie_rows(qa, rows, k, rng, a_adv)
    else:
        for i in range(k):
            b = rows[i]
            best = 0
            for j in range(1, A):
                if qa[b, j] > qa[b, best]:
                    best = j
            a_adv[b] = best
    return 0


@njit(cache=True)
def run_q_steps(W, cell, coll, move, obj_at, obj_cls, goal, n_cells, n_obj, wt, mode, eps, beta, thr, gate_random,
                nodes, nodes_t, norms, n_nodes, counts, memo, lib, choice, psi_h, nu, alpha, gamma, step_cap, max_abs,
                ret, disc, disc_k, n_steps, n_adv, n_diff, n_rand, n_reuse, cos_sum, max_steps, budget, total, rng,
                goal_out, ended):
    """Steps of all B agents until one ends its episode or ``total`` reaches ``budget``.

    ``memo`` (B, 2^n_obj · n_cells) int8: whether some node of the agent's knowledge base ties at
    a state (−1 not yet known); the nodes do not change within a task.

    Returns 0, −1 (|Q| beyond ``max_abs``: the reference's divergence) or −2 (a tiny target norm,
    which the reference rescales).  Updates W, the world state, PPR's ψ_h, the winner counts
    and the episode statistics in place (:func:`agents.episodes.learn`'s names).
    """
    B, A, F = W.shape
    d = wt.shape[1]
    K = n_obj + 1
    act_s = np.zeros((B, K), np.int64)
    act_n = np.zeros((B, K), np.int64)
    order = np.zeros((B, K), np.int64)
    n_s = np.zeros(B, np.int64)
    n_n = np.zeros(B, np.int64)
    v_s = np.zeros(B)
    v_n = np.zeros(B)
    q = np.zeros((B, A))
    qn = np.zeros((B, A))
    qa = np.zeros((B, A))
    qm = np.zeros((1, A))
    a_greedy = np.zeros(B, np.int64)
    a_adv = np.zeros(B, np.int64)
    action = np.zeros(B, np.int64)
    src = np.zeros(B, np.int64)
    win = np.zeros(B, np.int64)
    cosv = np.zeros(B)
    need = np.zeros(B, np.bool_)
    rows = np.zeros(B, np.int64)
    u = np.zeros(B)
    rew = np.zeros(B)
    reach = np.zeros(B, np.bool_)
    x = np.zeros(d)
    states = np.zeros(B, np.int64)  # (collected, cell) as one index: the key of ``memo``
    Nmax = max(1, nodes_t.shape[2])
    d0, d1, cbuf = np.zeros(Nmax), np.zeros(Nmax), np.zeros(Nmax)
    advice = mode == SOM_ADVICE or mode == EPSILON_BETA or mode == GATED
    for b in range(B):
        n_s[b], v_s[b] = state_features(cell, coll, b, n_cells, n_obj, act_s[b])
    while True:
        for b in range(B):
            q_row(W, b, act_s[b], n_s[b], v_s[b], q[b])
            if advice or mode == REUSE_MODE:
                lane_order(act_s[b], n_s[b], F, order[b])
                states[b] = coll[b] * n_cells + cell[b]
        if mode == REUSE_MODE:  # PerAgent(PolicyReuse): agent by agent, each with its own draws
            for b in range(B):
                ag = _greedy_row(q, b, rng)
                ub = rng.random()
                ri = rng.integers(0, A, size=1)[0]
                action[b], src[b] = (ri, _RANDOM) if ub < eps else (ag, _GREEDY)
                u2 = rng.random()
                if choice[b] >= 0 and u2 < psi_h[b]:
                    for a in range(A):
                        qm[0, a] = lane_dot(lib[b, choice[b]], a, order[b], n_s[b], v_s[b])
                    action[b] = _greedy_row(qm, 0, rng)
                    src[b] = _REUSE
                psi_h[b] = psi_h[b] * nu
        else:
            greedy_batch(q, rng, a_greedy)
            for b in range(B):
                u[b] = rng.random()
            if mode == EPSILON_GREEDY or mode == EPSILON_BETA:
                ri = rng.integers(0, A, size=B)
                for b in range(B):
                    action[b], src[b] = (ri[b], _RANDOM) if u[b] < eps else (a_greedy[b], _GREEDY)
            else:
                for b in range(B):
                    action[b], src[b] = a_greedy[b], _GREEDY
            if advice:
                anyneed = False
                for b in range(B):
                    need[b] = (eps <= u[b] < eps + beta) if mode == EPSILON_BETA else u[b] < eps
                    anyneed = anyneed or need[b]
                if anyneed:
                    if _advise(W, need, order, n_s, v_s, nodes, nodes_t, norms, n_nodes, qa, win, cosv, rng, a_adv,
                               rows, d0, d1, cbuf, qm, memo, states) < 0:
                        return -2
                    for b in range(B):
                        if need[b] and (mode != GATED or cosv[b] >= thr):
                            action[b], src[b] = a_adv[b], _ADVICE
                    if mode == GATED and gate_random:
                        ri = rng.integers(0, A, size=B)
                        for b in range(B):
                            if need[b] and src[b] != _ADVICE:
                                action[b], src[b] = ri[b], _RANDOM
        for b in range(B):
            fired, hit = world_step(cell, coll, b, action[b], move, obj_at, obj_cls, goal, d - 1)
            x[:] = 0.0
            if fired >= 0:
                x[fired] = 1.0
            rew[b] = npy_dot(x, wt[b])  # rewards(): einsum("bd,bd->b", φ, w)
            reach[b] = hit
            n_n[b], v_n[b] = state_features(cell, coll, b, n_cells, n_obj, act_n[b])
            q_row(W, b, act_n[b], n_n[b], v_n[b], qn[b])
        worst = 0.0  # the reference's divergence check: max |Q(s, ·)|, |Q(s′, ·)| over the batch
        for b in range(B):
            for j in range(A):
                vv = max(abs(q[b, j]), abs(qn[b, j]))
                if not vv <= worst:
                    worst = vv
        if not worst <= max_abs:
            return -1
        for b in range(B):  # δ = r + γ (1 − terminal) max_a' Q(s′, a') − Q(s, a);  W[a, f] += φ_f (α_eff δ)
            a = action[b]
            qmax = qn[b, 0]
            for j in range(1, A):
                if qn[b, j] > qmax:
                    qmax = qn[b, j]
            delta = rew[b] + gamma * (0.0 if reach[b] else qmax) - q[b, a]
            a_eff = alpha
            if step_cap:
                sq = 0.0
                for i in range(n_s[b]):
                    sq += v_s[b] * v_s[b]
                a_eff = min(alpha, 1.0 / max(sq, 1e-12))
            step = a_eff * delta
            for i in range(n_s[b]):
                W[b, a, act_s[b, i]] += v_s[b] * step
        total[0] += 1
        any_end = False
        for b in range(B):  # agents.episodes.learn's statistics (every agent is active within the budget)
            r = rew[b]
            ret[b] += r
            disc[b] += disc_k[b] * r
            disc_k[b] *= gamma
            n_steps[b] += 1
            if src[b] == _ADVICE:
                n_adv[b] += 1
                counts[b, win[b]] += 1
                first = 0
                for j in range(1, A):
                    if q[b, j] > q[b, first]:
                        first = j
                if action[b] != first:
                    n_diff[b] += 1
                cos_sum[b] += cosv[b]
            elif src[b] == _RANDOM:
                n_rand[b] += 1
            elif src[b] == _REUSE:
                n_reuse[b] += 1
            goal_out[b] = reach[b]
            ended[b] = reach[b] or n_steps[b] >= max_steps
            any_end = any_end or ended[b]
        for b in range(B):  # s ← s′
            n_s[b], v_s[b] = n_n[b], v_n[b]
            for i in range(n_n[b]):
                act_s[b, i] = act_n[b, i]
        if total[0] >= budget:
            ended[:] = True
            return 0
        if any_end:
            return 0
