"""The 2D study's learning loop, compiled: :func:`agents.episodes.learn` for :class:`GoalNav` with numba.

:func:`learn_compiled` has the signature and the results of :func:`agents.episodes.learn`
for the study's case (B agents, one target task each, ε-greedy / greedy / SOM advice with
the per-episode winner / PPR's π-reuse, replacing or accumulating traces, ``apply="all"``).
It composes the physics-free kernels of :mod:`agents.qlearning.kernels` (Q values, greedy ties, the Q(λ)
update) with the world's step of :mod:`evobot_sim.paper2d.world_kernel`:

* **Inside the kernel** (:func:`_run_until_episode_end`): every step of every agent —
  select, move, features, update, the episode statistics — until some agent's episode
  ends (goal or step cap).
* **Back in Python**, at every episode end: exactly the reference's bookkeeping, with the
  reference's own objects — the log entries, ``strategy.end_episode``, the deferred greedy
  evaluation, :meth:`GoalNav.reset` (random starts), the trace reset and
  ``strategy.start_episode`` (the SOM winner of Algorithm 2, the zero-weight tie draw,
  PPR's policy choice and its ψ reset).

Both sides draw from the one generator ``rng`` (numba reads and advances numpy's bit
generator state), in the reference's order, so a seed fixes the same stream on both paths.
The results are the reference's bit for bit (the Q sums in the same order,
:mod:`agents.qlearning.kernels`), which ``tests/test_paper2d_kernel.py`` checks on small seeded
jobs of every strategy.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agents.episodes import EpisodeLog
from agents.exploration.strategies import ADVICE, GREEDY, RANDOM, REUSE, EpsilonGreedy, SOMAdvice, ZeroTieSOMAdvice
from agents.exploration.policy_reuse import PolicyReuse
from agents.qlearning.kernels import TRACE_FLOOR, SparseTraces, greedy_batch, leaf, q_active, qlambda_step
from agents.qlearning.qlambda import DivergenceError

from evobot_sim.paper2d.nav import EndMask
from evobot_sim.paper2d.world_kernel import WorldArrays, active_features, world_step

__all__ = ["learn_compiled", "compilable_strategy", "account_step", "epsilon_greedy_draws", "shift_next"]

_EPS_GREEDY, _ADVICE, _REUSE = 0, 1, 2
# the kernel writes the reference's action sources as plain integers
assert (GREEDY, RANDOM, ADVICE, REUSE) == (0, 1, 2, 3)


def compilable_strategy(strategy) -> int | None:
    """The kernel's code for ``strategy`` (unwrapping :class:`EndMask`), or None if it has no kernel."""
    s = strategy.inner if isinstance(strategy, EndMask) else strategy
    if type(s) is EpsilonGreedy:
        return _EPS_GREEDY
    # SOMAdvice, and ZeroTieSOMAdvice: its select only hands the generator to the winner search, which
    # with the per-episode winner runs in start_episode (in Python, with the reference's draws)
    if type(s) in (SOMAdvice, ZeroTieSOMAdvice) and s.winner_mode == "episode":
        return _ADVICE
    if type(s) is PolicyReuse:
        return _REUSE
    return None


@leaf
def account_step(b, r, active, reach, gamma, max_steps, ret, disc, disc_k, n_steps, goal, ended):
    """Agent b's step in the episode statistics of :func:`agents.episodes.learn`; True if its episode ended."""
    r = r if active else 0.0
    ret[b] += r
    disc[b] += disc_k[b] * r
    disc_k[b] *= gamma
    if active:
        n_steps[b] += 1
    goal[b] = reach and active
    ended[b] = goal[b] or (active and n_steps[b] >= max_steps)
    return ended[b]


@njit(cache=True, inline="always")  # a hot-loop helper: inlined, not called
def epsilon_greedy_draws(rng, eps, A, a_greedy, action, src):
    """:class:`agents.exploration.strategies.EpsilonGreedy`'s draws in its order (B uniforms, then B random actions):
    ``action`` ← random where u < ε (``src`` 1) else the greedy one (``src`` 0)."""
    B = eps.shape[0]
    u = np.empty(B)
    for b in range(B):
        u[b] = rng.random()
    ri = rng.integers(0, A, size=B)
    choose_where(u, eps, ri, 1, a_greedy, action, src)


@leaf
def choose_where(u, eps, alt, alt_src, a_greedy, action, src):
    """``action`` ← ``alt`` where u < ε (``src`` = ``alt_src``: 1 random, 2 advice) else the greedy one (``src`` 0)."""
    for b in range(u.shape[0]):
        if u[b] < eps[b]:
            action[b] = alt[b]
            src[b] = alt_src
        else:
            action[b] = a_greedy[b]
            src[b] = 0


@leaf
def shift_next(na_s, act_s, na_n, act_n):
    """s ← s′: every agent's active features of the next state become the current ones."""
    for b in range(na_s.shape[0]):
        na_s[b] = na_n[b]
        for i in range(na_n[b]):
            act_s[b, i] = act_n[b, i]


@njit(cache=True)
def _run_until_episode_end(W, pos, bits, moves, free_lo, free_hi, centers, radii, req, n_req, rewards,
                           low, scale, top, offset, onehot, n_env, max_active,
                           mode, eps, node_w, win_cos, reuse_ok, psi_h, nu, active,
                           alpha, gamma, gl, cut_traces, step_cap, accumulating, trace_floor, max_abs,
                           slot, idx, val, n_tr,
                           ret, disc, disc_k, n_steps, n_adv, n_diff, n_rand, n_reuse, cos_sum,
                           max_steps, rng, goal, ended, total, trace_steps):
    """Steps of all B agents until one ends its episode.  Returns the number of agent 0's advised
    steps written to ``trace_steps`` (their ``total`` step counts), or −1 on divergence.

    ``node_w`` (B, A, F) are the weights each agent consults: its SOM winner's (advice) or its
    episode's library policy's (π-reuse, where ``reuse_ok``; ``psi_h`` is ψ_h, decayed by ``nu``
    in place)."""
    B, A = W.shape[0], W.shape[1]
    act_s = np.zeros((B, max_active), np.int64)
    act_n = np.zeros((B, max_active), np.int64)
    na_s = np.zeros(B, np.int64)
    na_n = np.zeros(B, np.int64)
    q = np.zeros((B, A))
    qn = np.zeros((B, A))
    q_adv = np.zeros((B, A))
    a_greedy = np.zeros(B, np.int64)
    a_adv = np.zeros(B, np.int64)
    rows = np.zeros(B, np.int64)
    action = np.zeros(B, np.int64)
    src = np.zeros(B, np.int64)
    rew = np.zeros(B)
    reach = np.zeros(B, np.bool_)
    for b in range(B):
        na_s[b] = active_features(pos, bits, b, low, scale, top, offset, onehot, n_env, act_s[b])
    n_trace = 0
    while True:
        for b in range(B):
            q_active(W, b, act_s[b], na_s[b], q[b])
        greedy_batch(q, rng, a_greedy)
        if mode == 0:  # ε-greedy (ε = 0: the greedy control still draws, as the reference does)
            epsilon_greedy_draws(rng, eps, A, a_greedy, action, src)
        elif mode == 2:  # π-reuse (agents.exploration.policy_reuse.PolicyReuse.select): ε-greedy, then reuse w.p. ψ_h
            epsilon_greedy_draws(rng, eps, A, a_greedy, action, src)
            k = 0
            for b in range(B):
                if rng.random() < psi_h[b] and reuse_ok[b]:
                    rows[k] = b
                    k += 1
            if k > 0:  # the library policy's greedy action, ties drawn over the reusing rows only
                for i in range(k):
                    q_active(node_w, rows[i], act_s[rows[i]], na_s[rows[i]], q_adv[i])
                greedy_batch(q_adv[:k], rng, a_adv[:k])
                for i in range(k):
                    action[rows[i]] = a_adv[i]
                    src[rows[i]] = 3
            for b in range(B):
                psi_h[b] = psi_h[b] * nu
        else:  # SOM advice (Algorithm 2) with the episode's winner node
            any_adv = False
            u = np.empty(B)
            for b in range(B):
                u[b] = rng.random()
                if u[b] < eps[b]:
                    any_adv = True
            if any_adv:
                for b in range(B):
                    q_active(node_w, b, act_s[b], na_s[b], q_adv[b])
                greedy_batch(q_adv, rng, a_adv)
            choose_where(u, eps, a_adv, 2, a_greedy, action, src)
        for b in range(B):
            r, hit, _ = world_step(pos, bits, b, action[b], moves, free_lo, free_hi, centers, radii, req, n_req,
                                   rewards)
            rew[b] = r
            reach[b] = hit
            na_n[b] = active_features(pos, bits, b, low, scale, top, offset, onehot, n_env, act_n[b])
            q_active(W, b, act_n[b], na_n[b], qn[b])
        worst = 0.0  # the reference's divergence check: max |Q(s, .)|, |Q(s', .)| of the whole batch
        for b in range(B):
            for j in range(A):
                v = max(abs(q[b, j]), abs(qn[b, j]))
                if not v <= worst:
                    worst = v
        if not worst <= max_abs:
            return -1
        for b in range(B):
            if active[b]:
                qlambda_step(W, b, action[b], act_s[b], na_s[b], q[b], qn[b], rew[b], reach[b], alpha, gamma, gl,
                             cut_traces, step_cap, accumulating, trace_floor, slot, idx, val, n_tr)
        total[0] += 1
        any_end = False
        for b in range(B):
            if account_step(b, rew[b], active[b], reach[b], gamma, max_steps, ret, disc, disc_k, n_steps, goal, ended):
                any_end = True
            if active[b]:
                if src[b] == 2:
                    n_adv[b] += 1
                    first = 0
                    for j in range(1, A):
                        if q[b, j] > q[b, first]:
                            first = j
                    if action[b] != first:
                        n_diff[b] += 1
                    cos_sum[b] += win_cos[b]
                    if b == 0 and trace_steps.shape[0] > 0:
                        trace_steps[n_trace] = total[0]
                        n_trace += 1
                elif src[b] == 1:
                    n_rand[b] += 1
                elif src[b] == 3:
                    n_reuse[b] += 1
        shift_next(na_s, act_s, na_n, act_n)
        if any_end:
            return n_trace


def learn_compiled(env, learner, target: int, strategy, n_episodes: int, rng: np.random.Generator,
                   max_steps: int = 10_000, evaluate=None, trace_agent0: bool = False, progress=None,
                   trace_floor: float = TRACE_FLOOR) -> EpisodeLog:
    """:func:`agents.episodes.learn` on the compiled path (same arguments, same log; see the module docstring).

    Raises ``ValueError`` for what has no kernel (:func:`compilable_strategy`,
    :func:`~evobot_sim.paper2d.world_kernel.check_compilable`, one task, ``apply="all"``) and
    :class:`~agents.qlearning.qlambda.DivergenceError` where the reference would.
    """
    mode = compilable_strategy(strategy)
    if mode is None:
        raise ValueError(f"no compiled kernel for strategy {strategy.name!r}")
    cfg = learner.config
    if learner.T != 1 or target != 0 or cfg.apply != "all":
        raise ValueError("the compiled loop learns one target task per agent with apply='all'")
    inner = strategy.inner if isinstance(strategy, EndMask) else strategy
    wa = WorldArrays(env)
    B, gamma = env.n_agents, cfg.gamma
    A, F = learner.A, learner.F
    W = learner.W.reshape(B, A, F)  # a view: the kernel updates the learner's weights in place
    if not np.shares_memory(W, learner.W):
        raise RuntimeError("learner weights are not contiguous")
    tr = SparseTraces(B, A * F)
    eps = np.broadcast_to(np.asarray(inner.epsilon, np.float64), (B,)).copy()
    shape = (B, n_episodes)
    log = EpisodeLog(*(np.zeros(shape) for _ in range(2)), np.zeros(shape, np.int64), np.zeros(shape, bool),
                     *(np.zeros(shape, np.int64) for _ in range(4)), np.full(shape, np.nan), np.full(shape, np.nan))
    if trace_agent0:
        log.trace = {"step": [], "winner": [], "cosine": []}
    trace_buf = np.zeros(max_steps + 1 if trace_agent0 else 0, np.int64)
    done_eps = np.zeros(B, np.int64)
    ret, disc, disc_k, n_steps = np.zeros(B), np.zeros(B), np.ones(B), np.zeros(B, np.int64)
    n_adv, n_diff, n_rand, n_reuse = (np.zeros(B, np.int64) for _ in range(4))
    cos_sum = np.zeros(B)
    goal, ended, total = np.zeros(B, bool), np.zeros(B, bool), np.zeros(1, np.int64)

    def advice_arrays():
        """(weights each agent consults (B, A, F), winner cosines, whether it reuses a library policy)."""
        if mode == _ADVICE:
            return (inner._node_weights(inner._win).reshape(B, A, F).astype(np.float64),
                    np.asarray(inner._cos, np.float64), np.zeros(B, bool))
        if mode == _REUSE and inner.n_policies:
            ok = inner.choice >= 0
            return np.ascontiguousarray(inner.library[np.where(ok, inner.choice, 0)], np.float64), np.zeros(B), ok
        return np.zeros((B, A, F)), np.zeros(B), np.zeros(B, bool)

    env.reset(rng, np.ones(B, bool))
    tr.clear()
    strategy.start_episode(learner.weights(target), rng, None)
    node_w, win_cos, reuse_ok = advice_arrays()
    psi_h, nu = (inner.psi_h, inner.nu) if mode == _REUSE else (np.zeros(B), 1.0)
    while True:
        active = done_eps < n_episodes
        if not active.any():
            break
        n_trace = _run_until_episode_end(
            W, env.pos, env.bits, wa.moves, wa.free_lo, wa.free_hi, wa.centers, wa.radii, wa.req, wa.n_req, wa.rewards,
            wa.low, wa.scale, wa.top, wa.offset, wa.onehot, wa.n_env, wa.max_active,
            mode, eps, node_w, win_cos, reuse_ok, psi_h, nu, active,
            cfg.alpha, gamma, cfg.gamma * cfg.lam, cfg.cut_traces, cfg.step_cap, cfg.trace == "accumulating",
            float(trace_floor), cfg.max_abs_value, tr.slot, tr.idx, tr.val, tr.n,
            ret, disc, disc_k, n_steps, n_adv, n_diff, n_rand, n_reuse, cos_sum, max_steps, rng, goal, ended, total,
            trace_buf)
        if n_trace < 0:
            raise DivergenceError(f"Q(λ) diverged: max |Q| > {cfg.max_abs_value:g} (compiled loop, α={cfg.alpha}, "
                                  f"trace={cfg.trace}, cut_traces={cfg.cut_traces})")
        if trace_agent0 and n_trace:
            log.trace["step"].extend(trace_buf[:n_trace].tolist())
            log.trace["winner"].extend([int(inner._win[0])] * n_trace)
            log.trace["cosine"].extend([float(inner._cos[0])] * n_trace)
        # the reference's episode-end bookkeeping (agents.episodes.learn), line for line
        idx = np.flatnonzero(ended)
        k = done_eps[idx]
        for arr, v in ((log.returns, ret), (log.discounted, disc), (log.steps, n_steps), (log.reached, goal),
                       (log.advice, n_adv), (log.advice_differs, n_diff), (log.random, n_rand), (log.reuse, n_reuse)):
            arr[idx, k] = v[idx]
        with np.errstate(invalid="ignore", divide="ignore"):
            log.winner_cos[idx, k] = np.where(n_adv[idx] > 0, cos_sum[idx] / n_adv[idx], np.nan)
        mask = ended.copy()
        strategy.end_episode(disc.copy(), mask)
        if evaluate is not None:
            log.evaluation[idx, k] = evaluate(learner.weights(target)[idx])
        done_eps[idx] += 1
        for arr in (ret, disc, cos_sum):
            arr[idx] = 0.0
        disc_k[idx] = 1.0
        for arr in (n_steps, n_adv, n_diff, n_rand, n_reuse):
            arr[idx] = 0
        env.reset(rng, mask)
        tr.clear(mask)
        strategy.start_episode(learner.weights(target), rng, mask)
        node_w, win_cos, reuse_ok = advice_arrays()
        if mode == _REUSE:
            psi_h = inner.psi_h  # start_episode rebinds it
        if progress is not None:
            progress(len(idx))
    return log

