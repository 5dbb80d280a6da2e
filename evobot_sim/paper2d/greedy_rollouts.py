"""The paper's greedy evaluation, compiled: :meth:`KinematicWorld2D.evaluate_greedy` (``match="contains"``,
``mode="paper"``) with numba.

R weight vectors × ``n_starts`` random starts, the greedy policy for ``horizon`` steps, every
rollout stopping at its goal (Section 4.1).  :func:`_rollouts_step_by_step` is that loop as
the reference runs it, one step of every live rollout at a time.  :func:`_rollouts` gives the
same returns and leaves the generator in the same state, faster, by seeing when a rollout's
future is already known:

* **A cycle.**  A rollout back at the very position it had k ≤ :data:`CYCLE` steps ago
  (a bump or a stay is k = 1), after k steps each taken by the row's *unique* greedy action,
  repeats those k steps for ever: the same state gives the same Q row, the same action, the
  same next position and reward.  It is *parked*: its rewards are added from the cycle, and it
  is neither featurised, valued nor moved.
* **The draws.**  Ties are broken with one (live rows × A) block of uniforms whenever any row
  ties (:func:`~agents.qlearning.kernels.greedy_batch`), so a parked rollout keeps its place in
  such a block and its A uniforms are drawn.  With a unique maximum the block's rule picks that
  action unless its uniform is exactly 0.0 (then action 0); if that ever happens to a parked
  rollout, :func:`evaluate_greedy_compiled` reruns the evaluation step by step from the saved
  generator state.
* **The rest of the horizon.**  Once every live rollout is parked no row can tie and nothing is
  drawn any more: the remaining steps are added in closed form (the cycle's rewards, step by
  step, in order — the same sums).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agents.qlearning.kernels import greedy_batch, leaf
from evobot_sim.paper2d.world_kernel import active_features, evaluation_inputs, rollout_starts, step_live, world_step

__all__ = ["CYCLE", "evaluate_greedy_compiled"]

#: the longest cycle of a greedy rollout that is recognised (a bump or a stay is a cycle of 1)
CYCLE = 4


def evaluate_greedy_compiled(world, W, spec, patterns, rng, n_starts: int = 100, horizon: int = 100) -> np.ndarray:
    """:meth:`KinematicWorld2D.evaluate_greedy` (``match="contains"``, ``mode="paper"``), compiled.

    The same protocol and the same numbers: the Q rows and the tabulated stimulus rows come
    from the reference's own :class:`~evobot_sim.paper2d.world._SparseLinearQ`, the start
    points and the tie draws from ``rng`` in the reference's order, and the mean over the
    starts is numpy's (its pairwise sum).  Layouts with obstacle boxes: use the reference.
    """
    W = np.asarray(W, dtype=np.float64)
    if W.ndim == 2:
        W = W[None]
    R = W.shape[0]
    q_of, feat, req, arena = evaluation_inputs(world, spec, W, patterns, R, n_starts)
    env_rows = q_of.env_rows if q_of.n_env else np.zeros((1, world.n_actions))
    args = (q_of.rows, env_rows, q_of.F, q_of.n_env, *feat, req, *arena, R, n_starts, horizon)
    state = rng.bit_generator.state
    ret = np.zeros(R * n_starts)
    if not _rollouts(*args, rng, ret):  # a draw changed a parked rollout's action: step by step instead
        rng.bit_generator.state = state
        ret = _rollouts_step_by_step(*args, rng)
    return ret.reshape(R, n_starts).mean(axis=1)


@leaf
def _q_row(rows, env_rows, F, n_env, owner, pos, bits, i, low, scale, top, offset, onehot, act, q, j):
    """Q(s, ·) of rollout ``i`` (driven by weights ``owner``) into ``q[j]``: the state rows, then the stimulus row."""
    A = rows.shape[1]
    na = active_features(pos, bits, i, low, scale, top, offset, onehot, 0, act)  # the state rows only
    for a in range(A):
        v = rows[owner * F + act[0], a]
        for m in range(1, na):
            v += rows[owner * F + act[m], a]
        q[j, a] = v
    if n_env:
        code = 0
        for s in range(n_env):
            if bits[i, s] != 0.0:
                code += 1 << s
        for a in range(A):
            q[j, a] += env_rows[owner * (1 << n_env) + code, a]


@njit(cache=True)
def _rollouts_step_by_step(rows, env_rows, F, n_env, onehot, low, scale, top, offset, req, moves, free_lo, free_hi,
                           centers, radii, rewards, R, n_starts, horizon, rng):
    """Every live rollout one step at a time, as the reference: returns each rollout's return (R·n_starts,)."""
    N = R * n_starts
    A = rows.shape[1]
    pos, bits, n_req = rollout_starts(N, req, free_lo, free_hi, centers, radii, rng)
    live = np.arange(N)  # rollouts still running, in the reference's order
    n_live = N
    ret = np.zeros(N)
    q = np.zeros((N, A))
    acts = np.zeros(N, np.int64)
    act = np.zeros(8, np.int64)
    for _ in range(horizon):
        for j in range(n_live):
            i = live[j]
            _q_row(rows, env_rows, F, n_env, i // n_starts, pos, bits, i, low, scale, top, offset, onehot, act, q, j)
        greedy_batch(q[:n_live], rng, acts[:n_live])  # the first n_live rows: one tie block for all
        n_live = step_live(live, n_live, acts, pos, bits, moves, free_lo, free_hi, centers, radii, req, n_req, rewards,
                           ret)
        if n_live == 0:
            break
    return ret


@njit(cache=True)
def _rollouts(rows, env_rows, F, n_env, onehot, low, scale, top, offset, req, moves, free_lo, free_hi, centers, radii,
              rewards, R, n_starts, horizon, rng, ret):
    """The rollouts with cycles parked (module docstring), returns into ``ret``.  False if a tie block's draw
    changed a parked rollout's action (``ret`` is then incomplete)."""
    N = R * n_starts
    A = rows.shape[1]
    pos, bits, n_req = rollout_starts(N, req, free_lo, free_hi, centers, radii, rng)
    live = np.arange(N)  # rollouts still running, in the reference's order
    n_live = N
    q = np.zeros((N, A))
    acts = np.zeros(N, np.int64)
    act = np.zeros(8, np.int64)
    # per rollout: its last CYCLE steps (ring t % CYCLE): position before, action, reward, unique greedy action
    h_pos = np.zeros((N, CYCLE, 2))
    h_a = np.zeros((N, CYCLE), np.int64)
    h_r = np.zeros((N, CYCLE))
    h_det = np.zeros((N, CYCLE), np.bool_)
    period = np.zeros(N, np.int64)  # a parked rollout's cycle length k (0: not parked) ...
    since = np.zeros(N, np.int64)  # ... and the step it was parked at (its cycle: steps since-k .. since-1)
    n_parked = 0
    for t in range(horizon):
        if n_parked == n_live:  # every live rollout repeats its cycle; no row can tie, nothing is drawn
            for j in range(n_live):
                i = live[j]
                for u in range(t, horizon):
                    ret[i] += h_r[i, _cycle_slot(period[i], since[i], u)]
            return True
        slot = t % CYCLE
        for j in range(n_live):
            i = live[j]
            if period[i] == 0:
                k = _cycle_length(i, t, pos, h_pos, h_det)
                if k:
                    period[i], since[i] = k, t
                    n_parked += 1
            if period[i]:
                acts[j] = h_a[i, _cycle_slot(period[i], since[i], t)]
                continue
            h_pos[i, slot, 0], h_pos[i, slot, 1] = pos[i, 0], pos[i, 1]
            _q_row(rows, env_rows, F, n_env, i // n_starts, pos, bits, i, low, scale, top, offset, onehot, act, q, j)
        tie = _greedy_live(q, live, n_live, period, rng, acts)
        if tie < 0:
            return False
        n_keep = 0
        for j in range(n_live):
            i = live[j]
            if period[i]:
                ret[i] += h_r[i, _cycle_slot(period[i], since[i], t)]
            else:
                h_a[i, slot] = acts[j]
                h_det[i, slot] = tie == 0 or _unique_greedy(q, j, acts[j])
                r, reached, _ = world_step(pos, bits, i, acts[j], moves, free_lo, free_hi, centers, radii, req, n_req,
                                           rewards)
                ret[i] += r
                h_r[i, slot] = r
                if reached:
                    continue
            live[n_keep] = i
            n_keep += 1
        n_live = n_keep
        if n_live == 0:
            break
    return True


@leaf
def _cycle_slot(k, since, t):
    """The ring slot of the step of its cycle that a rollout parked at ``since`` with period ``k`` repeats at ``t``."""
    return (since - k + (t - since) % k) % CYCLE


@leaf
def _cycle_length(i, t, pos, h_pos, h_det):
    """k if rollout ``i`` is back at its position of k ≤ CYCLE steps ago after k unique greedy actions, else 0."""
    for k in range(1, min(CYCLE, t) + 1):
        s = (t - k) % CYCLE
        if not h_det[i, s]:
            return 0
        if pos[i, 0] == h_pos[i, s, 0] and pos[i, 1] == h_pos[i, s, 1]:
            return k
    return 0


@leaf
def _unique_greedy(q, j, a):
    """True if action ``a`` is row ``j``'s only maximum (no tie: a draw could not have chosen it)."""
    for k in range(q.shape[1]):
        if k != a and not q[j, k] < q[j, a]:
            return False
    return True


@leaf
def _greedy_live(q, live, n_live, period, rng, acts):
    """:func:`~agents.qlearning.kernels.greedy_batch` over the first ``n_live`` rows, the parked ones (their
    ``acts`` set, their Q rows stale) taking part in the tie block only.  Returns 1 if a block was drawn, 0 if not,
    −1 if its draw changed a parked rollout's action."""
    A = q.shape[1]
    any_tie = False
    for j in range(n_live):
        if period[live[j]]:
            continue
        best = 0
        for a in range(1, A):
            if q[j, a] > q[j, best]:
                best = a
        acts[j] = best
        c = 0
        for a in range(A):
            if q[j, a] == q[j, best]:
                c += 1
        if c > 1:
            any_tie = True
    if not any_tie:
        return 0
    for j in range(n_live):
        if period[live[j]]:  # a unique maximum keeps its action unless its uniform is exactly 0.0
            for a in range(A):
                u = rng.random()
                if a == acts[j] and u == 0.0 and a != 0:
                    return -1
            continue
        m = q[j, acts[j]]
        best, best_v = 0, -1.0
        for a in range(A):
            u = rng.random()
            v = u if q[j, a] == m else 0.0
            if v > best_v:
                best, best_v = a, v
        acts[j] = best
    return 1
