"""``evobot-sim bench kernel``: the 2D study's learning loop, compiled (numba) vs the numpy reference.

Both loops learn the same job side by side in the same process, interleaved: ``--agents``
agents (default 5: the paper's 5 tasks as the batched ε-greedy job of one run; each agent
9 actions × 204 features) learn their own task of the paper's 2D world for
``--episodes`` episodes of at most ``--max-steps`` steps, from the same seed, without
the per-episode evaluation (timed separately by the study).  The loops are
:func:`agents.episodes.learn` (the reference) and
:func:`evobot_sim.paper2d.fast_learn.learn_compiled`.  One untimed warm-up call compiles
the kernels (or loads them from numba's disk cache).  Printed: µs per agent-step of
each, the ratio (the result on a shared machine), and whether the two episode logs are
identical.  The issue's goal is a ratio ≥ 30.

``--strategy sfql``: the agents learn task 5 with SFQL (successor features +
GPI, w by least squares, the 2D study's α, γ, λ) over four seeded random source sets
(tasks 1–4; J = 5 policies × 9 actions × 204 features × d = 12 reward features); the
loops are :func:`agents.episodes.learn` with :class:`~evobot_sim.paper2d.sfql.SFLearner`
and :func:`evobot_sim.paper2d.fast_sfql.learn_compiled_sfql`.  Its numpy reference is
~1 ms per agent-step: use fewer ``--episodes`` / ``--max-steps`` than for Q(λ).

``--strategy ppr`` (figure 5's baseline): PRQ-learning's π-reuse
(:class:`~agents.exploration.policy_reuse.PolicyReuse`, the paper's ψ = 1, ν = 0.95, τ0 = 0, Δτ = 0.05)
over a library of four seeded random weight vectors.

``--parts``: the compiled step part by part beside a minimal compiled Q(λ) step
(:mod:`evobot_sim.commands.bench_kernel_parts`).
"""

from __future__ import annotations

import json
import time

import numpy as np

from evobot_sim.commands.bench_kernel_parts import job_setting, run_parts
from evobot_sim.errors import InputError

GOAL = 30.0


def register_bench(sub) -> None:
    p = sub.add_parser("kernel", help="compiled 2D learning loop vs the numpy reference (time ratio)",
                       description=__doc__)
    p.add_argument("--agents", type=int, default=5, help="agents learning at once (default 5)")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--max-steps", type=int, default=1000)
    p.add_argument("--epsilon", type=float, default=0.3)
    p.add_argument("--strategy", choices=("epsilon_greedy", "som_advice", "ppr", "sfql"), default="epsilon_greedy")
    p.add_argument("--repeat", type=int, default=2, help="best of this many interleaved rounds")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--parts", action="store_true",
                   help="time the compiled step part by part beside a minimal Q(lambda) step (eps-greedy job)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def _sfql_job(args, engine: str):
    """The SFQL bench job (module docstring): (seconds, log)."""
    from agents.episodes import learn
    from agents.exploration.strategies import EpsilonGreedy
    from agents.sf.successor_features import SFQLAgent, SuccessorFeatures
    from evobot_sim.paper2d.fast_sfql import learn_compiled_sfql
    from evobot_sim.paper2d.nav import EndMask
    from evobot_sim.paper2d.sfql import SFGoalNav, SFLearner, reward_features, sf_config
    from evobot_sim.paper2d.config import Paper2DConfig
    from evobot_sim.paper2d.world import KinematicWorld2D

    c = Paper2DConfig()
    world = KinematicWorld2D(c.layout)
    spec = c.spec(world)
    names = world.layout.task_names
    P = np.array([world.layout.task_pattern(n) for n in names], np.float64)
    rf = reward_features(world, P)
    g = np.random.default_rng([args.seed, 18])
    S = len(P) - 1
    src = SuccessorFeatures(g.standard_normal((S, world.n_actions, spec.n_features, rf.d)),
                            np.stack([rf.weights(k) for k in range(S)]), np.arange(S), list(names[:S]), rf.names,
                            spec.fingerprint)
    agent = SFQLAgent(src, args.agents, world.n_actions, spec.n_features, rf.d, S, sf_config(c, "sfql"))
    env = SFGoalNav(world, spec, np.repeat(P[S:], args.agents, axis=0), args.agents, rf)
    loop = learn if engine == "numpy" else learn_compiled_sfql
    rng = np.random.default_rng([args.seed, 16])
    t = time.perf_counter()
    log = loop(env, SFLearner(agent, env), 0, EndMask(EpsilonGreedy(args.epsilon)), args.episodes, rng,
               max_steps=args.max_steps)
    return time.perf_counter() - t, log


def _job(args, engine: str):
    if args.strategy == "sfql":
        return _sfql_job(args, engine)
    from agents.episodes import learn
    from agents.exploration.strategies import EpsilonGreedy, SOMAdvice
    from evobot_sim.paper2d.fast_learn import learn_compiled
    from evobot_sim.paper2d.nav import EndMask
    from evobot_sim.paper2d.study import _RandomMap

    c, world, spec, P, env, learner, rng = job_setting(args)
    if args.strategy == "som_advice":
        maps = [_RandomMap(4, world.n_actions * spec.n_features, np.random.default_rng([args.seed, 5, b]))
                for b in range(args.agents)]
        strat = EndMask(SOMAdvice(maps, args.epsilon, winner="episode"))
    elif args.strategy == "ppr":
        from agents.exploration.policy_reuse import PolicyReuse

        lib = np.random.default_rng([args.seed, 6]).uniform(-1, 1, (4, world.n_actions * spec.n_features))
        strat = EndMask(PolicyReuse(lib, args.epsilon))
    else:
        strat = EndMask(EpsilonGreedy(args.epsilon))
    loop = learn if engine == "numpy" else learn_compiled
    t = time.perf_counter()
    log = loop(env, learner, 0, strat, args.episodes, rng, max_steps=args.max_steps)
    return time.perf_counter() - t, log


def run(args) -> int:
    for name in ("agents", "episodes", "max_steps", "repeat"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not 0.0 <= args.epsilon <= 1.0:
        raise InputError(f"--epsilon must lie in [0, 1], got {args.epsilon}")
    if args.parts:
        if args.strategy != "epsilon_greedy":
            raise InputError("--parts times the eps-greedy job (its advice row is SOM advice at eps = 1)")
        return run_parts(args)
    warm = type(args)(**{**vars(args), "episodes": 1, "max_steps": 5})
    _job(warm, "numba")  # compile or load the cached kernels: not timed
    best = {"numpy": np.inf, "numba": np.inf}
    logs = {}
    for _ in range(args.repeat):
        for engine in ("numpy", "numba"):
            dt, logs[engine] = _job(args, engine)
            best[engine] = min(best[engine], dt)
    a, b = logs["numpy"], logs["numba"]
    agent_steps = int(a.steps.sum())
    same = all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("steps", "returns", "advice", "random", "reached",
                                                                      "reuse"))
    us = {e: best[e] / agent_steps * 1e6 for e in best}
    ratio = best["numpy"] / best["numba"]
    out = {"agents": args.agents, "strategy": args.strategy, "epsilon": args.epsilon, "agent_steps": agent_steps,
           "us_per_agent_step": {e: round(v, 3) for e, v in us.items()}, "ratio": round(ratio, 1), "goal": GOAL,
           "logs_identical": bool(same)}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        what = "5 policies x 9 actions x 204 features x 12 SFs" if args.strategy == "sfql" else "9 actions x 204 features"
        print(f"2D learning loop, {args.agents} agents x {what}, {args.strategy} eps={args.epsilon}, "
              f"{agent_steps} agent-steps")
        print(f"  numpy reference  {us['numpy']:9.3f} us/agent-step")
        print(f"  numba kernel     {us['numba']:9.3f} us/agent-step")
        print(f"  ratio            {ratio:9.1f} x  (goal >= {GOAL:g})   episode logs identical: {same}")
    return 0
