"""Step 1 of the robot study: random driving, task discovery by adaptive clustering, sources learned off-policy.

The EvoBot drives with random actions (ε = 1) for ``explore_s`` simulated seconds at 3 Hz
(paper: 1 h); the adaptive clustering of Section 3.3 on the 3 environment bits discovers the
source tasks; their value functions are learned from that one stream by the study's source
learner (:mod:`evobot_sim.studies.transfer_controls`).  With an SF strategy in the study the successor features of every source's greedy policy are fitted to the same log
(:func:`evobot_sim.studies.robot_sfql.source_successor_features`).
"""

from __future__ import annotations

import time

import numpy as np

from agents.clustering import AdaptiveClustering
from agents.qlearning.qlambda import make_learner

from evobot_sim.studies.robot_config import SFQL, RobotStudyConfig, make_env
from evobot_sim.studies.robot_sfql import source_successor_features
from evobot_sim.studies.transfer_controls import (ExplorationLog, disc_rewards, learn_fqi, own_goal_sources,
                                                  pattern_rewards, unrelated_goals)

__all__ = ["explore_job"]


def explore_job(cfg: dict) -> dict:
    """Step 1: random driving, online clustering, all discovered tasks learned in parallel off-policy.

    The actions and every rng draw are the same whatever ``source_learner``: both learners
    see the same stream.  With the ``unrelated_kb`` control, tasks of random goals far from
    every goal of the layout are learned too, by the same learner (own rng stream).  With an
    SF strategy, the result also holds the sources' ψ (``sf_*``) and the job's wall time
    (``explore_wall_s``); with ``own_goal_source``, the targets' own-goal sources
    (``weights_own_goal``, by FQI on the log); the online learner then keeps the log too (no rng
    draw depends on it).
    """
    t0 = time.perf_counter()
    c = RobotStudyConfig.from_dict(cfg)
    n = c.steps(c.explore_s)
    env = make_env(c, None, n)
    rng = np.random.default_rng([c.seed, 1])
    _, info = env.reset(seed=int(rng.integers(2**31)))
    clusters = AdaptiveClustering(len(info["env_bits"]))
    clusters.observe(info["env_bits"])
    F, A = env.feature_spec.n_features, env.action_space.n
    learner = make_learner(1, 0, A, F, c.qlambda, rng)
    online = c.source_learner == "online"
    with_unrelated = "unrelated_kb" in c.strategies
    goals_u = (unrelated_goals(env.layout, len(env.layout.stimuli), np.random.default_rng([c.seed, 6]))
               if with_unrelated else np.zeros((0, 2)))
    learner_u = (make_learner(1, len(goals_u), A, F, c.qlambda, np.random.default_rng([c.seed, 5]))
                 if with_unrelated and online else None)
    with_sf = any(s in SFQL for s in c.strategies)
    with_own = "own_goal_source" in c.strategies
    log = None if online and not (with_sf or with_own) else ExplorationLog(F)
    patterns = np.zeros((0, len(info["env_bits"])))
    seen_at = []  # (x, y, task index) where a task's pattern was present, for the map
    phi = info["features"][None]
    if log is not None:
        log.start(phi[0])
    for _ in range(n):
        a = rng.integers(0, A, size=1)
        _, _, _, _, info = env.step(int(a[0]))
        _, is_new = clusters.observe(info["env_bits"])
        if is_new:
            tasks = clusters.tasks()
            if len(tasks) > len(patterns):  # a new non-background pattern: a new task to learn
                patterns = np.array([t.pattern for t in tasks], dtype=float)
                learner.add_tasks(len(patterns) - learner.T)
        phi_next = info["features"][None]
        bad = info["close"] or info["held"]
        if learner.T:
            r, reached = pattern_rewards(info["env_bits"], bad, patterns)
            if online:
                learner.update(phi, a, r[None], phi_next, reached[None])
            for k in np.flatnonzero(reached):
                seen_at.append((*info["pose"][:2], k))
        if learner_u is not None:
            ru, du = disc_rewards(info["estimate"][None, :2], np.array([bad]), goals_u)
            learner_u.update(phi, a, ru, phi_next, du)
        if log is not None:
            log.add(int(a[0]), info)
        phi = phi_next
    env.close()
    layout = env.layout
    out = {"patterns": patterns, "seen_at": np.array(seen_at).reshape(-1, 3), "n_clusters": clusters.n_clusters,
           "steps": n, "unrelated_goals": goals_u}
    if online:
        learner.check_finite()
        out["weights"] = learner.W[0].reshape(learner.T, A * F)  # (0, A·F) when no task was discovered
        out["weights_unrelated"] = (learner_u.W[0].reshape(len(goals_u), A * F) if learner_u is not None
                                    else np.zeros((0, A * F)))
        _with_own_goals(out, c, layout, log, A, with_own)
        return _with_sf(out, c, layout, patterns, log, t0) if with_sf else out
    _with_own_goals(out, c, layout, log, A, with_own)
    phi_log, acts, bits, bads, xy, phi_next_log = log.arrays()
    R = pattern_rewards(bits, bads, patterns)  # (N, T): every task on every transition, also before its discovery
    if len(goals_u):
        ru, du = disc_rewards(xy, bads, goals_u)
        R = np.hstack([R[0], ru]), np.hstack([R[1], du])
    W_all, fit = (learn_fqi(phi_log, acts, phi_next_log, R[0], R[1], A, c.fqi) if R[0].shape[1]
                  else (np.zeros((0, A * F)), {"seconds": 0.0}))
    out["weights"], out["weights_unrelated"] = W_all[:len(patterns)], W_all[len(patterns):]
    out["fqi_seconds"], out["fqi_iterations"] = fit["seconds"], fit.get("iterations", 0)
    return _with_sf(out, c, layout, patterns, log, t0) if with_sf else out


def _with_own_goals(out: dict, c: RobotStudyConfig, layout, log, n_actions: int, wanted: bool) -> None:
    """``out["weights_own_goal"]``: the targets' own-goal sources fitted to the log by the batch learner
    (:func:`~evobot_sim.studies.transfer_controls.own_goal_sources`, the study's FQI settings whatever the
    source learner), in a fit of their own so the sources' fit is unchanged."""
    if wanted:
        W, fit = own_goal_sources(layout, c.targets, log.arrays(), n_actions, c.fqi)
        out["weights_own_goal"], out["own_goal_fit"] = W, fit


def _with_sf(out: dict, c: RobotStudyConfig, layout, patterns, log: ExplorationLog, t0: float) -> dict:
    """``out`` plus the sources' successor features fitted to the log, and the job's wall time."""
    out["explore_wall_s"] = time.perf_counter() - t0  # driving, clustering and the sources' learning; not the ψ fit
    if len(patterns):
        out.update(source_successor_features(c, layout, patterns, out["weights"], log.arrays()))
    return out
