"""The four-room study's learning loop, compiled: :func:`learn_compiled` is :func:`agents.episodes.learn` for its arms.

:func:`learn_compiled` takes what :func:`agents.episodes.learn` takes in
:func:`evobot_sim.fourroom.study.run_arm` (B agents, one target task, a transition budget)
and returns the same :class:`agents.episodes.EpisodeLog`:

* **in the kernels**, every step of every agent until some agent's episode ends —
  :func:`evobot_sim.fourroom.fast_q.run_q_steps` for the Q-learning arms (a
  :class:`agents.qlearning.ParallelQLambda` at λ = 0 with ε-greedy, SOM advice, ε-β-greedy,
  similarity-gated advice or PPR's π-reuse), :func:`evobot_sim.fourroom.fast_sf.run_sf_steps`
  for the SF arms (an :class:`agents.sf.learner.SFLearner` acting ε-greedily on GPI);
* **in Python**, at every episode end, the reference's bookkeeping with the reference's
  objects: the log entries, ``strategy.end_episode`` and ``start_episode`` (PPR's policy draw),
  the env's restarts.

Both sides draw from the one generator, in the reference's order, so a seed gives the
reference's run; ``tests/test_fourroom_compiled.py`` checks the logs of every arm against
:func:`agents.episodes.learn` (bit for bit, except the SOM cosines' last bits:
:mod:`evobot_sim.fourroom.kernels`).  :func:`compilable` says why a job has no kernel (the
tabular features, another strategy or learner), and the study then runs the reference.
Only public names of :mod:`agents` are used.
"""

from __future__ import annotations

import numpy as np

from agents.episodes import EpisodeLog
from agents.exploration import EpsilonBetaGreedy, EpsilonGreedy, PolicyReuse, SimilarityGatedAdvice, SOMAdvice
from agents.qlearning import DivergenceError, ParallelQLambda
from agents.sf.kernels import from_kernel_layout, to_kernel_layout
from agents.sf.learner import SFLearner
from evobot_sim.fourroom.arms import PerAgent, WinnerCounter
from evobot_sim.fourroom.fast_q import EPSILON_BETA, EPSILON_GREEDY, GATED, REUSE_MODE, SOM_ADVICE, run_q_steps
from evobot_sim.fourroom.fast_sf import run_sf_steps
from evobot_sim.fourroom.features import StateFeatures
from evobot_sim.fourroom.kernels import TINY_NORM

__all__ = ["compilable", "learn_compiled"]


def _mode(strategy):
    """(kernel mode, the strategy the kernel stands for) or (None, why not)."""
    if type(strategy) is EpsilonGreedy:
        return EPSILON_GREEDY, strategy
    if isinstance(strategy, PerAgent) and all(type(p) is PolicyReuse for p in strategy.parts):
        return REUSE_MODE, strategy
    if isinstance(strategy, WinnerCounter):
        inner = strategy.inner
        if getattr(inner, "winner_mode", None) != "step" or not isinstance(inner.kb, (list, tuple)):
            return None, "advice needs the per-step winner and one knowledge base per agent"
        kind = {SOMAdvice: SOM_ADVICE, EpsilonBetaGreedy: EPSILON_BETA, SimilarityGatedAdvice: GATED}.get(type(inner))
        if kind is not None:
            return kind, inner
    return None, f"no compiled kernel for strategy {getattr(strategy, 'name', type(strategy).__name__)!r}"


def compilable(env, learner, strategy) -> str | None:
    """Why this (env, learner, strategy) has no compiled loop, or None."""
    if type(env.state_features) is not StateFeatures:
        return "the compiled loop knows the linear state features only (not the tabular ones)"
    if len(env.world.starts) != 1:
        return "the compiled loop expects one start cell"
    if isinstance(learner, SFLearner):
        agent = learner.agent
        if agent.cfg.lam != 0.0 or agent.cfg.w_rule == "lstsq":
            return "the compiled SF loop is one-step (λ = 0) with w_rule 'sgd' or 'oracle'"
        if type(strategy) is not EpsilonGreedy:
            return "the compiled SF loop acts ε-greedily on GPI"
        return None
    if not isinstance(learner, ParallelQLambda) or learner.T != 1:
        return "the compiled Q loop needs the dense engine with one task"
    cfg = learner.config
    if cfg.lam != 0.0 or cfg.apply != "all":
        return "the compiled Q loop is one-step Q-learning (λ = 0, apply='all')"
    mode, why = _mode(strategy)
    return why if mode is None else None


def _advice_arrays(inner, B, A, F):
    """Every agent's knowledge base as zero-padded (B, N, A, F) nodes, (B, A·F, N) columns, norms, counts."""
    kbs = inner.kb
    if len(kbs) != B:
        raise ValueError(f"{len(kbs)} knowledge bases for {B} agents")
    N = max(len(kb.nodes) for kb in kbs)
    nodes = np.zeros((B, N, A, F))
    norms = np.zeros((B, N))
    n_nodes = np.array([len(kb.nodes) for kb in kbs], np.int64)
    for b, kb in enumerate(kbs):
        nodes[b, :n_nodes[b]] = np.asarray(kb.nodes).reshape(-1, A, F)
        norms[b, :n_nodes[b]] = kb.node_norms
    if ((norms > 0) & (norms < TINY_NORM)).any():
        raise ValueError("a knowledge-base node's norm is tiny (the reference rescales it): no compiled advice")
    return nodes, np.ascontiguousarray(nodes.reshape(B, N, A * F).transpose(0, 2, 1)), norms, n_nodes


def learn_compiled(env, learner, target: int, strategy, n_episodes: int, rng: np.random.Generator,
                   max_steps: int, step_budget: int) -> EpisodeLog:
    """:func:`agents.episodes.learn` (same arguments, same log) on the compiled path; module docstring.

    Raises ``ValueError`` for what has no kernel (:func:`compilable`) and
    :class:`agents.qlearning.DivergenceError` where the reference would.
    """
    why = compilable(env, learner, strategy)
    if why is not None:
        raise ValueError(why)
    if target != 0 or n_episodes < step_budget:
        raise ValueError("the compiled loop learns one target task for a transition budget of at most n_episodes")
    world, B = env.world, env.n_agents
    wt = np.ascontiguousarray(np.broadcast_to(env.w, (B, world.d)), np.float64)
    shape = (B, n_episodes)
    log = EpisodeLog(*(np.zeros(shape) for _ in range(2)), np.zeros(shape, np.int64), np.zeros(shape, bool),
                     *(np.zeros(shape, np.int64) for _ in range(4)), np.full(shape, np.nan), np.full(shape, np.nan))
    done_eps = np.zeros(B, np.int64)
    ret, disc, disc_k, n_steps = np.zeros(B), np.zeros(B), np.ones(B), np.zeros(B, np.int64)
    n_adv, n_diff, n_rand, n_reuse = (np.zeros(B, np.int64) for _ in range(4))
    cos_sum = np.zeros(B)
    goal, ended, total = np.zeros(B, bool), np.zeros(B, bool), np.zeros(1, np.int64)
    world_args = (env.cell, env.collected, world.move, world.object_at, world.object_class, world.goal,
                  world.n_cells, world.n_objects, wt)
    env.reset(rng, np.ones(B, bool))
    learner.reset_traces()
    strategy.start_episode(learner.weights(target), rng, None)
    if env.cell.dtype != np.int64 or env.collected.dtype != np.int64:
        raise ValueError("the env's cell and collected arrays must be int64 (the kernel updates them in place)")
    sf = isinstance(learner, SFLearner)
    if sf:
        step, finish = _sf_stepper(learner, env, strategy, world_args, log_arrays=(ret, disc, disc_k, n_steps, n_rand),
                                   max_steps=max_steps, budget=step_budget, total=total, rng=rng, goal=goal, ended=ended)
    else:
        step, finish = _q_stepper(learner, env, strategy, world_args,
                                  (ret, disc, disc_k, n_steps, n_adv, n_diff, n_rand, n_reuse, cos_sum),
                                  max_steps, step_budget, total, rng, goal, ended)
    try:
        while True:
            step()
            # the reference's episode-end bookkeeping (agents.episodes.learn), line for line
            idx = np.flatnonzero(ended)
            k = done_eps[idx]
            for arr, val in ((log.returns, ret), (log.discounted, disc), (log.steps, n_steps), (log.reached, goal),
                             (log.advice, n_adv), (log.advice_differs, n_diff), (log.random, n_rand),
                             (log.reuse, n_reuse)):
                arr[idx, k] = val[idx]
            with np.errstate(invalid="ignore", divide="ignore"):
                log.winner_cos[idx, k] = np.where(n_adv[idx] > 0, cos_sum[idx] / n_adv[idx], np.nan)
            strategy.end_episode(disc.copy(), ended.copy())
            done_eps[idx] += 1
            if total[0] >= step_budget:
                break
            for arr in (ret, disc, cos_sum):
                arr[idx] = 0.0
            disc_k[idx] = 1.0
            for arr in (n_steps, n_adv, n_diff, n_rand, n_reuse):
                arr[idx] = 0
            mask = ended.copy()
            env.reset(rng, mask)
            learner.reset_traces(mask)
            strategy.start_episode(learner.weights(target), rng, mask)
    finally:
        finish()
    return log


def _q_stepper(learner, env, strategy, world_args, stats, max_steps, budget, total, rng, goal, ended):
    """The Q-learning arms' kernel call (and what it reads back into the strategy after each call)."""
    cfg = learner.config
    B, A, F = learner.B, learner.A, learner.F
    W = learner.W.reshape(B, A, F)  # a view: the kernel updates the learner's weights in place
    if not np.shares_memory(W, learner.W):
        raise RuntimeError("learner weights are not contiguous")
    mode, inner = _mode(strategy)
    eps, beta, thr, gate_random = float(getattr(inner, "epsilon", 0.0)), 0.0, 0.0, False
    nodes, nodes_t, norms, n_nodes = np.zeros((1, 1, 1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 1)), np.zeros(1, np.int64)
    counts, memo = np.zeros((1, 1), np.int64), np.zeros((1, 1), np.int8)
    lib, nu = np.zeros((1, 1, 1, 1)), 1.0
    parts = strategy.parts if mode == REUSE_MODE else []
    if mode in (SOM_ADVICE, EPSILON_BETA, GATED):
        nodes, nodes_t, norms, n_nodes = _advice_arrays(inner, B, A, F)
        counts = strategy.counts
        memo = np.full((B, env.world.n_cells << env.world.n_objects), -1, np.int8)
        if counts.shape[1] < nodes.shape[1]:
            raise ValueError("the winner counter has fewer columns than the knowledge bases have nodes")
        beta = float(getattr(inner, "beta", 0.0))
        thr = float(getattr(inner, "threshold", 0.0))
        gate_random = getattr(inner, "fallback", "") == "random"
    if parts:
        eps, nu = parts[0].epsilon, parts[0].nu
        if any(p.epsilon != eps or p.nu != nu for p in parts):
            raise ValueError("PPR's agents must share ε and ν")
        lib = np.ascontiguousarray(np.stack([p.library for p in parts]), np.float64)
    choice, psi_h = np.full(B, -1, np.int64), np.zeros(B)

    def step():
        if parts:
            choice[:] = [int(p.choice[0]) for p in parts]
            psi_h[:] = [float(p.psi_h[0]) for p in parts]
        status = run_q_steps(W, *world_args, mode, eps, beta, thr, gate_random, nodes, nodes_t, norms, n_nodes, counts,
                             memo, lib, choice, psi_h, nu, cfg.alpha, cfg.gamma, cfg.step_cap, cfg.max_abs_value, *stats,
                             max_steps, budget, total, rng, goal, ended)
        for b, p in enumerate(parts):
            p.psi_h = np.array([psi_h[b]])
        if status == -1:
            raise DivergenceError(f"Q(λ) diverged: max |Q| > {cfg.max_abs_value:g} (compiled loop, α={cfg.alpha})")
        if status == -2:
            raise RuntimeError("a target's weight norm is tiny: the compiled advice cannot follow the reference")

    return step, lambda: None


def _sf_stepper(learner, env, strategy, world_args, log_arrays, max_steps, budget, total, rng, goal, ended):
    """The SF arms' kernel call; ``finish`` copies Θ and the counters back into the agent."""
    agent = learner.agent
    cfg = agent.cfg
    B, J, A, F, d = agent.theta.shape
    w = agent.reward.w  # read as it is: its memory layout decides the reference's einsum order
    if not w.flags.c_contiguous and cfg.w_rule == "sgd":
        raise RuntimeError("the fitted w must be C-contiguous: the kernel updates it")
    lanes = w.strides[1] == w.itemsize
    theta_k = to_kernel_layout(agent.theta)
    w_src = np.ascontiguousarray(agent.w_src if J > 1 else np.zeros((B, 1, d)))
    term_src = np.ascontiguousarray(agent.term_src if J > 1 else np.full((B, 1), -1, np.int64))
    counts = np.stack([agent.gpi_source_steps, agent.source_updates], axis=1).astype(np.int64)
    ret, disc, disc_k, n_steps, n_rand = log_arrays

    def step():
        status = run_sf_steps(theta_k, w, lanes, cfg.w_rule == "sgd", cfg.alpha_w, w_src, term_src,
                              cfg.variant == "sfql" and J > 1, *world_args, strategy.epsilon, cfg.alpha, cfg.gamma,
                              cfg.step_cap, cfg.max_abs_value, counts, ret, disc, disc_k, n_steps, n_rand, max_steps,
                              budget, total, rng, goal, ended)
        if status < 0:
            raise DivergenceError(f"successor features diverged: max |δ| > {cfg.max_abs_value:g} (compiled loop, "
                                  f"{'target' if status == -1 else 'source'} update)")

    def finish():
        from_kernel_layout(theta_k, agent.theta)
        agent.gpi_source_steps[:] = counts[:, 0]
        agent.source_updates[:] = counts[:, 1]

    return step, finish
