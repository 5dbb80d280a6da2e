"""The four-room study's SF arms, compiled: :meth:`agents.sf.SFQLAgent.update` and GPI acting between episode ends.

:func:`run_sf_steps` runs every step of B SFQL agents (Barreto et al. 2017, Algorithm 3 of the
supplement, one-step: λ = 0) driven ε-greedily on the GPI values (Theorem 1, Eq. 5) in the
four-room world, until some agent's episode ends or the task's transition budget is spent.
One step of agent b, in the reference's order (:mod:`agents.sf.successor_features`)::

    ψ_j(s, ·) = Σ_f φ_f Θ_j[·, f]   (active features ascending, from 0)   Q_j = ψ_j·w  (Eq. 3)
    a ~ ε-greedy on max_j Q_j(s, ·)                                     (GPI, Eq. 5)
    w ← w + (α_w (r − φ·w)) φ                                           ("sgd"; "oracle": w fixed)
    a′ = argmax_a max_j ψ_j(s′, a)·w                                    (new w)
    δ_t = (φ + γ (1 − terminal) ψ_t(s′, a′)) − ψ_t(s, a);  Θ_t[a, f] += (α_eff φ_f) δ_t   (Eq. 4)
    c = argmax_j max_a Q_j(s, a);  if c is a source ("sfql"):
    δ_c = (φ + γ (1 − φ[goal_c]) ψ_c(s′, π_c(s′))) − ψ_c(s, a);  Θ_c[a, f] += (α_eff φ_f) δ_c

α_eff = min(α, 1/max(‖φ(s)‖², 1e-12)), ‖φ(s)‖² summed as ``(val * val).sum(axis=1)`` sums the
batch's zero-padded rows (numpy's pairwise sum: :func:`pairwise_sum`).  ψ·w is
:func:`agents.sf.kernels.npy_dot` (einsum's lanes; :func:`agents.sf.kernels.seq_dot` where w's
rows are strided); the greedy ties and ε-greedy draws are the reference's
(:func:`agents.qlearning.kernels.greedy_batch`).  The divergence checks are the reference's:
max |δ| over the whole batch, the sources' only on steps where some agent refines one.
Θ arrives in the feature-major layout of :func:`agents.sf.kernels.to_kernel_layout`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agents.qlearning.kernels import greedy_batch
from agents.sf.kernels import npy_dot, seq_dot
from evobot_sim.fourroom.kernels import state_features, world_step

__all__ = ["run_sf_steps", "pairwise_sum"]


@njit(cache=True)
def pairwise_sum(v, n, k):
    """numpy's sum of a row of ``k`` entries, the first ``n`` equal to ``v`` and the rest 0 (k ≤ 128)."""
    if k < 8:
        res = 0.0
        for i in range(n):
            res += v
        return res
    r = np.zeros(8)
    for j in range(8):
        r[j] = v if j < n else 0.0
    i = 8
    while i < k - (k % 8):
        for j in range(8):
            r[j] += v if i + j < n else 0.0
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < k:
        res += v if i < n else 0.0
        i += 1
    return res


@njit(cache=True)
def _psi(theta, b, act, n, v, out):
    """ψ (J, A, d) of agent ``b`` at features ``act[:n]`` of value ``v``: Σ_k (v·Θ[f_k]) ascending from 0."""
    F = theta.shape[1]
    m = theta.shape[2] * theta.shape[3] * theta.shape[4]
    th = theta.reshape(-1)
    o = out.reshape(-1)
    o[:] = 0.0
    for i in range(n):
        t0 = (b * F + act[i]) * m
        for k in range(m):
            o[k] = o[k] + v * th[t0 + k]


@njit(cache=True)
def _q(psi, w, b, lanes, out):
    """Q_j(s, a) = ψ_j(s, a)·w[b] (J, A) in the reference's einsum order."""
    for j in range(psi.shape[0]):
        for a in range(psi.shape[1]):
            out[j, a] = npy_dot(psi[j, a], w[b]) if lanes else seq_dot(psi[j, a], w[b])


@njit(cache=True)
def _worst(delta, worst):
    for k in range(delta.shape[0]):
        x = abs(delta[k])
        if not x <= worst:
            worst = x
    return worst


@njit(cache=True)
def _td(theta, b, act, n, av, j, a, delta):
    """One-step TD of policy ``j``: Θ_j[a, f_k] += av·δ at the active features (av = α_eff·φ_f)."""
    for i in range(n):
        for k in range(delta.shape[0]):
            theta[b, act[i], j, a, k] += av * delta[k]


@njit(cache=True)
def run_sf_steps(theta, w, lanes, fit_w, alpha_w, w_src, term_src, refine, cell, coll, move, obj_at, obj_cls, goal,
                 n_cells, n_obj, wt, eps, alpha, gamma, step_cap, max_abs, counts, ret, disc, disc_k, n_steps, n_rand,
                 max_steps, budget, total, rng, goal_out, ended):
    """Steps of all B SFQL agents until one ends its episode or ``total`` reaches ``budget``.

    Returns 0, −1 (the target's δ diverged) or −2 (a refined source's δ diverged).  Updates Θ,
    w, the world state, ``counts`` (B, 2) = [GPI-source steps, source refinements] and the
    episode statistics in place.
    """
    B, F, J, A, d = theta.shape
    K = n_obj + 1
    act_s = np.zeros((B, K), np.int64)
    act_n = np.zeros((B, K), np.int64)
    n_s = np.zeros(B, np.int64)
    n_n = np.zeros(B, np.int64)
    v_s = np.zeros(B)
    v_n = np.zeros(B)
    psi_s = np.zeros((B, J, A, d))
    q_s = np.zeros((B, J, A))
    qg = np.zeros((B, A))
    psi_n = np.zeros((J, A, d))
    q_n = np.zeros((J, A))
    qc = np.zeros(A)
    delta = np.zeros(d)
    x = np.zeros((B, d))
    a_greedy = np.zeros(B, np.int64)
    action = np.zeros(B, np.int64)
    src = np.zeros(B, np.int64)
    rew = np.zeros(B)
    reach = np.zeros(B, np.bool_)
    t = J - 1
    for b in range(B):
        n_s[b], v_s[b] = state_features(cell, coll, b, n_cells, n_obj, act_s[b])
    while True:
        for b in range(B):  # GPI at s: max_j ψ_j(s, a)·w (acting time)
            _psi(theta, b, act_s[b], n_s[b], v_s[b], psi_s[b])
            _q(psi_s[b], w, b, lanes, q_s[b])
            for a in range(A):
                m = q_s[b, 0, a]
                for j in range(1, J):
                    if q_s[b, j, a] > m:
                        m = q_s[b, j, a]
                qg[b, a] = m
        greedy_batch(qg, rng, a_greedy)
        u = np.empty(B)
        for b in range(B):
            u[b] = rng.random()
        ri = rng.integers(0, A, size=B)
        for b in range(B):
            action[b], src[b] = (ri[b], 1) if u[b] < eps else (a_greedy[b], 0)
        kmax = 1
        for b in range(B):
            fired, hit = world_step(cell, coll, b, action[b], move, obj_at, obj_cls, goal, d - 1)
            x[b, :] = 0.0
            if fired >= 0:
                x[b, fired] = 1.0
            rew[b] = npy_dot(x[b], wt[b])
            reach[b] = hit
            n_n[b], v_n[b] = state_features(cell, coll, b, n_cells, n_obj, act_n[b])
            kmax = max(kmax, n_s[b])
        worst_t, worst_c, any_src = 0.0, 0.0, False
        for b in range(B):
            a = action[b]
            if fit_w:  # the reward model, "sgd": w += (α_w (r − φ·w)) φ
                e = alpha_w * (rew[b] - npy_dot(x[b], w[b]))
                for k in range(d):
                    w[b, k] += e * x[b, k]
            _psi(theta, b, act_n[b], n_n[b], v_n[b], psi_n)
            _q(psi_n, w, b, lanes, q_n)
            a_next, best = 0, -np.inf
            for aa in range(A):
                m = q_n[0, aa]
                for j in range(1, J):
                    if q_n[j, aa] > m:
                        m = q_n[j, aa]
                if aa == 0 or m > best:
                    best, a_next = m, aa
            g_t = 0.0 if reach[b] else gamma
            for k in range(d):
                delta[k] = (x[b, k] + g_t * psi_n[t, a_next, k]) - psi_s[b, t, a, k]
            worst_t = _worst(delta, worst_t)
            a_eff = alpha
            if step_cap:
                a_eff = min(alpha, 1.0 / max(pairwise_sum(v_s[b] * v_s[b], n_s[b], kmax), 1e-12))
            av = a_eff * v_s[b]
            _td(theta, b, act_s[b], n_s[b], av, t, a, delta)
            if J == 1:
                continue
            c, best_c = 0, -np.inf  # the policy that won the GPI max at s (acting values)
            for j in range(J):
                m = q_s[b, j, 0]
                for aa in range(1, A):
                    if q_s[b, j, aa] > m:
                        m = q_s[b, j, aa]
                if j == 0 or m > best_c:
                    best_c, c = m, j
            is_src = c < t
            if is_src:
                counts[b, 0] += 1
            if not refine:
                continue
            cc = c if is_src else 0  # the reference computes every agent's δ_c (policy 0 where no source won)
            for aa in range(A):
                qc[aa] = npy_dot(psi_n[cc, aa], w_src[b, cc])
            a_c = 0
            for aa in range(1, A):
                if qc[aa] > qc[a_c]:
                    a_c = aa
            tf = term_src[b, cc]
            g_c = 0.0 if (tf >= 0 and x[b, max(tf, 0)] > 0.5) else gamma
            for k in range(d):
                delta[k] = (x[b, k] + g_c * psi_n[cc, a_c, k]) - psi_s[b, cc, a, k]
            worst_c = _worst(delta, worst_c)
            if is_src:
                any_src = True
                _td(theta, b, act_s[b], n_s[b], av, cc, a, delta)
                counts[b, 1] += 1
        if not worst_t <= max_abs:
            return -1
        if any_src and not worst_c <= max_abs:
            return -2
        total[0] += 1
        any_end = False
        for b in range(B):
            r = rew[b]
            ret[b] += r
            disc[b] += disc_k[b] * r
            disc_k[b] *= gamma
            n_steps[b] += 1
            if src[b] == 1:
                n_rand[b] += 1
            goal_out[b] = reach[b]
            ended[b] = reach[b] or n_steps[b] >= max_steps
            any_end = any_end or ended[b]
        for b in range(B):
            n_s[b], v_s[b] = n_n[b], v_n[b]
            for i in range(n_n[b]):
                act_s[b, i] = act_n[b, i]
        if total[0] >= budget:
            ended[:] = True
            return 0
        if any_end:
            return 0
