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

The report (:func:`sfql_report`) adds ``sfql.csv``: every SF arm minus every other arm in
return, goals, penalised steps and the **jump-start** — the sum of the target's rewards
over the first ``JUMPSTART_S`` = 60 s (180 control steps) of its run, from the fresh
world's first step, across re-placements at the goal (the robot has no episodes of fixed
length) — with 95 % Welch intervals, and the ψ fit's time against the exploration's wall time; and
``sfql_robot.png`` with its CSVs (:func:`write_sfql_figure`).
"""

from __future__ import annotations

import hashlib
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
from agents.sf.sf_file import load_successor_features, save_successor_features

from evobot_sim.robot.reward import reward_features as robot_reward_features
from evobot_sim.studies.controlled_starts import ControlledStarts, episode_cap, record_starts, starts_for
from evobot_sim.studies.robot_config import REGISTRY, SFQL, RobotStudyConfig, make_env

__all__ = ["JUMPSTART_S", "goal_bits", "reward_features", "source_successor_features", "write_source_sf",
           "sfql_target_job", "sfql_report", "write_sfql_figure"]

JUMPSTART_S = 60.0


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


def write_source_sf(path: Path, explored: dict, names, targets, fingerprint: str, gamma: float) -> str:
    """Save step 1's source ψ set (``successor_features.npz``) and return its sha (the jobs are keyed by it)."""
    rf = reward_features(explored["patterns"], len(targets))
    sf = SuccessorFeatures(np.asarray(explored["sf_theta"], float), np.asarray(explored["sf_w"], float),
                           np.asarray(explored["sf_terminal"], np.int64), list(names), rf.names, fingerprint, gamma)
    save_successor_features(sf, path)
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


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


def jumpstart(run: dict, k: int, c: RobotStudyConfig) -> float:
    """The target's return over the first :data:`JUMPSTART_S` seconds of the run (module docstring)."""
    return float(np.nansum(np.asarray(run["rewards"][k])[:c.steps(JUMPSTART_S)]))


def sfql_report(cfg: RobotStudyConfig, out: Path, arms, by, explored) -> dict:
    """``sfql.csv``: every SF arm − every other arm (return, goals, penalised, jump-start; 95 % Welch); times."""
    from evobot_sim.results import write_csv
    from evobot_sim.studies.transfer_verdicts import _diff, _measure

    runs = {a: [by[(a, r)] for r in range(cfg.runs) if (a, r) in by] for a in arms}
    rows, diffs = [], {}
    for base in [a for a in SFQL if runs.get(a)]:
        diffs[base] = {}
        for k, t in enumerate(cfg.targets):
            diffs[base][t] = {}
            for other in [a for a in arms if a != base and runs.get(a)]:
                e = diffs[base][t][other] = {}
                for m in ("return", "goals", "penalised", "jumpstart"):
                    x, y = (np.array([jumpstart(r, k, cfg) if m == "jumpstart" else _measure(r, m, k)
                                      for r in runs[a]], float) for a in (base, other))
                    e[m] = _diff(x, y)
                    rows.append([base, other, t, m, e[m]["diff"], e[m]["ci95"], e[m]["verdict"]])
    write_csv(out / "sfql.csv", ["base", "other", "target", "measure", "diff_base_minus_other", "ci95", "verdict"], rows)
    gpi = {a: {t: round(float(np.mean([r["advice_share"][k] for r in runs[a]])), 4) for k, t in enumerate(cfg.targets)}
           for a in SFQL if runs.get(a)}
    write_sfql_figure(cfg, out, {a: runs[a] for a in arms if runs.get(a)}, diffs)
    return {"differences": diffs, "jumpstart_s": JUMPSTART_S, "gpi_source_share": gpi,
            "psi_fit_s": round(float(explored.get("sf_seconds", float("nan"))), 2),
            "psi_fit_iterations": int(explored.get("sf_iterations", 0)),
            "psi_fit_converged": bool(explored.get("sf_converged", False)),
            "exploration_wall_s": round(float(explored.get("explore_wall_s", float("nan"))), 2)}


def write_sfql_figure(cfg: RobotStudyConfig, out: Path, runs: dict, diffs: dict) -> list[str]:
    """``sfql_robot.png`` / ``sfql_cumulative.csv`` / ``sfql_differences.csv``: what SFQL does over a run, and its gaps.

    Left column per target: the mean cumulative reward over the run (every arm; the dashed line
    is the jump-start window's end).  Right: every SF arm minus SOM advice, ε-greedy and greedy
    in return, jump-start and the return's two parts (+110 × Δgoals, −90 × Δpenalised), 95 % Welch.
    """
    from evobot_sim import plots
    from evobot_sim.results import write_plot

    targets, n = list(cfg.targets), cfg.steps(cfg.run_s)
    t_s = np.arange(1, n + 1) / cfg.control_hz
    fig, axes = plots.plt.subplots(2, len(targets), figsize=(3.8 * len(targets), 7.6), squeeze=False)
    fig.subplots_adjust(hspace=0.45)
    cum_rows, diff_rows = [], []
    for k, t in enumerate(targets):
        ax = axes[0, k]
        for arm, res in runs.items():
            if not res:
                continue
            cum = np.nancumsum(np.array([r["rewards"][k] for r in res], float), axis=1).mean(axis=0)
            ax.plot(t_s, cum, label=arm, color=plots.COLOURS.get(arm), lw=1.2)
            cum_rows += [[t, arm, float(ts), float(v)] for ts, v in zip(t_s[2::3], cum[2::3])]
        ax.axvline(JUMPSTART_S, color="grey", ls="--", lw=0.8)
        ax.set_title(f"{t}: mean cumulative reward", fontsize=9)
        ax.set_xlabel("time (s)")
        ax = axes[1, k]
        bars = [(base, other) for base in diffs for other in ("som_advice", "epsilon_greedy", "greedy")
                if other in diffs[base].get(t, {})]
        x = np.arange(len(bars))
        for i, (m, colour) in enumerate((("return", "k"), ("jumpstart", "#2ca02c"))):
            d = [diffs[b][t][o][m]["diff"] for b, o in bars]
            ci = [diffs[b][t][o][m]["ci95"] for b, o in bars]
            ax.errorbar(x + (i - 0.5) * 0.25, d, yerr=ci, fmt="o", color=colour, capsize=3, ms=4,
                        label="return" if m == "return" else f"jump-start ({JUMPSTART_S:.0f} s)")
        ax.bar(x, [-90.0 * diffs[b][t][o]["penalised"]["diff"] for b, o in bars], 0.5, color="#1f77b4", alpha=0.4,
               label="from penalised steps (−90 × Δ)")
        ax.bar(x, [110.0 * diffs[b][t][o]["goals"]["diff"] for b, o in bars], 0.5, color="#ff7f0e", alpha=0.6,
               label="from goals (+110 × Δ)")
        ax.axhline(0, color="grey", lw=0.7)
        ax.set_xticks(x, [f"{b.replace('_oracle_w', ' true w')} − {o.replace('_', ' ')}" for b, o in bars],
                      rotation=45, ha="right", fontsize=7)
        ax.set_title(f"{t}: SF arm − other arm (95 % Welch)", fontsize=9)
        for b, o in bars:
            e = diffs[b][t][o]
            diff_rows.append([t, b, o] + [v for m in ("return", "jumpstart", "goals", "penalised")
                                         for v in (e[m]["diff"], e[m]["ci95"])])
    axes[0, 0].set_ylabel("cumulative reward")
    axes[1, 0].set_ylabel("difference over a run")
    axes[0, -1].legend(fontsize=7)
    axes[1, -1].legend(fontsize=6)
    write_plot(fig, out / "sfql_robot.png",
               (out / "sfql_cumulative.csv", ["target", "arm", "time_s", "mean_cumulative_reward"], cum_rows),
               (out / "sfql_differences.csv", ["target", "base", "other", "return_diff", "return_ci95",
                                               "jumpstart_diff", "jumpstart_ci95", "goals_diff", "goals_ci95",
                                               "penalised_diff", "penalised_ci95"], diff_rows))
    return ["sfql_robot.png", "sfql_cumulative.csv", "sfql_differences.csv"]
