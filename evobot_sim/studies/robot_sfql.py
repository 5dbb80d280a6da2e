"""SFQL (successor features + GPI, Barreto et al. 2017) as a strategy of the robot study.

The agent is :class:`agents.sf.successor_features.SFQLAgent`, driven by
:func:`agents.episodes.learn` like every other arm of step 3 (:mod:`evobot_sim.studies.target_runs`
dispatches here).  What is robot-specific:

Reward features (Eq. 2)
    :func:`reward_features`: one goal indicator per discovered source pattern (the
    clustering's patterns, tested on the stimulus bits as :func:`~evobot_sim.studies.transfer_controls.pattern_rewards`
    does) *and* per target goal (the env's own test: the EKF estimate within the goal's
    10 cm disc), the event "close or held", the goal × event products and the constant.
    Every task of the study — each source and T1–T3 — then has r = φ·w exactly
    (+100 goal / −100 close or held / −10 a step; ``tests/test_robot_sfql.py`` drives the
    real robot and checks it).  The bits the features see: the 3 stimulus bits followed by
    one bit per target goal (:func:`goal_bits`).
Source successor features (Eq. 3–4), learned in step 1 from the exploration log
    :func:`source_successor_features`: ψ_j of each source's *frozen greedy* policy
    π_j(s) = argmax_a Q_j(s, a) (Q_j: the weights the study's source learner produced, online
    Q(λ) or FQI), by :func:`agents.sf.fitted.fitted_sf_evaluation` on the logged random-behaviour
    stream, at the *target* learner's γ (GPI compares values of one task, so every ψ must
    share the target's discount; with the default fqi γ = 0.9 it is also the sources' own).
    ψ_j ends only at π_j's own goal (the documented choice of :mod:`agents.sf.successor_features`).
    The exploration job returns them only when an SF strategy is in the study; the online
    learner then also keeps the log it otherwise does not need (same actions, same rng).
The target arms (:func:`sfql_target_job`)
    ``sfql``: an :class:`~agents.sf.successor_features.SFQLAgent` with the sources' ψ, the
    target's own ψ learned online (Watkins Q(λ)-style traces at the study's α, γ, λ: :func:`sf_config`,
    the 2D study's settings), w by ridge least squares on the
    observed rewards, SFQL proper (the GPI-chosen source refined on target transitions);
    ε-greedy around the GPI policy with the study's ε.  ``sfql_oracle_w``: the same with the
    target's true w (zero-shot transfer); ``sfql_frozen``: ``sfql`` with the sources frozen
    (GPI over the fixed source ψ and the target's own, no refinement).  Budget, seeds and outputs are the other arms':
    ``run_s`` per target, rng (seed, 3, the arm's seed id in :data:`~evobot_sim.studies.robot_config.REGISTRY`, run), a fresh world per target.
    ``advice_share`` is the share of steps whose GPI maximum was won by a *source* policy
    (SFQL's analogue of an advised step); ``winner_cos`` is NaN (no SOM).
    ``gpi_advice``: the target learned as by SOM advice (the study's Q(λ) learner, the same
    draws), its ε-advice the GPI action over the sources' ψ under the target's w fitted
    online (:class:`agents.exploration.gpi_advice.GPIAdvice`): SOM advice's control with GPI's choice of
    source, per state and informed by the target's observed rewards.  ``advice_share`` is
    its advised share; ``advised_by`` (T, J) counts the advised steps each source won.

What the report says of the SF arms (the jump-start, their differences, the ψ fit's time) is
:mod:`evobot_sim.studies.sfql_verdicts`.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from agents.sf.fitted import fitted_sf_evaluation, greedy_next_actions
from agents.episodes import learn
from agents.exploration.strategies import EpsilonGreedy
from agents.exploration.gpi_advice import GPIAdvice
from agents.qlearning.qlambda import make_learner
from agents.sf.learner import SFLearner
from agents.sf.learner import sf_config as _sf_config
from agents.sf.reward_features import RewardFeatures
from agents.sf.successor_features import SFConfig, SFQLAgent, SuccessorFeatures
from agents.sf.sf_file import load_successor_features, sf_file_bytes

from evobot_sim.results import Blob
from evobot_sim.robot.reward import reward_features as robot_reward_features
from evobot_sim.studies.controlled_starts import ControlledStarts, episode_cap, record_starts, starts_for
from evobot_sim.studies.robot_config import REGISTRY, RobotStudyConfig, make_env

__all__ = ["goal_bits", "reward_features", "source_successor_features", "source_sf_file", "sfql_target_job"]


def _goals(layout, targets) -> tuple[np.ndarray, np.ndarray]:
    g = [layout.goal(t) for t in targets]
    return np.array([c.center for c in g], float).reshape(-1, 2), np.array([c.radius for c in g], float)


def goal_bits(layout, targets, xy) -> np.ndarray:
    """(N, G) 0/1: the estimate ``xy`` (N, 2) lies in target goal g's closed disc (the env's ``_goal_test``)."""
    centres, radii = _goals(layout, targets)
    xy = np.atleast_2d(np.asarray(xy, float))
    dx, dy = xy[:, None, 0] - centres[None, :, 0], xy[:, None, 1] - centres[None, :, 1]
    return (dx * dx + dy * dy <= radii * radii).astype(float)


def reward_features(patterns, n_targets: int) -> RewardFeatures:
    """φ of the robot: the source patterns over the stimulus bits, then one bit per target goal; "bad" = close or held."""
    P = np.asarray(patterns, float).reshape(len(patterns), -1)
    ext = np.zeros((len(P) + n_targets, P.shape[1] + n_targets))
    ext[:len(P), :P.shape[1]] = P
    ext[len(P):, P.shape[1]:] = np.eye(n_targets)
    return robot_reward_features(ext)


def cumulants(rf: RewardFeatures, layout, targets, bits, xy, bad) -> np.ndarray:
    """φ(s, a, s′) (N, d) of transitions ending with stimulus ``bits`` (N, S), estimate ``xy`` (N, 2), ``bad`` (N,)."""
    bits = np.atleast_2d(np.asarray(bits, float))
    return rf(np.hstack([bits, goal_bits(layout, targets, xy)]), np.asarray(bad, bool).reshape(-1, 1))


def source_successor_features(c: RobotStudyConfig, layout, patterns, W, log_arrays) -> dict:
    """Step 1's ψ of every source's frozen greedy policy, from the exploration log (arrays for the job's result)."""
    t0 = time.perf_counter()
    phi, acts, bits, bad, xy, phi_next = log_arrays
    J, F = len(patterns), phi.n_features
    rf = reward_features(patterns, len(c.targets))
    cum = cumulants(rf, layout, c.targets, bits, xy, bad)
    Wj = np.asarray(W, float).reshape(J, -1, F)  # (J, A, F)
    A = Wj.shape[1]
    nxt = greedy_next_actions(Wj, phi_next)
    terminal = cum[:, :J] > 0.5  # ψ_j ends at its own goal only
    theta, fit = fitted_sf_evaluation(phi, acts, cum, phi_next, nxt, terminal, A, replace(c.fqi, gamma=c.qlambda.gamma))
    return {"sf_theta": theta, "sf_w": np.array([rf.weights(j) for j in range(J)]).reshape(J, rf.d),
            "sf_terminal": np.arange(J, dtype=np.int64), "sf_seconds": time.perf_counter() - t0,
            "sf_iterations": fit.iterations, "sf_converged": bool(fit.converged), "sf_max_delta": fit.max_delta[-1]
            if fit.max_delta else 0.0}


def source_sf_file(path: Path, explored: dict, names, targets, fingerprint: str, gamma: float) -> Blob:
    """Step 1's source ψ set as the file to write at ``path`` (``successor_features.npz``)."""
    rf = reward_features(explored["patterns"], len(targets))
    sf = SuccessorFeatures(np.asarray(explored["sf_theta"], float), np.asarray(explored["sf_w"], float),
                           np.asarray(explored["sf_terminal"], np.int64), list(names), rf.names, fingerprint, gamma)
    return Blob(Path(path), sf_file_bytes(sf, path))


def sf_config(c: RobotStudyConfig, strategy: str) -> SFConfig:
    """The SF learner at the study's Q(λ) settings (:func:`agents.sf.learner.sf_config`); w and refinement by strategy (as in 2D)."""
    return _sf_config(c.qlambda, strategy == "sfql_oracle_w", refine=strategy != "sfql_frozen")


class _SFRobotTask:
    """One EvoBot env as :func:`agents.episodes.learn`'s task env that also records φ(s, a, s′) (:attr:`cumulant`)."""

    n_agents, n_actions = 1, 5

    def __init__(self, env, seed: int, rf: RewardFeatures, targets, starts: ControlledStarts | None = None):
        self.env, self._seed, self._info, self.rf, self.targets = env, seed, None, rf, tuple(targets)
        self.rewards: list[float] = []
        self.cumulant = np.zeros((1, rf.d))
        self._starts = starts

    def reset(self, rng, mask):
        options = None if self._starts is None else {"start": self._starts()}
        _, self._info = self.env.reset(seed=self._seed, options=options)
        self._seed = None

    def features(self):
        return self._info["features"][None]

    def step(self, actions):
        _, r, term, _, info = self.env.step(int(actions[0]))
        self._info = info
        self.cumulant = cumulants(self.rf, self.env.layout, self.targets, info["env_bits"], info["estimate"][:2],
                                  info["close"] or info["held"])
        self.rewards.append(r)
        return np.array([[r]]), np.array([[term]])


def sfql_target_job(cfg: dict, strategy: str, run: int, sf_path: str) -> dict:
    """Step 3 for an SF arm and one run: T1..T3 in order, each from scratch (the sources' ψ from ``sf_path``)."""
    c = RobotStudyConfig.from_dict(cfg)
    src = load_successor_features(sf_path)
    n, T, J = c.steps(c.run_s), len(c.targets), src.n_policies
    rng = np.random.default_rng([c.seed, 3, REGISTRY.seed_id(strategy), run])
    rf = reward_features(_patterns_of(src, len(c.targets)), len(c.targets))
    out = {"return": np.zeros(T), "goals": np.zeros(T, np.int64), "advice_share": np.zeros(T),
           "winner_cos": np.full(T, np.nan), "advice_differs_share": np.full(T, np.nan),
           "steps": np.zeros(T, np.int64), "curve": np.full((T, n), np.nan), "rewards": np.full((T, n), np.nan),
           "kb_nodes": np.full(T, J, np.int64), "source_refinements": np.zeros(T, np.int64),
           "w_final": np.zeros((T, rf.d)), "w_true": np.zeros((T, rf.d))}
    if strategy == "gpi_advice":
        return _gpi_advice_job(c, src, rf, out, n, rng, sf_path, run)
    scfg = sf_config(c, strategy)
    for k, target in enumerate(c.targets):
        env = make_env(c, target, n)
        F, A = _check_shape(src, env, rf, sf_path)
        w_true = rf.weights(J + k)
        agent = SFQLAgent(src, 1, A, F, rf.d, J + k, scfg, w0=w_true if scfg.w_rule == "oracle" else None)
        starts, cap = starts_for(c, env, target, k, run), episode_cap(c, n)
        task = _SFRobotTask(env, int(rng.integers(2**31)), rf, c.targets, starts)
        log = learn(task, SFLearner(agent, task), 0, EpsilonGreedy(c.epsilon), n, rng, max_steps=cap, step_budget=n)
        agent.check_finite()
        env.close()
        steps = _record(out, k, log, task, n)
        record_starts(out, k, log, starts, cap, c.control_hz)
        out["advice_share"][k] = agent.gpi_source_steps[0] / max(1, steps)
        out["source_refinements"][k] = agent.source_updates[0]
        out["w_final"][k], out["w_true"][k] = agent.w[0], w_true
    return out


def _check_shape(src: SuccessorFeatures, env, rf: RewardFeatures, sf_path: str) -> tuple[int, int]:
    """(F, A) of the target's env, after checking that the sources' ψ fit it."""
    F, A = env.feature_spec.n_features, env.action_space.n
    if src.theta.shape[1:3] != (A, F) or src.theta.shape[3] != rf.d:
        raise ValueError(f"{sf_path}: holds psi of shape {src.theta.shape[1:]}, the study needs {(A, F, rf.d)}")
    return F, A


def _record(out: dict, k: int, log, task, n: int) -> int:
    """Target k's rewards, return, goals, steps and cumulative-return curve into ``out``; the steps."""
    out["rewards"][k, :len(task.rewards)] = task.rewards
    used = log.steps[0] > 0
    steps = int(log.steps[0].sum())
    out["return"][k], out["goals"][k], out["steps"][k] = log.returns[0, used].sum(), int(log.reached[0, used].sum()), steps
    ends, cum = np.cumsum(log.steps[0, used]), np.cumsum(log.returns[0, used])
    out["curve"][k] = np.interp(np.arange(1, n + 1), ends, cum, left=np.nan)
    return steps


def _gpi_advice_job(c: RobotStudyConfig, src: SuccessorFeatures, rf: RewardFeatures, out: dict, n: int, rng,
                    sf_path: str, run: int) -> dict:
    """``gpi_advice``'s T1..T3: :mod:`evobot_sim.studies.target_runs`' Q(λ) arm with :class:`GPIAdvice` as exploration."""
    J = src.n_policies
    out["advised_by"] = np.zeros((len(c.targets), J), np.int64)
    for k, target in enumerate(c.targets):
        env = make_env(c, target, n)
        F, A = _check_shape(src, env, rf, sf_path)
        learner = make_learner(1, 1, A, F, c.qlambda, rng)  # the draws of target_runs: weights, then the task seed
        starts, cap = starts_for(c, env, target, k, run), episode_cap(c, n)
        task = _SFRobotTask(env, int(rng.integers(2**31)), rf, c.targets, starts)
        explore = GPIAdvice(src, c.epsilon, cumulant=lambda: task.cumulant)
        log = learn(task, learner, 0, explore, n, rng, max_steps=cap, step_budget=n)
        learner.check_finite()
        env.close()
        steps = _record(out, k, log, task, n)
        record_starts(out, k, log, starts, cap, c.control_hz)
        out["advice_share"][k] = log.advice[0].sum() / max(1, steps)
        out["advised_by"][k] = explore.advised_by[0]
        out["w_final"][k], out["w_true"][k] = explore.w[0], rf.weights(J + k)
    return out


def _patterns_of(src: SuccessorFeatures, n_targets: int) -> np.ndarray:
    """The source patterns back from the set's feature names ("goal:<bits>" of the first J features)."""
    J = src.n_policies
    bits = [name.split(":", 1)[1] for name in src.feature_names[:J]]
    P = np.array([[int(b) for b in s] for s in bits], float)
    return P[:, :P.shape[1] - n_targets]
