"""The compiled 2D loop (paper2d.fast_learn, world_kernel) against the numpy reference, on small seeded jobs.

What must be identical and what may not (agents/qlearning/kernels.py explains why):

* the world step, the features and the greedy evaluation: bit-identical, and the generator
  left in the same state;
* PPR's π-reuse (a fixed library, no knowledge base trained on learned weights): every logged
  array identical, on its own batch, on figure 5's target job and on the PPR golden;
* every Q-learning strategy, with or without a knowledge base: every logged per-episode
  array and every learned weight identical.  Since 2026-12-24 the reference sums Q(s, ·) in
  the kernel's order (agents.qlearning.dense.active_sum) instead of by a BLAS matmul; before,
  the two sums could differ in the last bit, a GSOM trained on such weights could pick
  another winner, and the SOM strategies were identical only on their first task.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.exploration.strategies import EpsilonGreedy, SOMAdvice, ZeroTieSOMAdvice
from agents.som.gsom import GSOMConfig
from agents.exploration.policy_reuse import PolicyReuse
from agents.qlearning.qlambda import DivergenceError, ParallelQLambda, QLambdaConfig
from evobot_sim.paper2d.fast_learn import compilable_strategy, learn_compiled
from evobot_sim.paper2d.nav import EndMask, GoalNav
from evobot_sim.paper2d.config import BATCHED, LOGGED, STRATEGIES, Paper2DConfig
from evobot_sim.paper2d.study import _sequence_job, discover_tasks
from evobot_sim.paper2d.world import KinematicWorld2D
from evobot_sim.paper2d.greedy_rollouts import evaluate_greedy_compiled
from evobot_sim.paper2d.world_kernel import WorldArrays, active_features, world_step

#: small and seeded; a 20-iteration GSOM keeps the knowledge-base training (not under test) cheap
TINY = Paper2DConfig(runs=2, runs_per_job=2, episodes=3, max_steps=120, eval_starts=5, eval_horizon=20, order="paper",
                     epsilon=0.5, gsom=GSOMConfig(n_iter=20))


@pytest.fixture(scope="module")
def world():
    return KinematicWorld2D("paper2d")


def test_world_step_and_features_are_the_references(world):
    spec = TINY.spec(world)
    P = np.array([world.layout.task_pattern(n) for n in world.layout.task_names])
    env = GoalNav(world, spec, P, 5, per_agent=True)
    env.reset(np.random.default_rng(1), np.ones(5, bool))
    wa = WorldArrays(env)
    pos, bits = env.pos.copy(), env.bits.copy()
    g = np.random.default_rng(2)
    act = np.zeros(wa.max_active, np.int64)
    for _ in range(300):
        a = g.integers(0, 9, size=5)
        rew, reached = env.step(a)
        phi = env.features()
        for b in range(5):
            r, hit, _ = world_step(pos, bits, b, a[b], wa.moves, wa.free_lo, wa.free_hi, wa.centers, wa.radii, wa.req,
                                   wa.n_req, wa.rewards)
            assert (r, hit) == (rew[b, 0], reached[b, 0])
            n = active_features(pos, bits, b, wa.low, wa.scale, wa.top, wa.offset, wa.onehot, wa.n_env, act)
            np.testing.assert_array_equal(act[:n], np.flatnonzero(phi[b]))
        np.testing.assert_array_equal(pos, env.pos)
        np.testing.assert_array_equal(bits, env.bits)


@pytest.mark.parametrize("kind", ["random", "zeros"])
def test_compiled_evaluation_is_the_references(world, kind):
    spec = TINY.spec(world)
    g = np.random.default_rng(3)
    W = np.zeros((6, 9, spec.n_features)) if kind == "zeros" else g.random((6, 9, spec.n_features)) * 10 - 5
    W[1, :, 30:60] = 7.0  # ties between actions in part of the world
    P = np.array([world.layout.task_pattern(world.layout.task_names[i % 5]) for i in range(6)])
    r1, r2 = np.random.default_rng(7), np.random.default_rng(7)
    np.testing.assert_array_equal(evaluate_greedy_compiled(world, W, spec, P, r2, 20, 40),
                                  world.evaluate_greedy(W, spec, P, r1, 20, 40))
    assert r1.random() == r2.random()


@pytest.fixture(scope="module")
def both_engines():
    patterns, names = discover_tasks(TINY)
    out = {}
    for s in STRATEGIES:
        for engine in ("numpy", "numba"):
            c = dataclasses.replace(TINY, engine=engine)
            e = 0.0 if s == "greedy" else TINY.epsilon
            out[s, engine] = _sequence_job(c.to_dict(), [list(p) for p in patterns], s, e, [0, 1])
    return names, out


@pytest.mark.parametrize("strategy", BATCHED)
def test_strategies_without_a_knowledge_base_log_identically(both_engines, strategy):
    _, out = both_engines
    a, b = out[strategy, "numpy"], out[strategy, "numba"]
    for k in LOGGED:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_array_equal(a["task_weights_run0"], b["task_weights_run0"])
    assert a["steps"].sum() > 0 and (a["random"].sum() > 0) == (strategy != "greedy")


@pytest.mark.parametrize("strategy", ["som_advice", "som_advice_zero", "som_advice_unrelated"])
def test_som_strategies_identical_on_both_paths(both_engines, strategy):
    """Every task, the advised ones after the first included: the knowledge bases are the same."""
    names, out = both_engines
    a, b = out[strategy, "numpy"], out[strategy, "numba"]
    order = [names.index(n) for n in ("task2", "task3", "task5")] if strategy == "som_advice_unrelated" else range(5)
    for k in LOGGED:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_array_equal(a["task_weights"], b["task_weights"])
    later = list(order)[1:]
    assert a["advice"][later].sum() > 0 and np.isfinite(a["winner_cos"][later]).any()  # knowledge-base advice ran


def test_what_has_no_kernel_stays_on_the_reference():
    assert compilable_strategy(EndMask(EpsilonGreedy(0.1))) == 0
    assert compilable_strategy(EndMask(SOMAdvice([], 0.1, winner="episode"))) == 1
    assert compilable_strategy(EndMask(ZeroTieSOMAdvice([], 0.1, winner="episode"))) == 1  # the zero-init control
    assert compilable_strategy(ZeroTieSOMAdvice([], 0.1, winner="step")) is None
    assert compilable_strategy(SOMAdvice([], 0.1, winner="step")) is None  # Algorithm 2 as printed: per-step winner
    assert compilable_strategy(EndMask(PolicyReuse(np.zeros((2, 9, 4)), 0.1))) == 2  # PPR's π-reuse (figure 5)


@pytest.fixture(scope="module")
def ppr_both_engines():
    """Figure 5's target job of PPR on both paths, from one small library (tasks 1-4, 6 episodes each)."""
    from evobot_sim.paper2d.ppr import PPRConfig, _sources_job, _target_job

    lib = _sources_job(PPRConfig(study=TINY, source_episodes=6).to_dict())["weights"].tolist()
    out = {}
    for engine in ("numpy", "numba"):
        p = PPRConfig(study=dataclasses.replace(TINY, engine=engine, runs=4, episodes=8, max_steps=200),
                      source_episodes=6)
        out[engine] = _target_job(p.to_dict(), lib, "ppr")
    return out


def test_ppr_logs_identically_on_both_paths(ppr_both_engines):
    a, b = ppr_both_engines["numpy"], ppr_both_engines["numba"]
    for k in ("evaluation", "steps", "reuse", "random", "returns", "reached", "advice"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert a["reuse"].sum() > 0 and a["random"].sum() > 0 and a["advice"].sum() == 0


@pytest.mark.parametrize("n_policies", [0, 3])
def test_ppr_loop_is_the_references_with_and_without_a_library(world, n_policies):
    """learn_compiled vs agents.episodes.learn on one PPR batch: an empty library is ε-greedy with
    PPR's extra draws; random library policies are reused (ψ = 1 at each episode start)."""
    from agents.episodes import learn

    spec = TINY.spec(world)
    P = np.stack([world.layout.task_pattern(n) for n in ("task5", "task4", "task5")])
    lib = np.random.default_rng(7).uniform(-1, 1, (n_policies, 9 * spec.n_features))
    logs, weights = {}, {}
    for loop in ("reference", "compiled"):
        rng = np.random.default_rng(3)
        learner = ParallelQLambda(3, 1, 9, spec.n_features, QLambdaConfig(cut_traces=True), rng)
        env = GoalNav(world, spec, P, 3, per_agent=True)
        fn = learn_compiled if loop == "compiled" else learn
        logs[loop] = fn(env, learner, 0, EndMask(PolicyReuse(lib, 0.3)), 6, rng, max_steps=150)
        weights[loop] = learner.W.copy()
    for k in ("steps", "returns", "discounted", "reuse", "random", "reached"):
        np.testing.assert_array_equal(getattr(logs["reference"], k), getattr(logs["compiled"], k), err_msg=k)
    np.testing.assert_array_equal(weights["reference"], weights["compiled"])
    assert (logs["reference"].reuse.sum() > 0) == (n_policies > 0)


def test_kernel_path_reproduces_the_ppr_golden():
    """tests/golden/ppr_task5.csv (written by the reference) from the compiled path, every strategy, every cell."""
    from evobot_sim import goldens

    header, rows = goldens._read(goldens.default_dir() / "ppr_task5.csv")
    got_header, got = goldens.ppr_curves(engine="numba")
    assert got_header == header
    assert [[str(x) for x in r] for r in got] == rows


def test_every_q_strategy_of_the_study_runs_compiled():
    """Under engine="numba" each Q-learning strategy of the study (controls included) takes the kernel:
    a strategy that silently fell back to the reference would run ~50x slower at the paper's scale."""
    from evobot_sim.paper2d.study import SF_STRATEGIES, exploration_for

    for s in STRATEGIES:
        if s not in SF_STRATEGIES:
            assert compilable_strategy(EndMask(exploration_for(s, 0.3, [], Paper2DConfig().winner))) is not None, s


def test_compiled_loop_raises_divergence_where_the_reference_does(world):
    spec = TINY.spec(world)
    cfg = QLambdaConfig(cut_traces=True, max_abs_value=1e-3)  # uniform initial weights exceed it at once
    P = np.repeat(world.layout.task_pattern("task1")[None], 2, axis=0)
    for loop in ("reference", "compiled"):
        rng = np.random.default_rng(0)
        learner = ParallelQLambda(2, 1, 9, spec.n_features, cfg, rng)
        env = GoalNav(world, spec, P, 2)
        with pytest.raises(DivergenceError):
            if loop == "compiled":
                learn_compiled(env, learner, 0, EndMask(EpsilonGreedy(0.1)), 2, rng, max_steps=10)
            else:
                from agents.episodes import learn

                learn(env, learner, 0, EndMask(EpsilonGreedy(0.1)), 2, rng, max_steps=10)


def test_engine_is_checked_and_keyed():
    with pytest.raises(ValueError, match="engine"):
        Paper2DConfig(engine="fortran")
    assert Paper2DConfig(engine="numba").to_dict() != Paper2DConfig().to_dict()  # cache keys differ


def test_kernel_path_reproduces_the_reference_goldens():
    """tests/golden/sequence_returns.csv (written by the reference) from the compiled path, every cell."""
    from evobot_sim import goldens
    from evobot_sim.paper2d.study import sequence_jobs

    header, rows = goldens._read(goldens.default_dir() / "sequence_returns.csv")
    c = dataclasses.replace(goldens.GOLDEN_STUDY, engine="numba")
    patterns, names = discover_tasks(c)
    want = {tuple(r[:4]): r[4:] for r in rows}
    got = {}
    for s, pats in (("epsilon_greedy", patterns), ("som_advice", patterns)):
        job = next(j for j in sequence_jobs(dataclasses.replace(c, strategies=(s,)), pats))
        m = job.fn(**job.kwargs)
        for k in range(len(pats)):
            for r in range(c.runs):
                for e in range(c.episodes):
                    got[(s, names[k], str(r), str(e + 1))] = [str(int(m["steps"][k, r, e])), goldens._f(m["returns"][k, r, e]),
                                                              goldens._f(m["evaluation"][k, r, e])]
    assert set(got) == set(want)
    problems = goldens.compare((header, [list(k) + want[k] for k in sorted(want)]),
                               (header, [list(k) + got[k] for k in sorted(got)]))
    assert not problems, "\n".join(problems[:10])


def test_bench_kernel_runs_both_loops_side_by_side(capsys):
    """The benchmark (no speed asserted): both loops on the same seeded job, logs compared."""
    import json

    from evobot_sim.cli import main

    assert main(["bench", "kernel", "--episodes", "2", "--max-steps", "40", "--repeat", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["logs_identical"] is True and out["agent_steps"] > 0
    assert set(out["us_per_agent_step"]) == {"numpy", "numba"} and out["ratio"] > 0
    assert main(["bench", "kernel", "--strategy", "ppr", "--episodes", "2", "--max-steps", "40", "--repeat", "1",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["strategy"] == "ppr" and out["logs_identical"] is True
    assert main(["bench", "kernel", "--agents", "0"]) == 2
    assert "--agents" in capsys.readouterr().err
