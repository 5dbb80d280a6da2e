"""Step 3 of the robot study (Section 4.2): one target run — T1..T3 in order, each from scratch.

One job is one arm (a strategy, or ``fixed_source`` with one source) and one run index:
a fresh PyBullet world per target, a fresh learner, the arm's exploration (ε-greedy,
greedy, SOM advice of Algorithm 2 with the knowledge base it is given, TD-selected
advice, a fixed one-node knowledge base, or the planner's advice), :func:`agents.episodes.learn` for
``run_s`` simulated seconds.  The random stream is seeded by (seed, 3, strategy, run),
so a run's result depends on nothing but its arguments (not on the worker it falls on).
Under ``protocol="eval"`` the run also holds greedy evaluation episodes of the learner's
weights at fixed points of the run (:mod:`evobot_sim.studies.evaluation`); the learning is the same.
Under ``protocol="starts"`` every episode starts at a controlled path distance from the goal and
times out after ``episode_s`` (:mod:`evobot_sim.studies.controlled_starts`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from agents.exploration.advice_selection import TDSelectedAdvice
from agents.episodes import learn
from agents.exploration.strategies import EpsilonGreedy, SOMAdvice
from agents.som.knowledge_base import KnowledgeBase
from agents.qlearning.qlambda import make_learner

from evobot_sim.robot.planner import Planner
from evobot_sim.studies.controlled_starts import ControlledStarts, episode_cap, record_starts, starts_for
from evobot_sim.studies.evaluation import EvalTap, checkpoints, eval_starts, evaluate_snapshots
from evobot_sim.studies.planner_check import PlannerAdvice
from evobot_sim.studies.robot_config import ADVISED, REGISTRY, SFQL, ZERO_INIT, RobotStudyConfig, make_env
from evobot_sim.studies.transfer_controls import FixedNodes

__all__ = ["target_job"]


class _RobotTask:
    """One EvoBot env as the task environment of :func:`agents.episodes.learn` (one agent, one task)."""

    n_agents, n_actions = 1, 5

    def __init__(self, env, seed: int, starts: ControlledStarts | None = None):
        self.env, self._seed, self._info, self._starts = env, seed, None, starts
        self.rewards: list[float] = []  # every step's reward, in order (the budget windows)

    def reset(self, rng, mask):
        options = None if self._starts is None else {"start": self._starts()}
        _, self._info = self.env.reset(seed=self._seed, options=options)
        self._seed = None  # later re-placements continue the env's own seeded stream

    @property
    def info(self) -> dict:
        """The env's info dict of the current state (the planner's estimate and safe actions)."""
        return self._info

    def features(self):
        return self._info["features"][None]

    def step(self, actions):
        _, r, term, _, self._info = self.env.step(int(actions[0]))
        self.rewards.append(r)
        return np.array([[r]]), np.array([[term]])


def target_job(cfg: dict, strategy: str, run: int, kb_path: str, kb_sha: str, source: int = -1) -> dict:
    """Step 3 for one strategy and run: T1..T3 in order, each from scratch.

    ``kb_path``: the knowledge base advice consults (the unrelated one for ``unrelated_kb``;
    for ``fixed_source`` the study's ``source_weights.npz``, whose row ``source`` becomes a
    one-node knowledge base; for ``own_goal_source`` the study's ``own_goal_weights.npz``, whose
    row for each target is that target's one-node knowledge base).  Advised runs also record the winner and its cosine at every
    advised step (``trace_winner`` / ``trace_cos``, -1 / NaN elsewhere).  The SF arms
    (``sfql``, ``sfql_oracle_w``; ``kb_path``: the sources' successor features) run in
    :func:`evobot_sim.studies.robot_sfql.sfql_target_job`.
    """
    if strategy in SFQL:
        from evobot_sim.studies.robot_sfql import sfql_target_job

        return sfql_target_job(cfg, strategy, run, kb_path)
    c = RobotStudyConfig.from_dict(cfg)
    own = None
    if strategy == "fixed_source":
        with np.load(kb_path, allow_pickle=False) as z:
            kb = FixedNodes(z["weights"][source])
    elif strategy == "own_goal_source":  # one node per target: its own-goal source (own_goal_weights.npz)
        with np.load(kb_path, allow_pickle=False) as z:
            own = {str(t): FixedNodes(w) for t, w in zip(z["names"], z["weights"])}
        kb = own[c.targets[0]]
    elif strategy == "planner_advice":
        kb = FixedNodes(np.zeros((0, 1)))  # no knowledge base (0 nodes): the planner advises
    else:
        kb = KnowledgeBase.load(kb_path)  # kb_sha (and the file's content, in the job key) pins it
    n = c.steps(c.run_s)
    rng = np.random.default_rng([c.seed, 3, REGISTRY.seed_id(strategy), run])  # fixed_source: the same for every source
    T = len(c.targets)
    out = {"return": np.zeros(T), "goals": np.zeros(T, np.int64),
           "advice_share": np.zeros(T), "winner_cos": np.full(T, np.nan),
           "advice_differs_share": np.full(T, np.nan), "steps": np.zeros(T, np.int64),
           "curve": np.full((T, n), np.nan), "rewards": np.full((T, n), np.nan),
           "kb_nodes": np.zeros(T, np.int64),
           "kb_min_cos": np.full(T, np.nan)}  # som_advice_kb_update: worst stored task's best cosine after the add
    if strategy in ADVISED:
        out["trace_winner"], out["trace_cos"] = np.full((T, n), -1, np.int64), np.full((T, n), np.nan)
    evaluated = c.protocol == "eval"  # greedy evaluation episodes at fixed points of the run (evaluation.py)
    if evaluated:
        eval_at, P, S, H = checkpoints(n, c.eval_points), c.eval_points, c.eval_starts, c.steps(c.eval_horizon_s)
        out["eval_reached"], out["eval_steps"] = np.zeros((T, P, S), bool), np.zeros((T, P, S), np.int64)
        out["eval_at_s"] = np.array(eval_at, float) / c.control_hz
    cap = episode_cap(c, n)  # "starts": episodes time out after episode_s (controlled_starts.py)
    qcfg = dataclasses.replace(c.qlambda, init="zeros") if strategy in ZERO_INIT else c.qlambda
    for k, target in enumerate(c.targets):
        env = make_env(c, target, n)  # a fresh PyBullet world for every target of every run
        learner = make_learner(1, 1, env.action_space.n, env.feature_spec.n_features, qcfg, rng)
        if own is not None:
            kb = own[target]
        planner = (Planner.for_task(env.layout, target, model=env.world.model, control_hz=c.control_hz)
                   if strategy == "planner_advice" else None)
        # None but under "starts"; the planner's field to the same goal measures the starts' path lengths too
        starts = starts_for(c, env, target, k, run, field=None if planner is None else planner.field)
        task = _RobotTask(env, int(rng.integers(2**31)), starts)
        if strategy == "som_advice_td":
            explore = TDSelectedAdvice(kb, c.epsilon, gamma=c.qlambda.gamma)
        elif planner is not None:
            explore = PlannerAdvice(planner, c.epsilon, info=lambda t=task: t.info)
        elif strategy in ADVISED:
            explore = SOMAdvice(kb, c.epsilon, winner=c.winner)
        else:
            explore = EpsilonGreedy(0.0 if strategy == "greedy" else c.epsilon)
        if evaluated:
            explore = EvalTap(explore, eval_at[:-1])
        log = learn(task, learner, 0, explore, n, rng, max_steps=cap, step_budget=n, trace_agent0=strategy in ADVISED)
        if strategy in ADVISED and log.trace["step"]:
            at = np.array(log.trace["step"]) - 1
            out["trace_winner"][k, at], out["trace_cos"][k, at] = log.trace["winner"], log.trace["cosine"]
        out["rewards"][k, :len(task.rewards)] = task.rewards
        env.close()
        if evaluated:
            snaps = [*explore.snapshots, np.array(learner.weights(0)[0], dtype=float)]
            if len(snaps) != P:
                raise RuntimeError(f"{len(snaps)} weight copies for {P} evaluation points")
            eval_env = make_env(c, target, H)
            ties = np.random.default_rng([c.seed, 17, REGISTRY.seed_id(strategy), run, k])
            out["eval_reached"][k], out["eval_steps"][k] = evaluate_snapshots(eval_env, snaps,
                                                                              eval_starts(c.seed, k, S), H, ties)
            eval_env.close()
        used = log.steps[0] > 0
        record_starts(out, k, log, starts, cap, c.control_hz)
        out["return"][k] = log.returns[0, used].sum()
        out["goals"][k] = int(log.reached[0, used].sum())
        out["advice_share"][k] = log.advice[0].sum() / max(1, log.steps[0].sum())
        out["steps"][k] = int(log.steps[0].sum())
        if strategy in ADVISED:
            out["winner_cos"][k] = np.nanmean(log.winner_cos[0, used])
            # advised steps whose action differs from the agent's own greedy one
            out["advice_differs_share"][k] = log.advice_differs[0].sum() / max(1, log.advice[0].sum())
        ends = np.cumsum(log.steps[0, used])  # cumulative return at each episode end, as a step curve
        cum = np.cumsum(log.returns[0, used])
        out["curve"][k] = np.interp(np.arange(1, n + 1), ends, cum, left=np.nan)
        out["kb_nodes"][k] = kb.n_nodes
        if strategy == "som_advice_kb_update":
            kb.add_task(learner.weights(0)[0])
            if getattr(kb, "retention", None) is not None:  # does the growth rule keep every stored task?
                out["kb_min_cos"][k] = float(kb.retention.matrix[:, -1].min())
        if k == 0 and run == 0:
            out["weights_T1_run0"] = learner.weights(0)[0]
    return out
