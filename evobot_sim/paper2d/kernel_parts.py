"""The compiled 2D learning step, part by part: what each part of :mod:`evobot_sim.paper2d.fast_learn`'s step costs.

:func:`record_steps` runs the compiled ε-greedy step (the production helpers of
:mod:`agents.qlearning.kernels` and :mod:`evobot_sim.paper2d.world_kernel`, composed as in
:func:`~evobot_sim.paper2d.fast_learn.learn_compiled`, with the same random stream and so the
same episodes) and keeps every agent-step's inputs and outputs: positions, actions, active
features of s and s′, Q(s, ·), Q(s′, ·), rewards, episode starts.  Each part kernel below then
replays one part of the step over that record in a compiled loop, so its cost is timed on
realistic data (the learning run's own states, trace lengths and ties) and on its own:

* :func:`minimal_step` — the floor: a Q(λ) step with flushed traces (only e = φ(s), no decay
  list) on the recorded features: Q(s, ·), Q(s′, ·), δ, w ← w + α δ φ(s).
* :func:`part_world` — the world's move and bump test and the stimulus bits.
* :func:`part_features` — the active feature indices of s′.
* :func:`part_q` — Q(s, ·) and Q(s′, ·) over the active features.
* :func:`part_trace` — the Q(λ) update with the sparse trace list (:func:`qlambda_step`), which
  replayed over the record reproduces the learning run's weights bit for bit.
* :func:`part_draws` — the greedy ties and ε-greedy's draws.
* :func:`part_bookkeeping` — the episode statistics, the divergence check, s ← s′.
* :func:`part_advice` — SOM advice at ε = 1: Q of the winner node's weights and its greedy action.

The evaluation and the Python side of episode ends are timed by ``bench kernel --parts``
(:mod:`evobot_sim.commands.bench_kernel_parts`) on the production code itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from agents.qlearning.kernels import TRACE_FLOOR, SparseTraces, greedy_batch, q_active, qlambda_step
from evobot_sim.paper2d.fast_learn import account_step, choose_where, epsilon_greedy_draws, shift_next
from evobot_sim.paper2d.world_kernel import WorldArrays, active_features, world_step

__all__ = ["Record", "minimal_step", "part_advice", "part_bookkeeping", "part_draws", "part_features", "part_q",
           "part_trace", "part_world", "record_steps"]


@dataclass
class Record:
    """Every agent-step of a learning run, batch step t × agent b (arrays (T, B, ...))."""

    pos: np.ndarray  # (T, B, 2) position before the step
    pos_n: np.ndarray  # (T, B, 2) position after it
    bits_n: np.ndarray  # (T, B, S) stimulus bits after it
    action: np.ndarray  # (T, B)
    act_s: np.ndarray  # (T, B, max_active) active features of s
    na_s: np.ndarray  # (T, B)
    act_n: np.ndarray  # active features of s′
    na_n: np.ndarray
    q: np.ndarray  # (T, B, A) Q(s, ·)
    qn: np.ndarray  # Q(s′, ·)
    rew: np.ndarray  # (T, B)
    reach: np.ndarray  # (T, B)
    active: np.ndarray  # (T, B) the agent still learns
    start: np.ndarray  # (T, B) the step opens an episode (traces cleared before it)
    W0: np.ndarray  # (B, A, F) the weights before the run
    W: np.ndarray  # the weights after it
    steps: np.ndarray  # (B, episodes) every episode's length (the log's ``steps``)

    @property
    def agent_steps(self) -> int:
        return int(self.active.sum())


def record_steps(env, learner, eps: float, n_episodes: int, rng, max_steps: int) -> Record:
    """Learn with ε-greedy on the compiled step (:func:`~evobot_sim.paper2d.fast_learn.learn_compiled`'s
    draws, in its order) and record every agent-step (:class:`Record`)."""
    cfg = learner.config
    wa = WorldArrays(env)
    B, A, F = env.n_agents, learner.A, learner.F
    W = learner.W.reshape(B, A, F)
    W0 = W.copy()
    tr = SparseTraces(B, A * F)
    cap = n_episodes * max_steps + 1
    M = wa.max_active
    rec = dict(pos=np.zeros((cap, B, 2)), pos_n=np.zeros((cap, B, 2)), bits_n=np.zeros((cap, B, env.bits.shape[1])),
               action=np.zeros((cap, B), np.int64), act_s=np.zeros((cap, B, M), np.int64),
               na_s=np.zeros((cap, B), np.int64), act_n=np.zeros((cap, B, M), np.int64),
               na_n=np.zeros((cap, B), np.int64), q=np.zeros((cap, B, A)), qn=np.zeros((cap, B, A)),
               rew=np.zeros((cap, B)), reach=np.zeros((cap, B), bool), active=np.zeros((cap, B), bool),
               start=np.zeros((cap, B), bool))
    steps = np.zeros((B, n_episodes), np.int64)
    done = np.zeros(B, np.int64)
    n_steps, ended, t = np.zeros(B, np.int64), np.zeros(B, bool), np.zeros(1, np.int64)
    epsv = np.full(B, float(eps))
    env.reset(rng, np.ones(B, bool))
    tr.clear()
    rec["start"][0] = True
    while (done < n_episodes).any():
        active = done < n_episodes
        _record_until_end(W, env.pos, env.bits, wa.moves, wa.free_lo, wa.free_hi, wa.centers, wa.radii, wa.req,
                          wa.n_req, wa.rewards, wa.low, wa.scale, wa.top, wa.offset, wa.onehot, wa.n_env, M, epsv,
                          active, cfg.alpha, cfg.gamma, cfg.gamma * cfg.lam, cfg.cut_traces, cfg.step_cap,
                          cfg.trace == "accumulating", TRACE_FLOOR, tr.slot, tr.idx, tr.val, tr.n, n_steps, max_steps,
                          rng, ended, t, *rec.values())
        idx = np.flatnonzero(ended)
        steps[idx, done[idx]] = n_steps[idx]
        done[idx] += 1
        n_steps[idx] = 0
        env.reset(rng, ended.copy())
        tr.clear(ended)
        rec["start"][t[0]] = ended
    n = int(t[0])
    return Record(**{k: v[:n] for k, v in rec.items()}, W0=W0, W=W.copy(), steps=steps)


@njit(cache=True)
def _record_until_end(W, pos, bits, moves, free_lo, free_hi, centers, radii, req, n_req, rewards, low, scale, top,
                      offset, onehot, n_env, max_active, eps, active, alpha, gamma, gl, cut_traces, step_cap,
                      accumulating, trace_floor, slot, idx, val, n_tr, n_steps, max_steps, rng, ended, t,
                      r_pos, r_pos_n, r_bits_n, r_action, r_act_s, r_na_s, r_act_n, r_na_n, r_q, r_qn, r_rew, r_reach, r_active, r_start):
    """:func:`~evobot_sim.paper2d.fast_learn._run_until_episode_end` for ε-greedy, writing every step at ``t``."""
    B, A = W.shape[0], W.shape[1]
    act_s = np.zeros((B, max_active), np.int64)
    act_n = np.zeros((B, max_active), np.int64)
    na_s = np.zeros(B, np.int64)
    na_n = np.zeros(B, np.int64)
    q = np.zeros((B, A))
    qn = np.zeros((B, A))
    a_greedy = np.zeros(B, np.int64)
    action = np.zeros(B, np.int64)
    src = np.zeros(B, np.int64)
    for b in range(B):
        na_s[b] = active_features(pos, bits, b, low, scale, top, offset, onehot, n_env, act_s[b])
    while True:
        k = t[0]
        for b in range(B):
            q_active(W, b, act_s[b], na_s[b], q[b])
        greedy_batch(q, rng, a_greedy)
        epsilon_greedy_draws(rng, eps, A, a_greedy, action, src)
        any_end = False
        for b in range(B):
            r_pos[k, b, 0], r_pos[k, b, 1] = pos[b, 0], pos[b, 1]
            r, hit, _ = world_step(pos, bits, b, action[b], moves, free_lo, free_hi, centers, radii, req, n_req,
                                   rewards)
            na_n[b] = active_features(pos, bits, b, low, scale, top, offset, onehot, n_env, act_n[b])
            q_active(W, b, act_n[b], na_n[b], qn[b])
            r_pos_n[k, b] = pos[b]
            r_bits_n[k, b] = bits[b]
            r_action[k, b], r_na_s[k, b], r_na_n[k, b], r_rew[k, b], r_reach[k, b] = action[b], na_s[b], na_n[b], r, hit
            r_active[k, b] = active[b]
            r_act_s[k, b] = act_s[b]
            r_act_n[k, b] = act_n[b]
            r_q[k, b] = q[b]
            r_qn[k, b] = qn[b]
        for b in range(B):
            if active[b]:
                qlambda_step(W, b, action[b], act_s[b], na_s[b], q[b], qn[b], r_rew[k, b], r_reach[k, b], alpha,
                             gamma, gl, cut_traces, step_cap, accumulating, trace_floor, slot, idx, val, n_tr)
                n_steps[b] += 1
            ended[b] = active[b] and (r_reach[k, b] or n_steps[b] >= max_steps)
            any_end = any_end or ended[b]
        shift_next(na_s, act_s, na_n, act_n)
        t[0] = k + 1
        if any_end:
            return


# ---------------------------------------------------------------------- the parts, each over the whole record
@njit(cache=True)
def minimal_step(W, act_s, na_s, act_n, na_n, action, rew, reach, active, alpha, gamma):
    """The floor: Q(s, ·), Q(s′, ·), δ and w ← w + α δ φ(s) (traces flushed every step); returns Σ δ."""
    T, B = action.shape
    A = W.shape[1]
    q = np.zeros(A)
    qn = np.zeros(A)
    total = 0.0
    for t in range(T):
        for b in range(B):
            if not active[t, b]:
                continue
            q_active(W, b, act_s[t, b], na_s[t, b], q)
            q_active(W, b, act_n[t, b], na_n[t, b], qn)
            m = qn[0]
            for j in range(1, A):
                if qn[j] > m:
                    m = qn[j]
            a = action[t, b]
            delta = rew[t, b] + gamma * (0.0 if reach[t, b] else m) - q[a]
            step = alpha * delta
            for i in range(na_s[t, b]):
                W[b, a, act_s[t, b, i]] += step
            total += delta
    return total


@njit(cache=True)
def part_world(pos_rec, action, moves, free_lo, free_hi, centers, radii, req, n_req, rewards, n_stimuli):
    """The world's step (move, bump test, stimulus bits, goal test) from every recorded position; returns Σ r."""
    T, B = action.shape
    pos = np.zeros((B, 2))
    bits = np.zeros((B, n_stimuli))
    total = 0.0
    for t in range(T):
        for b in range(B):
            pos[b, 0], pos[b, 1] = pos_rec[t, b, 0], pos_rec[t, b, 1]
            r, hit, _ = world_step(pos, bits, b, action[t, b], moves, free_lo, free_hi, centers, radii, req, n_req,
                                   rewards)
            total += r
    return total


@njit(cache=True)
def part_features(pos_n, bits_n, low, scale, top, offset, onehot, n_env, out):
    """The active features of every recorded s′ into ``out`` (T, B, max_active); returns their total number."""
    T, B = pos_n.shape[0], pos_n.shape[1]
    n = 0
    for t in range(T):
        for b in range(B):
            n += active_features(pos_n[t], bits_n[t], b, low, scale, top, offset, onehot, n_env, out[t, b])
    return n


@njit(cache=True)
def part_q(W, act_s, na_s, act_n, na_n, q, qn):
    """Q(s, ·) and Q(s′, ·) of every recorded step into ``q``, ``qn`` (T, B, A), from the weights ``W``."""
    T, B = na_s.shape
    for t in range(T):
        for b in range(B):
            q_active(W, b, act_s[t, b], na_s[t, b], q[t, b])
            q_active(W, b, act_n[t, b], na_n[t, b], qn[t, b])


@njit(cache=True)
def part_trace(W, action, act_s, na_s, q, qn, rew, reach, active, start, alpha, gamma, gl, cut_traces, step_cap,
               accumulating, trace_floor, slot, idx, val, n_tr):
    """The Q(λ) update with sparse traces (:func:`qlambda_step`) over the record, traces cleared at episode starts;
    returns the summed trace length."""
    T, B = action.shape
    total = 0
    for t in range(T):
        for b in range(B):
            if start[t, b]:
                for s in range(n_tr[b]):
                    slot[b, idx[b, s]] = -1
                n_tr[b] = 0
            if active[t, b]:
                qlambda_step(W, b, action[t, b], act_s[t, b], na_s[t, b], q[t, b], qn[t, b], rew[t, b], reach[t, b],
                             alpha, gamma, gl, cut_traces, step_cap, accumulating, trace_floor, slot, idx, val, n_tr)
                total += n_tr[b]
    return total


@njit(cache=True)
def part_draws(q, eps, rng):
    """Greedy ties (:func:`greedy_batch`) and ε-greedy's draws of every recorded batch step; returns Σ actions."""
    T, B, A = q.shape
    a_greedy = np.zeros(B, np.int64)
    action = np.zeros(B, np.int64)
    src = np.zeros(B, np.int64)
    total = 0
    for t in range(T):
        greedy_batch(q[t], rng, a_greedy)
        epsilon_greedy_draws(rng, eps, A, a_greedy, action, src)
        for b in range(B):
            total += action[b]
    return total


@njit(cache=True)
def part_bookkeeping(q, qn, rew, reach, active, act_n, na_n, gamma, max_steps, max_abs):
    """The episode statistics (:func:`account_step`), the divergence check over Q(s, ·), Q(s′, ·) and s ← s′."""
    T, B, A = q.shape
    ret, disc, disc_k = np.zeros(B), np.zeros(B), np.ones(B)
    n_steps = np.zeros(B, np.int64)
    goal, ended = np.zeros(B, np.bool_), np.zeros(B, np.bool_)
    act_s = np.zeros((B, act_n.shape[2]), np.int64)
    na_s = np.zeros(B, np.int64)
    n_end = 0
    for t in range(T):
        worst = 0.0
        for b in range(B):
            for j in range(A):
                v = max(abs(q[t, b, j]), abs(qn[t, b, j]))
                if not v <= worst:
                    worst = v
        if not worst <= max_abs:
            return -1
        for b in range(B):
            if account_step(b, rew[t, b], active[t, b], reach[t, b], gamma, max_steps, ret, disc, disc_k, n_steps,
                            goal, ended):
                n_end += 1
                n_steps[b] = 0
        shift_next(na_s, act_s, na_n[t], act_n[t])
    return n_end


@njit(cache=True)
def part_advice(node_w, act_s, na_s, q, rng):
    """SOM advice at ε = 1 (Algorithm 2): a uniform per agent, Q of the winner node's weights, its greedy action."""
    T, B, A = q.shape
    q_adv = np.zeros((B, A))
    a_adv = np.zeros(B, np.int64)
    action = np.zeros(B, np.int64)
    src = np.zeros(B, np.int64)
    u = np.empty(B)
    eps = np.ones(B)
    total = 0
    for t in range(T):
        for b in range(B):
            u[b] = rng.random()
        for b in range(B):
            q_active(node_w, b, act_s[t, b], na_s[t, b], q_adv[b])
        greedy_batch(q_adv, rng, a_adv)
        choose_where(u, eps, a_adv, 2, a_adv, action, src)
        for b in range(B):
            total += action[b]
    return total
