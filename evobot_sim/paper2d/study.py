"""The paper's 2D simulation study (Section 4.1), readable in one sitting.

1. **Discovery.** Random walkers explore the world; the adaptive clustering of Section 3.3
   runs on their 4 stimulus bits and finds the tasks (non-background clusters), in
   discovery order.  ``order="paper"`` then sorts them by the layout's ``[tasks]`` table
   (task1 … task5, the paper's own sequence, in which task 1 is learned first).
2. **Sequential learning with a knowledge base.** For every run (seed), ε and strategy,
   the tasks are learned one after another, each from scratch with linear Q(λ).  With SOM
   advice (Algorithm 2) the run's own GSOM knowledge base advises exploration and, after
   each task, the learned weights are added to it (Algorithm 2, last line; Algorithm 1 on
   {nodes} ∪ {w_T}).  The ε-greedy baseline has no knowledge base, so its tasks do not
   depend on each other: they are learned *at the same time*, as independent agents of one
   batch (same statistics, 5× fewer sequential numpy steps).
3. **Evaluation** after every episode: the greedy policy from 100 random starts for 100
   steps (the paper's protocol, batched in :meth:`KinematicWorld2D.evaluate_greedy`).

Strategies (:data:`evobot_sim.paper2d.config.REGISTRY`; the paper's two first, then the controls that
the paper left out, appended so the first two keep their seeds and numbers):

``epsilon_greedy``, ``som_advice``
    the paper's baseline and Algorithm 2.
``greedy``
    ε = 0 with uniform-[0, 1) initial weights: the optimistic initial estimates make a
    purely greedy learner explore on its own.  No knowledge base, batched like ε-greedy;
    ε does not enter, so it is one job whatever ε (figure 4 shows it at every ε).
``epsilon_greedy_zero``, ``som_advice_zero``
    zero-initialised weights (``QLambdaConfig.init="zeros"``).  A zero target vector has
    cosine 0 (Eq. 1, :mod:`agents.similarity`) to every node: the winner is then a tie
    over all nodes, broken uniformly at random with the learning stream
    (:class:`agents.exploration.strategies.ZeroTieSOMAdvice`; the same rule as greedy ties).  This happens at the start of
    each task's first episode; the weights are non-zero after the first −10 step.  The
    first task's advice still comes from the random initial 2x2 map.
``som_advice_unrelated``
    the unrelated-knowledge control: SOM advice on ``control_target`` (task 5) from a
    knowledge base built only from ``unrelated_sources`` (tasks 2 and 3): the same
    sequence restricted to those tasks, sources first, then the target; the other tasks
    are not learned (their arrays stay NaN/0).
``sfql``, ``sfql_oracle_w``, ``sfql_frozen``
    the peer: successor features + GPI (Barreto et al. 2017), each run's sources
    its own earlier tasks; w fitted online, or the true w, or fitted with the sources frozen
    (no SFQL refinement) (:mod:`evobot_sim.paper2d.sfql`;
    ``engine="numba"`` runs its compiled loop, :mod:`evobot_sim.paper2d.fast_sfql`).

One *job* = one strategy × one ε × a chunk of runs, batched into one numpy computation;
jobs run on a process pool (or Ray) and are cached on disk, so a killed study resumes.
All hyperparameters are in :class:`evobot_sim.paper2d.config.Paper2DConfig`, printed into the JSON summary.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from pathlib import Path

import numpy as np

from agents.clustering import AdaptiveClustering
from agents.episodes import learn
from agents.exploration.strategies import EpsilonGreedy, SOMAdvice, ZeroTieSOMAdvice
from agents.som.retentive import GrowthRule
from agents.som.knowledge_base import KnowledgeBase
from agents.qlearning.qlambda import DivergenceError, ParallelQLambda
from arena.layout import load_layout

from evobot_sim.paper2d import sfql
from evobot_sim.paper2d.config import BATCHED, EPS_FREE, LOGGED, REGISTRY, STRATEGIES, ZERO_INIT, Paper2DConfig
from evobot_sim.paper2d.sfql import SF_STRATEGIES
from evobot_sim.paper2d.world import KinematicWorld2D
from evobot_sim.paper2d.nav import BatchedEvaluation, EndMask, GoalNav
from evobot_sim.runner import Job, report_progress, run_jobs
from evobot_sim import results
from evobot_sim.paper2d import report as report2d

__all__ = ["discover_tasks", "exploration_for", "learn_batch", "merge_results", "run_paper2d", "run_sequences",
           "sequence_jobs"]

def discover_tasks(cfg: Paper2DConfig) -> tuple[list[tuple[int, ...]], list[str]]:
    """Step 1: random walkers + adaptive clustering (Section 3.3) → task patterns and names.

    Returns the patterns in learning order (discovery order, or the layout's table order
    with ``cfg.order == "paper"``) and, for each, the paper's task name from the layout's
    task table (or "new<k>" for a pattern the layout does not name).
    """
    world = KinematicWorld2D(cfg.layout)
    rng = np.random.default_rng([cfg.seed, 7])
    clusters = AdaptiveClustering(world.n_stimuli)
    pos = world.random_free_positions(rng, cfg.explore_walkers)
    for _ in range(cfg.explore_steps):
        pos, _ = world.step(pos, rng.integers(0, world.n_actions, size=len(pos)))
        clusters.observe_many(world.env_bits(pos))
    patterns = [tuple(int(v) for v in t.pattern) for t in clusters.tasks()]
    table = list(world.layout.task_names)
    named = {tuple(int(v) for v in world.layout.task_pattern(n)): n for n in table}
    names = [named.get(p, f"new{i + 1}") for i, p in enumerate(patterns)]
    if cfg.order == "paper":
        rank = [table.index(n) if n in table else len(table) + i for i, n in enumerate(names)]
        perm = np.argsort(rank, kind="stable")
        patterns, names = [patterns[i] for i in perm], [names[i] for i in perm]
    return patterns, names


class _RandomMap:
    """The untrained initial map: ``n`` nodes uniform in [0, 1) (GSOM_add_new.m), as a knowledge source."""

    def __init__(self, n: int, dim: int, rng: np.random.Generator):
        self.nodes = rng.random((n, dim))
        self.node_norms = np.sqrt((self.nodes**2).sum(axis=1))


def eps_code(eps: float) -> int:
    """ε as an integer for seeds (per mille)."""
    return int(round(eps * 1000))


class DeferredEvaluation(BatchedEvaluation):
    """The paper's per-episode greedy evaluation, batched over many finished episodes (:class:`BatchedEvaluation`).

    One :meth:`KinematicWorld2D.evaluate_greedy` call is 100 numpy steps whatever the number
    of weight matrices it rolls out: measured 8.9 ms per evaluation one at a time vs 2.7 ms
    in batches of 128 (rollouts that never reach the goal; learned policies stop earlier).
    (The evaluation rng is then drawn in a different order than with immediate
    evaluation: same distribution, different numbers.)
    """

    def _evaluate(self, W: np.ndarray, targets: np.ndarray) -> np.ndarray:
        evaluate = self.world.evaluate_greedy
        if self.c.engine == "numba" and not len(self.world.box_lo):  # the same numbers, compiled
            from evobot_sim.paper2d.greedy_rollouts import evaluate_greedy_compiled

            evaluate = functools.partial(evaluate_greedy_compiled, self.world)
        return evaluate(W, self.spec, targets, self.rng, self.c.eval_starts, self.c.eval_horizon)


def exploration_for(strategy: str, epsilon: float, sources=(), winner: str = "episode"):
    """The exploration strategy of a Q-learning ``strategy`` name (not SFQL's): ε-greedy / greedy, or SOM advice."""
    if strategy in BATCHED:
        return EpsilonGreedy(0.0 if strategy == "greedy" else epsilon)
    advice = ZeroTieSOMAdvice if strategy == "som_advice_zero" else SOMAdvice
    return advice(sources, epsilon, winner=winner)


def learn_batch(c: Paper2DConfig, world, spec, targets: np.ndarray, strategy, rng, eval_rng, trace: bool = False):
    """Learn each agent's own target pattern (rows of ``targets``) from scratch: (learner, log).

    ``log.initial_abs_max`` (B,) is each agent's largest |initial weight| (0 for ``init="zeros"``).
    """
    B = len(targets)
    learner = ParallelQLambda(B, 1, world.n_actions, spec.n_features, c.qlambda, rng)
    initial_abs_max = np.abs(learner.W).reshape(B, -1).max(axis=1)
    env = GoalNav(world, spec, targets, B, per_agent=True)
    rec = EndMask(strategy)
    evaluate = DeferredEvaluation(c, world, spec, targets, eval_rng, rec)
    loop = learn
    if c.engine == "numba":  # the compiled loop where it has a kernel; the reference elsewhere
        from evobot_sim.paper2d import fast_learn

        if fast_learn.compilable_strategy(strategy) is not None:
            loop = fast_learn.learn_compiled
    log = loop(env, learner, 0, rec, c.episodes, rng, max_steps=c.max_steps, evaluate=evaluate, trace_agent0=trace,
               progress=report_progress)
    learner.check_finite()
    log.evaluation = evaluate.flush()
    log.initial_abs_max = initial_abs_max
    return learner, log


def _sequence_job(cfg: dict, patterns: list, strategy: str, epsilon: float, runs: list[int]) -> dict:
    """Steps 2–3 for one strategy, one ε and a batch of runs: per-task, per-run, per-episode arrays."""
    c = Paper2DConfig.from_dict(cfg)
    if strategy in ZERO_INIT:
        c = dataclasses.replace(c, qlambda=dataclasses.replace(c.qlambda, init="zeros"))
    world = KinematicWorld2D(c.layout)
    spec = c.spec(world)
    P = np.asarray(patterns, dtype=np.float64)
    R, K, A, F = len(runs), len(P), world.n_actions, spec.n_features
    ec = eps_code(epsilon)
    rng = np.random.default_rng([c.seed, REGISTRY.seed_id(strategy), ec, *runs])
    eval_rng = np.random.default_rng([c.seed, 99, ec, *runs])
    out = {k: np.zeros((K, R, c.episodes)) for k in LOGGED}
    out["kb_nodes"] = np.zeros((K, R), np.int64)
    out["task_weights_run0"] = np.zeros((K, A * F))
    out["diverged"] = np.zeros((K, 1), np.int64)  # (task, job): merged over jobs along axis 1
    out["initial_abs_max"] = np.full((K, R), np.nan)  # largest |initial weight| per task and run

    def store(ks, log, shape):
        for name in LOGGED:
            out[name][ks] = getattr(log, name).reshape(shape)
        out["initial_abs_max"][ks] = log.initial_abs_max.reshape(shape[:-1])

    def diverged(ks):
        out["diverged"][ks, 0] = 1
        for name in ("evaluation", "returns", "winner_cos"):
            out[name][ks] = np.nan

    if strategy in SF_STRATEGIES:  # successor features + GPI, its own sequential loop
        return sfql.sequence_job(c, patterns, strategy, epsilon, out, _names_of(c, patterns), rng, eval_rng, LOGGED)
    if strategy in BATCHED:  # no knowledge base: all K tasks at once, agent (k, r)
        explore = exploration_for(strategy, epsilon)
        try:
            learner, log = learn_batch(c, world, spec, np.repeat(P, R, axis=0), explore, rng, eval_rng)
        except DivergenceError:
            diverged(slice(None))
            return out
        store(slice(None), log, (K, R, c.episodes))
        out["task_weights_run0"] = learner.weights(0)[::R].reshape(K, A * F).copy()
        return out

    kbs = [KnowledgeBase(A, F, spec.fingerprint, c.gsom, seed=int(np.random.SeedSequence([c.seed, ec, r]).generate_state(1)[0]),
                         rule=GrowthRule(c.kb_rule, c.kb_rho)) for r in runs]
    # Before the first task the knowledge base is empty.  The authors' code advises the
    # first task from the randomly initialised 2x2 map (main_multiobj_SOM.m); so do we.
    first_maps = [_RandomMap(c.gsom.initial_nodes, A * F, np.random.default_rng([c.seed, 5, r])) for r in runs]
    names = _names_of(c, patterns)
    order = list(range(K))
    if strategy == "som_advice_unrelated":  # sources first, then the target; the other tasks are skipped
        missing = [n for n in (*c.unrelated_sources, c.control_target) if n not in names]
        if missing:
            raise ValueError(f"som_advice_unrelated: tasks {missing} are not among the learned tasks {names}")
        order = [k for k in range(K) if names[k] in c.unrelated_sources] + [names.index(c.control_target)]
        for name in ("evaluation", "returns", "winner_cos"):
            out[name][:] = np.nan
    out["task_weights"] = np.full((K, R, A * F), np.nan)  # every run's learned weights (controls report)
    for k in order:
        sources = [m if kb.is_empty else kb for kb, m in zip(kbs, first_maps)]
        if names[k] == c.control_target:  # the knowledge that advised the target, per run (NaN-padded)
            n_max = max(len(s.nodes) for s in sources)
            out["target_kb"] = np.full((n_max, R, A * F), np.nan)
            for b, s in enumerate(sources):
                out["target_kb"][: len(s.nodes), b] = s.nodes
            out["target_kb_tasks"] = np.array([[kb.n_tasks for kb in kbs]], np.int64)
        explore = exploration_for(strategy, epsilon, sources, c.winner)
        trace = bool(c.trace_task) and names[k] == c.trace_task
        try:
            learner, log = learn_batch(c, world, spec, np.repeat(P[k:k + 1], R, axis=0), explore, rng, eval_rng, trace)
        except DivergenceError:  # the whole batch's task k is reported as diverged, nothing stored
            diverged(k)
            out["kb_nodes"][k] = [kb.n_nodes for kb in kbs]
            continue
        store(k, log, (R, c.episodes))
        if trace:
            for key, v in log.trace.items():
                out[f"trace_{key}"] = np.asarray(v)
        out["task_weights_run0"][k] = learner.weights(0)[0].ravel()
        out["task_weights"][k] = learner.weights(0).reshape(R, A * F)
        for b, kb in enumerate(kbs):
            kb.add_task(learner.weights(0)[b])
        out["kb_nodes"][k] = [kb.n_nodes for kb in kbs]
    out["final_nodes_run0"] = kbs[0].nodes.copy()
    return out


def _names_of(c: Paper2DConfig, patterns) -> list[str]:
    L = load_layout(c.layout)
    named = {tuple(int(v) for v in L.task_pattern(n)): n for n in L.task_names}
    return [named.get(tuple(p), f"new{i + 1}") for i, p in enumerate(patterns)]


def sequence_jobs(cfg: Paper2DConfig, patterns) -> list[Job]:
    """The study's jobs, longest (largest ε) first so two workers finish together."""
    chunks = [list(range(i, min(i + cfg.runs_per_job, cfg.runs))) for i in range(0, cfg.runs, cfg.runs_per_job)]
    # a job's config is normalised to what the job uses (its own ε, its runs; the trace only
    # for SOM jobs), so figures sharing a folder share their common jobs (the sweep's ε = 0.3
    # jobs are figure 2's)
    def own(e, s, ch):
        return dataclasses.replace(cfg, epsilon=float(e), epsilons=(), strategies=STRATEGIES, runs=len(ch),
                                   runs_per_job=len(ch), trace_task=cfg.trace_task if s == "som_advice" else "").to_dict()

    jobs, seen = [], set()
    for e in sorted(cfg.eps_list, reverse=True):
        for s in cfg.strategies:
            e_job = 0.0 if s in EPS_FREE else float(e)  # the greedy control: one job for every ε
            for ch in chunks:
                if (s, e_job, ch[0]) not in seen:
                    seen.add((s, e_job, ch[0]))
                    n_tasks = len(cfg.unrelated_sources) + 1 if s == "som_advice_unrelated" else len(patterns)
                    jobs.append(Job(_sequence_job, {"cfg": own(e_job, s, ch), "patterns": [list(p) for p in patterns],
                                                    "strategy": s, "epsilon": e_job, "runs": ch}, f"{s}:eps={e_job}:{ch[0]}",
                                    units=n_tasks * len(ch) * cfg.episodes))  # episodes, reported by learn()
    return jobs


#: per-run arrays whose first axis is ragged over jobs (NaN-padded to the longest before merging)
_RAGGED = ("target_kb",)


def merge_results(cfg: Paper2DConfig, jobs: list[Job], results: list[dict]) -> dict:
    """``merged[strategy][ε]``: the jobs' results of each strategy and ε, concatenated over runs (axis 1)."""
    merged: dict = {}
    for s in cfg.strategies:
        merged[s] = {}
        for e in cfg.eps_list:
            e_job = 0.0 if s in EPS_FREE else e
            parts = [r for j, r in zip(jobs, results) if j.kwargs["strategy"] == s and j.kwargs["epsilon"] == e_job]
            first = {"final_nodes_run0", "task_weights_run0"} | {k for k in parts[0] if k.startswith("trace_")}
            for k in _RAGGED:
                if k in parts[0]:
                    n = max(p[k].shape[0] for p in parts)
                    for p in parts:
                        pad = np.full((n - p[k].shape[0], *p[k].shape[1:]), np.nan)
                        p[k] = np.concatenate([p[k], pad])
            m = {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0] if k not in first}
            m.update({k: parts[0][k] for k in first if k in parts[0]})
            merged[s][e] = m
    return merged


def run_sequences(cfg: Paper2DConfig, out_dir: str | Path, workers: int = 2, progress: bool = True,
                  backend: str = "process") -> tuple[list, list[str], dict]:
    """Discovery + every job; returns (patterns, names, merged) with ``merged[strategy][ε][name]``.

    Per-episode arrays have shape (K, runs, episodes); ``kb_nodes`` (K, runs).
    """
    load_layout(cfg.layout)  # a bad layout fails here, before any work
    patterns, names = discover_tasks(cfg)
    jobs = sequence_jobs(cfg, patterns)
    results = run_jobs(jobs, out_dir, workers=workers, progress=progress, desc="paper2d runs", backend=backend,
                       unit="episodes")
    return patterns, names, merge_results(cfg, jobs, results)


def run_paper2d(cfg: Paper2DConfig, out_dir: str | Path, workers: int = 2, progress: bool = True,
                backend: str = "process") -> dict:
    """Run the study at ``cfg.epsilon``; write CSVs, figures and ``summary.json`` into ``out_dir``; return the summary."""

    t0 = time.perf_counter()
    out = Path(out_dir)
    cfg = dataclasses.replace(cfg, epsilons=())
    patterns, names, merged = run_sequences(cfg, out, workers, progress, backend)
    single = {s: merged[s][cfg.epsilon] for s in merged}
    summary = report2d.write_report(cfg, out, patterns, names, single)
    summary["wall_time_s"] = round(time.perf_counter() - t0, 2)
    summary["workers"] = workers
    summary["backend"] = backend
    results.write_summary(out, summary)
    return summary
