"""Compiled (numba) step of the 2D world, one agent at a time: :class:`~evobot_sim.paper2d.nav.GoalNav` in a loop.

The reference is :meth:`GoalNav.step` / :meth:`GoalNav.features` (batched numpy); these
kernels do the same floating-point operations per agent, so positions, stimulus bits,
rewards and feature indices are bit-identical (``tests/test_paper2d_kernel.py``):

* move: ``cand = pos + moves[a]``; a bump (the candidate leaves the free rectangle
  ``[free_lo, free_hi]``, closed) leaves the agent where it was (Section 4.1, the world's
  docstring).  Layouts with interior obstacle boxes are not compiled (the reference
  handles them; :func:`check_compilable` says so).
* stimulus bit s: ``dx² + dy² <= r_s²`` (:func:`arena.geometry.in_circles`, same order).
* goal of a per-agent pattern ("contains"): ``Σ_s bits_s·req_s >= n_req``.
* reward: goal +100, else bump −100, else −10.
* features: the active indices of ``FeatureSpec`` "onehot" (present stimulus bits, then
  one bin per dimension plus its offset) or "tabular" (one cell), ascending.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from agents.qlearning.kernels import leaf
from evobot_sim.paper2d.world import _SparseLinearQ

__all__ = ["WorldArrays", "active_features", "check_compilable", "evaluation_inputs", "rollout_starts", "step_live",
           "world_step"]


class WorldArrays:
    """The arrays the kernels need, read from a :class:`GoalNav` (per-agent patterns)."""

    def __init__(self, env):
        check_compilable(env)
        w = env.world
        self.moves = np.ascontiguousarray(w.moves, dtype=np.float64)
        self.free_lo = np.asarray(w.free_lo, np.float64)
        self.free_hi = np.asarray(w.free_hi, np.float64)
        self.centers = np.ascontiguousarray(w.stimulus_centers, dtype=np.float64).reshape(-1, 2)
        self.radii = np.asarray(w.stimulus_radii, np.float64).reshape(-1)
        self.req = np.ascontiguousarray(env.req, dtype=np.float64)
        self.n_req = np.asarray(env.n_req, np.float64)
        self.rewards = np.array([w.goal_reward, w.bump_reward, w.step_reward])
        self.low = np.asarray(env._low, np.float64)
        self.scale = np.asarray(env._scale, np.float64)
        self.top = np.asarray(env._top, np.int64)
        self.offset = np.asarray(env._offset, np.int64)
        self.onehot = env.spec.kind == "onehot"
        self.n_env = int(env.spec.n_env) if self.onehot else 0
        self.max_active = self.n_env + len(self.low) if self.onehot else 1


def check_compilable(env) -> None:
    """Raise ``ValueError`` (naming the reason) if the compiled step cannot reproduce ``env``."""
    if len(env.world.box_lo):
        raise ValueError("the compiled 2D step has no obstacle boxes: use engine 'numpy' for this layout")
    if env.goal_points is not None or not env.per_agent:
        raise ValueError("the compiled 2D step needs per-agent stimulus-pattern goals")
    if env.spec.kind not in ("onehot", "tabular"):
        raise ValueError(f"the compiled 2D step has no {env.spec.kind!r} features")


@leaf
def world_step(pos, bits, b, a, moves, free_lo, free_hi, centers, radii, req, n_req, rewards):
    """Move agent ``b`` by action ``a`` (in place: ``pos[b]``, ``bits[b]``); returns (reward, reached, bumped)."""
    cx = pos[b, 0] + moves[a, 0]
    cy = pos[b, 1] + moves[a, 1]
    bumped = not ((cx >= free_lo[0]) and (cx <= free_hi[0]) and (cy >= free_lo[1]) and (cy <= free_hi[1]))
    if not bumped:
        pos[b, 0] = cx
        pos[b, 1] = cy
    present = 0.0
    for s in range(centers.shape[0]):
        dx = pos[b, 0] - centers[s, 0]
        dy = pos[b, 1] - centers[s, 1]
        d2 = dx * dx
        d2 += dy * dy
        bit = 1.0 if d2 <= radii[s] * radii[s] else 0.0
        bits[b, s] = bit
        present += bit * req[b, s]
    reached = present >= n_req[b]
    if reached:
        r = rewards[0]
    elif bumped:
        r = rewards[1]
    else:
        r = rewards[2]
    return r, reached, bumped


@njit(cache=True)
def rollout_starts(N, req, free_lo, free_hi, centers, radii, rng):
    """The evaluation's N random starts (the reference's draws, in its order): positions, stimulus bits, n_req − ½.

    ``rng.uniform(free_lo, free_hi, size=(N, 2))`` = low + (high − low)·u, row-major; ``n_req[i]``
    is the number of stimuli rollout i's goal requires, minus ½ (the goal test's threshold).
    """
    S = centers.shape[0]
    pos = np.empty((N, 2))
    for i in range(N):
        for d in range(2):
            pos[i, d] = free_lo[d] + (free_hi[d] - free_lo[d]) * rng.random()
    bits = np.zeros((N, S))
    n_req = np.empty(N)
    for i in range(N):
        c = 0.0
        for s in range(S):
            c += req[i, s]
        n_req[i] = c - 0.5
        _stimuli_at(pos, i, centers, radii, bits)
    return pos, bits, n_req


@leaf
def _stimuli_at(pos, i, centers, radii, bits):
    """bits[i, s] = 1 where rollout ``i`` lies within stimulus ``s``'s radius (the reference's test, same order)."""
    for s in range(centers.shape[0]):
        dx = pos[i, 0] - centers[s, 0]
        dy = pos[i, 1] - centers[s, 1]
        d2 = dx * dx
        d2 += dy * dy
        bits[i, s] = 1.0 if d2 <= radii[s] * radii[s] else 0.0


@leaf
def active_features(pos, bits, b, low, scale, top, offset, onehot, n_env, act):
    """Active feature indices of agent ``b`` into ``act`` (ascending); returns their number."""
    n = 0
    if onehot:
        for s in range(n_env):
            if bits[b, s] != 0.0:
                act[n] = s
                n += 1
        for d in range(low.shape[0]):
            k = int(math.floor((pos[b, d] - low[d]) * scale[d]))
            k = min(max(k, 0), top[d])
            act[n] = k + offset[d]
            n += 1
        return n
    cell = 0
    for d in range(low.shape[0]):
        k = int(math.floor((pos[b, d] - low[d]) * scale[d]))
        k = min(max(k, 0), top[d])
        cell += k * offset[d]
    act[0] = cell
    return 1


# ---------------------------------------------------------------------- evaluation
def evaluation_inputs(world, spec, W, patterns, R: int, n_starts: int):
    """What the compiled evaluations (greedy in :mod:`evobot_sim.paper2d.greedy_rollouts`, GPI in
    :mod:`evobot_sim.paper2d.gpi_kernel`) pass their rollouts.

    ``W`` (M, A, F): the weight rows, R agents' (× J policies for GPI).  Returns ``(q_of,
    features, req, arena)``: the reference's :class:`~evobot_sim.paper2d.world._SparseLinearQ`
    of ``W``, the feature arrays ``(onehot, low, scale, top, offset)``, every rollout's
    required pattern (R·n_starts, S) and the world's ``(moves, free_lo, free_hi, centers,
    radii, rewards)``.  Layouts with obstacle boxes have no kernel (ValueError).
    """

    if len(world.box_lo):
        raise ValueError("the compiled evaluation has no obstacle boxes: use engine 'numpy' for this layout")
    q_of = _SparseLinearQ(W, spec, world.n_actions, world.n_stimuli)
    req = np.ascontiguousarray(np.repeat(world._resolve_patterns(patterns, R), n_starts, axis=0), dtype=np.float64)
    onehot = spec.kind == "onehot"
    dims = spec.dims
    features = (onehot, np.array([d.low for d in dims], np.float64),
                np.array([d.bins / (d.high - d.low) for d in dims], np.float64),
                np.array([d.bins - 1 for d in dims], np.int64),
                np.array(spec._offsets if onehot else [dims[1].bins, 1], np.int64))
    arena = (np.ascontiguousarray(world.moves), np.asarray(world.free_lo, np.float64),
             np.asarray(world.free_hi, np.float64),
             np.ascontiguousarray(world.stimulus_centers, dtype=np.float64).reshape(-1, 2),
             np.asarray(world.stimulus_radii, np.float64).reshape(-1),
             np.array([world.goal_reward, world.bump_reward, world.step_reward]))
    return q_of, features, req, arena


@njit(cache=True, inline="always")  # a hot-loop helper: inlined, not called
def step_live(live, n_live, acts, pos, bits, moves, free_lo, free_hi, centers, radii, req, n_req, rewards, ret):
    """One step of the first ``n_live`` rollouts (``live``: their indices, ``acts``: their actions): returns add to
    ``ret``; the rollouts that reached their goal leave ``live``.  Returns the new number of live rollouts."""
    n_keep = 0
    for j in range(n_live):
        i = live[j]
        r, reached, _ = world_step(pos, bits, i, acts[j], moves, free_lo, free_hi, centers, radii, req, n_req, rewards)
        ret[i] += r
        if not reached:
            live[n_keep] = i
            n_keep += 1
    return n_keep


