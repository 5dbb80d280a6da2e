"""``evobot-sim bench kernel --parts``: the compiled 2D learning step timed part by part.

One ε-greedy job (``--agents`` agents × 9 actions × 204 features, the paper2d config) is
learned once on the compiled step with every agent-step recorded
(:func:`evobot_sim.paper2d.kernel_parts.record_steps`); then, interleaved, best of
``--repeat`` rounds in one process: the minimal compiled Q(λ) step (features given, traces
flushed), each part of the real step replayed on its own over the record
(:mod:`evobot_sim.paper2d.kernel_parts`), the evaluation and the per-episode SOM winner (on the
production code, amortised per learning agent-step at the job's episodes per agent-step), and
the real step (:func:`~evobot_sim.paper2d.fast_learn.learn_compiled` on the same job, its
compiled part and its Python episode ends apart).  Printed: µs per agent-step and the ratio
to the minimal step.
"""

from __future__ import annotations

import json
import time

import numpy as np


def job_setting(args):
    """The 2D ε-greedy job both kernel benchmarks time: (config, world, spec, task patterns, env, learner, generator)."""
    from agents.qlearning.qlambda import ParallelQLambda
    from evobot_sim.paper2d.config import Paper2DConfig
    from evobot_sim.paper2d.nav import GoalNav
    from evobot_sim.paper2d.world import KinematicWorld2D

    c = Paper2DConfig()
    world = KinematicWorld2D(c.layout)
    spec = c.spec(world)
    names = world.layout.task_names
    P = np.array([world.layout.task_pattern(names[b % len(names)]) for b in range(args.agents)], np.float64)
    rng = np.random.default_rng([args.seed, 16])
    learner = ParallelQLambda(args.agents, 1, world.n_actions, spec.n_features, c.qlambda, rng)
    env = GoalNav(world, spec, P, args.agents, per_agent=True)
    return c, world, spec, P, env, learner, rng


def _real(args):
    """learn_compiled on the bench job: (total seconds, seconds inside the compiled kernel, log)."""
    from agents.exploration.strategies import EpsilonGreedy
    from evobot_sim.paper2d import fast_learn
    from evobot_sim.paper2d.nav import EndMask

    _, _, _, _, env, learner, rng = job_setting(args)
    inner = fast_learn._run_until_episode_end
    spent = [0.0]

    def timed(*a):
        t = time.perf_counter()
        r = inner(*a)
        spent[0] += time.perf_counter() - t
        return r

    fast_learn._run_until_episode_end = timed
    try:
        t = time.perf_counter()
        log = fast_learn.learn_compiled(env, learner, 0, EndMask(EpsilonGreedy(args.epsilon)), args.episodes, rng,
                                        max_steps=args.max_steps)
        total = time.perf_counter() - t
    finally:
        fast_learn._run_until_episode_end = inner
    return total, spent[0], log


def _timed(fn, *a):
    t = time.perf_counter()
    out = fn(*a)
    return time.perf_counter() - t, out


def run_parts(args) -> int:
    from agents.exploration.strategies import SOMAdvice
    from agents.qlearning.kernels import TRACE_FLOOR, SparseTraces
    from evobot_sim.paper2d import kernel_parts as kp
    from evobot_sim.paper2d.study import _RandomMap
    from evobot_sim.paper2d.greedy_rollouts import evaluate_greedy_compiled
    from evobot_sim.paper2d.world_kernel import WorldArrays

    c, world, spec, P, env, learner, rng = job_setting(args)
    rec = kp.record_steps(env, learner, args.epsilon, args.episodes, rng, args.max_steps)
    _, _, log = _real(args)  # compiles; and the record is the real run's
    same = bool(np.array_equal(log.steps, rec.steps))
    wa = WorldArrays(env)
    q = c.qlambda
    B, A, F = rec.W.shape
    n = rec.agent_steps
    n_episodes = int((rec.steps > 0).sum())
    maps = [_RandomMap(4, A * F, np.random.default_rng([args.seed, 5, b])) for b in range(B)]
    som = SOMAdvice(maps, 1.0, winner="episode")
    node_w = np.random.default_rng([args.seed, 6]).uniform(-1, 1, (B, A, F))
    eval_rng = np.random.default_rng([args.seed, 99])
    n_eval_rows = 128  # the study's evaluation batch
    W_eval = np.repeat(rec.W, -(-n_eval_rows // B), axis=0)[:n_eval_rows]
    P_eval = np.repeat(P, -(-n_eval_rows // B), axis=0)[:n_eval_rows]

    def fresh_traces():
        t = SparseTraces(B, A * F)
        return t.slot, t.idx, t.val, t.n

    parts = {
        "minimal Q(λ) step (features given, traces flushed)": lambda: kp.minimal_step(
            rec.W0.copy(), rec.act_s, rec.na_s, rec.act_n, rec.na_n, rec.action, rec.rew, rec.reach, rec.active,
            q.alpha, q.gamma),
        "world step + bump test": lambda: kp.part_world(
            rec.pos, rec.action, wa.moves, wa.free_lo, wa.free_hi, wa.centers, wa.radii, wa.req, wa.n_req, wa.rewards,
            env.bits.shape[1]),
        "features of s'": lambda: kp.part_features(rec.pos_n, rec.bits_n, wa.low, wa.scale, wa.top, wa.offset,
                                                   wa.onehot, wa.n_env, np.zeros_like(rec.act_n)),
        "Q(s,.) and Q(s',.)": lambda: kp.part_q(rec.W, rec.act_s, rec.na_s, rec.act_n, rec.na_n,
                                                 np.empty_like(rec.q), np.empty_like(rec.qn)),
        "trace update (sparse list)": lambda: kp.part_trace(
            rec.W0.copy(), rec.action, rec.act_s, rec.na_s, rec.q, rec.qn, rec.rew, rec.reach, rec.active, rec.start,
            q.alpha, q.gamma, q.gamma * q.lam, q.cut_traces, q.step_cap, q.trace == "accumulating", TRACE_FLOOR,
            *fresh_traces()),
        "draws (greedy ties, eps-greedy)": lambda: kp.part_draws(rec.q, np.full(B, args.epsilon),
                                                                  np.random.default_rng(1)),
        "episode bookkeeping (in kernel)": lambda: kp.part_bookkeeping(
            rec.q, rec.qn, rec.rew, rec.reach, rec.active, rec.act_n, rec.na_n, q.gamma, args.max_steps,
            q.max_abs_value),
        "advice at eps = 1 (in kernel)": lambda: kp.part_advice(node_w, rec.act_s, rec.na_s, rec.q,
                                                                np.random.default_rng(2)),
    }
    per_episode = {
        "SOM winner (Python, per episode)": lambda: som.start_episode(rec.W.reshape(B, A * F), rng, None),
        "evaluation (per episode)": lambda: evaluate_greedy_compiled(world, W_eval, spec, P_eval, eval_rng,
                                                                     c.eval_starts, c.eval_horizon),
    }
    per_ep_calls = {"SOM winner (Python, per episode)": B, "evaluation (per episode)": n_eval_rows}
    for f in (*parts.values(), *per_episode.values()):
        f()  # compile or load from the cache: not timed
    best = {k: np.inf for k in (*parts, *per_episode, "real step: compiled kernel", "real step: Python episode ends",
                                "real step (learn_compiled)")}
    for _ in range(args.repeat):
        for k, f in parts.items():
            best[k] = min(best[k], _timed(f)[0])
        for k, f in per_episode.items():
            best[k] = min(best[k], _timed(f)[0] / per_ep_calls[k] * n_episodes)
        total, kernel, _ = _real(args)
        best["real step (learn_compiled)"] = min(best["real step (learn_compiled)"], total)
        best["real step: compiled kernel"] = min(best["real step: compiled kernel"], kernel)
        best["real step: Python episode ends"] = min(best["real step: Python episode ends"], total - kernel)
    us = {k: v / n * 1e6 for k, v in best.items()}
    floor = us["minimal Q(λ) step (features given, traces flushed)"]
    in_kernel = [k for k in parts if not k.startswith(("minimal", "advice"))]
    us["sum of the ε-greedy step's in-kernel parts"] = sum(us[k] for k in in_kernel)
    order = [*parts, "sum of the ε-greedy step's in-kernel parts", "real step: compiled kernel",
             "real step: Python episode ends", "real step (learn_compiled)", *per_episode]
    out = {"agents": B, "epsilon": args.epsilon, "agent_steps": n, "episodes": n_episodes,
           "mean_trace_length": float(kp.part_trace(
               rec.W0.copy(), rec.action, rec.act_s, rec.na_s, rec.q, rec.qn, rec.rew, rec.reach, rec.active,
               rec.start, q.alpha, q.gamma, q.gamma * q.lam, q.cut_traces, q.step_cap, q.trace == "accumulating",
               TRACE_FLOOR, *fresh_traces()) / n),
           "record_is_the_real_run": same,
           "us_per_agent_step": {k: round(us[k], 4) for k in order},
           "ratio_to_minimal": {k: round(us[k] / floor, 2) for k in order}}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"2D learning step part by part: {B} agents x {A} actions x {F} features, eps-greedy eps={args.epsilon}, "
          f"{n} agent-steps, {n_episodes} episodes, best of {args.repeat}")
    print(f"  (mean trace length {out['mean_trace_length']:.1f} entries; the record is the real run's episodes: {same};"
          " per-episode rows amortised per agent-step)")
    print(f"  {'part':<48} {'us/agent-step':>13} {'x minimal':>10}")
    for k in order:
        print(f"  {k:<48} {us[k]:13.4f} {us[k] / floor:10.2f}")
    return 0
