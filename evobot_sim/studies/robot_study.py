"""The robot transfer study of Section 4.2, readable in one sitting.

1. **Exploration.** The EvoBot drives with random actions (ε = 1) for ``explore_s``
   simulated seconds at 3 Hz (paper: 1 h).  The adaptive clustering of Section 3.3 runs on
   the 3 environment bits and discovers the source tasks (S1–S3) by itself; the value
   function of every discovered task is learned in parallel, off-policy, from that one
   stream (linear Q(λ) on the features of the EKF estimate: the paper's 803 by default).  A discovered pattern's
   reward is the paper's: +100 where its stimuli are present, −100 close to an obstacle
   (or held by the gating), −10 otherwise.
2. **Knowledge base.** The learned weights are stored with Algorithm 1 and saved
   (``knowledge_base.npz``).  ``kb_in`` reuses a saved knowledge base (continual learning
   across studies): the new source tasks are added to it.
3. **Targets.** T1, T2, T3 are learned one after another, each from scratch, with SOM
   advice and with ε-greedy exploration (ε = 0.7), ``runs`` runs of ``run_s`` simulated
   seconds each — plus the greedy control (ε = 0: with weights initialised uniform in
   [0, 1) the initial estimates are optimistic, so a greedy learner explores on its own).
   Reaching the goal gives +100 and the robot is re-placed at a random free
   pose (the same rule for both strategies); the run goes on until its time is up.  The
   measure is the paper's: the sum of rewards over the run.  Both readings of Algorithm 2's
   last line are run side by side: ``som_advice`` keeps the source knowledge base fixed;
   ``som_advice_kb_update`` adds each learned target to its run's knowledge base, so later
   targets can use earlier ones.  Optional controls (not in the default list):
   ``epsilon_greedy_zero`` and ``som_advice_zero`` learn from zero-initialised weights
   (``QLambdaConfig(init="zeros")``), so no optimism of the uniform [0, 1) start helps them.
   (An all-zero target has cosine 0 to every node, so until ``som_advice_zero``'s weights
   move, the winner is node 0 — with ``winner="episode"`` for its whole first episode.)

Representation (``RobotStudyConfig.representation``, issue 8): the state features every
learner uses — "bins" (default, the paper's 803), "tiles" (conjunctive tile coding, 7,747)
or "tabular" (2,592 cells); see :mod:`evobot_sim.envs.evobot`.  The agent code is the same;
the knowledge base stores whatever weight vector the representation gives, and its file's
feature fingerprint says which (``kb_in`` is checked against it).

Every run builds its own PyBullet world (a fresh :class:`~evobot_sim.envs.evobot.EvoBotEnv`
per exploration and per target of a run, closed afterwards), so nothing carries from one
run to the next in a worker and results do not depend on how jobs fall on workers.

Jobs (exploration; then one per strategy × run) run on the cached process pool.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from pathlib import Path

import numpy as np

from agents.advice_selection import TDSelectedAdvice
from agents.episodes import learn
from agents.exploration import EpsilonGreedy, SOMAdvice
from agents.features import ROBOT_REPRESENTATIONS, FeatureSpec
from agents.knowledge_base import KnowledgeBase
from agents.qlearning import make_learner

from evobot_sim.robot.drive import N_ACTIONS
from evobot_sim.runner import Job, run_jobs
from evobot_sim.studies.robot_config import (ADVISED, DEFAULT_STRATEGIES, SOURCE_LEARNERS, STRATEGIES,  # noqa: F401
                                             ZERO_INIT, RobotStudyConfig, make_env)
from evobot_sim.studies.robot_exploration import explore_job as _explore_job
from evobot_sim.studies.transfer_controls import FixedNodes

__all__ = ["RobotStudyConfig", "run_robot_study", "STRATEGIES", "DEFAULT_STRATEGIES", "SOURCE_LEARNERS"]

class _RobotTask:
    """One EvoBot env as the task environment of :func:`agents.episodes.learn` (one agent, one task)."""

    n_agents, n_actions = 1, 5

    def __init__(self, env, seed: int):
        self.env, self._seed, self._info = env, seed, None
        self.rewards: list[float] = []  # every step's reward, in order (the budget windows of issue 8)

    def reset(self, rng, mask):
        _, self._info = self.env.reset(seed=self._seed)
        self._seed = None  # later re-placements continue the env's own seeded stream

    def features(self):
        return self._info["features"][None]

    def step(self, actions):
        _, r, term, _, self._info = self.env.step(int(actions[0]))
        self.rewards.append(r)
        return np.array([[r]]), np.array([[term]])


def _target_job(cfg: dict, strategy: str, run: int, kb_path: str, kb_sha: str, source: int = -1) -> dict:
    """Step 3 for one strategy and run: T1..T3 in order, each from scratch.

    ``kb_path``: the knowledge base advice consults (the unrelated one for ``unrelated_kb``;
    for ``fixed_source`` the study's ``source_weights.npz``, whose row ``source`` becomes a
    one-node knowledge base).  Advised runs also record the winner and its cosine at every
    advised step (``trace_winner`` / ``trace_cos``, -1 / NaN elsewhere).
    """
    c = RobotStudyConfig.from_dict(cfg)
    if strategy == "fixed_source":
        with np.load(kb_path, allow_pickle=False) as z:
            kb = FixedNodes(z["weights"][source])
    else:
        kb = KnowledgeBase.load(kb_path)  # kb_sha (and the file's content, in the job key) pins it
    n = c.steps(c.run_s)
    rng = np.random.default_rng([c.seed, 3, STRATEGIES.index(strategy), run])  # fixed_source: the same for every source
    T = len(c.targets)
    out = {"return": np.zeros(T), "goals": np.zeros(T, np.int64),
           "advice_share": np.zeros(T), "winner_cos": np.full(T, np.nan),
           "advice_differs_share": np.full(T, np.nan), "steps": np.zeros(T, np.int64),
           "curve": np.full((T, n), np.nan), "rewards": np.full((T, n), np.nan),
           "kb_nodes": np.zeros(T, np.int64)}
    if strategy in ADVISED:
        out["trace_winner"], out["trace_cos"] = np.full((T, n), -1, np.int64), np.full((T, n), np.nan)
    qcfg = dataclasses.replace(c.qlambda, init="zeros") if strategy in ZERO_INIT else c.qlambda
    for k, target in enumerate(c.targets):
        env = make_env(c, target, n)  # a fresh PyBullet world for every target of every run
        learner = make_learner(1, 1, env.action_space.n, env.feature_spec.n_features, qcfg, rng)
        if strategy == "som_advice_td":
            explore = TDSelectedAdvice(kb, c.epsilon, gamma=c.qlambda.gamma)
        elif strategy in ADVISED:
            explore = SOMAdvice(kb, c.epsilon, winner=c.winner)
        else:
            explore = EpsilonGreedy(0.0 if strategy == "greedy" else c.epsilon)
        task = _RobotTask(env, int(rng.integers(2**31)))
        log = learn(task, learner, 0, explore, n, rng, max_steps=n, step_budget=n, trace_agent0=strategy in ADVISED)
        if strategy in ADVISED and log.trace["step"]:
            at = np.array(log.trace["step"]) - 1
            out["trace_winner"][k, at], out["trace_cos"][k, at] = log.trace["winner"], log.trace["cosine"]
        out["rewards"][k, :len(task.rewards)] = task.rewards
        env.close()
        used = log.steps[0] > 0
        out["return"][k] = log.returns[0, used].sum()
        out["goals"][k] = int(log.reached[0, used].sum())
        out["advice_share"][k] = log.advice[0].sum() / max(1, log.steps[0].sum())
        out["steps"][k] = int(log.steps[0].sum())
        if strategy in ADVISED:
            out["winner_cos"][k] = np.nanmean(log.winner_cos[0, used])
            # advised steps whose action differs from the agent's own greedy one (issue 6)
            out["advice_differs_share"][k] = log.advice_differs[0].sum() / max(1, log.advice[0].sum())
        ends = np.cumsum(log.steps[0, used])  # cumulative return at each episode end, as a step curve
        cum = np.cumsum(log.returns[0, used])
        out["curve"][k] = np.interp(np.arange(1, n + 1), ends, cum, left=np.nan)
        out["kb_nodes"][k] = kb.n_nodes
        if strategy == "som_advice_kb_update":
            kb.add_task(learner.weights(0)[0])
        if k == 0 and run == 0:
            out["weights_T1_run0"] = learner.weights(0)[0]
    return out


def _load_kb_in(path, representation: str, size: float, n_env: int) -> KnowledgeBase:
    """A saved knowledge base that fits the study: its fingerprint, action count and feature count."""
    from agents.knowledge_base import KnowledgeBaseError

    known = {FeatureSpec.robot(r, size=size, n_env=n_env).fingerprint: r for r in ROBOT_REPRESENTATIONS}
    spec = FeatureSpec.robot(representation, size=size, n_env=n_env)
    want = spec.fingerprint
    kb = KnowledgeBase.load(path)
    if kb.fingerprint != want:
        held = f"{known[kb.fingerprint]!r} features" if kb.fingerprint in known else "unknown features"
        raise KnowledgeBaseError(f"{path}: feature fingerprint {kb.fingerprint!r} ({held}) does not match the "
                                 f"study's representation {representation!r} ({want!r})")
    if (kb.n_actions, kb.n_features) != (N_ACTIONS, spec.n_features):
        raise KnowledgeBaseError(f"{path}: holds {kb.n_actions} actions x {kb.n_features} features, the study's "
                                 f"{representation!r} representation needs {N_ACTIONS} x {spec.n_features}")
    return kb


def check_goals(layout, names, what: str = "target") -> None:
    """Refuse (naming the layout) a study whose ``names`` are not all goals of ``layout``."""
    from evobot_sim.errors import InputError

    goals = [g.name for g in layout.goals]
    missing = [n for n in names if n not in goals]
    if missing:
        raise InputError(f"{layout.source}: has no goal {missing[0]!r} (the study's {what}s: {', '.join(names)}; "
                         f"the layout's goals: {', '.join(goals) or 'none'})")


def run_robot_study(cfg: RobotStudyConfig, out_dir: str | Path, workers: int = 2, progress: bool = True,
                    kb_in: str | Path | None = None, backend: str = "process") -> dict:
    """Run the study; write the report into ``out_dir``; return the JSON summary."""
    from evobot_sim.studies import report as report_robot

    t0 = time.perf_counter()
    out = Path(out_dir)
    from evobot_sim.robot.world import resolve_layout

    layout = resolve_layout(cfg.arena)  # a bad arena file fails here, before any work
    check_goals(layout, cfg.targets)
    stim = [s.name for s in layout.stimuli]
    spec = FeatureSpec.robot(cfg.representation, size=layout.width, n_env=len(stim))  # = the env's feature_spec
    fingerprint = spec.fingerprint
    base = _load_kb_in(kb_in, cfg.representation, layout.width, len(stim)) if kb_in is not None else None  # ... and a bad KB file
    out.mkdir(parents=True, exist_ok=True)  # only once every input is known to be good
    (explored,) = run_jobs([Job(_explore_job, {"cfg": cfg.to_dict()}, "explore")], out, workers=1,
                           progress=progress, desc="exploration")
    patterns = explored["patterns"]
    names = source_names(layout, patterns)
    W = explored["weights"]
    A, F = 5, spec.n_features  # = W.shape[1] // 5
    kb = base if base is not None else KnowledgeBase(A, F, fingerprint, cfg.gsom, seed=cfg.seed)
    t_kb = time.perf_counter()
    if len(W) and kb.is_empty:
        kb.build(W)  # Algorithm 1 on the source tasks' weights
    else:
        for w in W:  # continual learning: new source tasks join a saved knowledge base
            kb.add_task(w)
    t_kb = time.perf_counter() - t_kb
    kb_path = out / "knowledge_base.npz"
    kb.save(kb_path)
    _save_source_weights(out / "source_weights.npz", W, names, patterns, cfg, fingerprint)
    checks = _checks(cfg, out, layout, W, names, workers, progress)
    jobs = _target_jobs(cfg, out, kb_path, explored, names, fingerprint) if len(W) else []
    results = run_jobs(jobs, out, workers=workers, progress=progress, desc="target runs", backend=backend)
    summary = report_robot.write_report(cfg, out, layout, names, explored, kb, jobs, results)
    summary.update({"representation": cfg.representation, "n_features": spec.n_features,
                    "feature_fingerprint": fingerprint, "wall_time_s": round(time.perf_counter() - t0, 2), "kb_build_s": round(t_kb, 2),
                    "workers": workers, "backend": backend, "kb_in": None if kb_in is None else str(kb_in)})
    summary.update(checks)
    report_robot.write_summary(out, summary)
    return summary


def _target_jobs(cfg: RobotStudyConfig, out: Path, kb_path: Path, explored: dict, names, fingerprint) -> list[Job]:
    """One job per strategy x run (x source, for fixed_source), each with the knowledge base it consults."""
    def sha(p: Path) -> str:  # jobs are keyed by the KB they use (and by every file's content: runner.job_key)
        return hashlib.sha256(p.read_bytes()).hexdigest()[:16]

    kbs = {s: kb_path for s in cfg.strategies}
    if "fixed_source" in cfg.strategies:
        kbs["fixed_source"] = out / "source_weights.npz"
    if "unrelated_kb" in cfg.strategies:
        W_u = explored["weights_unrelated"]
        kb_u = KnowledgeBase(N_ACTIONS, W_u.shape[1] // N_ACTIONS, fingerprint, cfg.gsom, seed=cfg.seed)
        kb_u.build(W_u)
        kbs["unrelated_kb"] = out / "knowledge_base_unrelated.npz"
        kb_u.save(kbs["unrelated_kb"])
    jobs = []
    for s in cfg.strategies:
        for src in (range(len(names)) if s == "fixed_source" else [-1]):
            label = f"fixed_source:{names[src]}" if src >= 0 else s
            extra = {"source": src} if src >= 0 else {}
            jobs += [Job(_target_job, {"cfg": cfg.to_dict(), "strategy": s, "run": r, "kb_path": str(kbs[s]),
                                       "kb_sha": sha(kbs[s]), **extra}, f"{label}:{r}") for r in range(cfg.runs)]
    return jobs


def _save_source_weights(path: Path, W, names, patterns, cfg: RobotStudyConfig, fingerprint: str) -> None:
    """The source tasks' learned weights (not the SOM nodes), for ``evobot-sim source-check --weights``."""
    import io

    from agents.atomic_io import atomic_write_bytes

    buf = io.BytesIO()
    np.savez(buf, weights=np.asarray(W), names=np.array(names, dtype=str), patterns=np.asarray(patterns),
             arena=np.array(cfg.arena), representation=np.array(cfg.representation), fingerprint=np.array(fingerprint))
    atomic_write_bytes(path, buf.getvalue())


def source_names(layout, patterns) -> list[str]:
    """A discovered pattern's name: the stimuli it holds, joined by "+" (e.g. "S1", "S1+S2")."""
    stim = [s.name for s in layout.stimuli]
    return ["+".join(s for s, b in zip(stim, p) if b > 0.5) for p in patterns]


def arena_summary(chk) -> dict:
    """An :class:`~evobot_sim.studies.arena_check.ArenaCheck` for a summary.json: its numbers and printable line, no maps."""
    out = {k: v for k, v in chk.to_dict().items() if k not in ("grid_close", "grid_count")}
    out["line"] = chk.line()
    return out


def check_sources(cfg: RobotStudyConfig, layout, W, names, workers: int, progress: bool, folder) -> dict | None:
    """The source-policy check of the discovered tasks that are goals of the layout (None if there is none)."""
    from evobot_sim.studies.source_check import source_policy_check

    goals = {g.name for g in layout.goals}
    keep = [k for k, n in enumerate(names) if n in goals]  # a combined pattern ("S1+S2") is no goal
    if not keep:
        return None
    return source_policy_check(W[keep], [names[k] for k in keep], arena=cfg.arena, n_starts=cfg.source_starts,
                               horizon_s=cfg.source_horizon_s, seed=cfg.seed,
                               env_kwargs=dict(physics=cfg.physics, control_hz=cfg.control_hz,
                                               localization_profile=cfg.localization,
                                               representation=cfg.representation),
                               workers=workers, progress=progress, folder=folder)


def _checks(cfg: RobotStudyConfig, out: Path, layout, W, names, workers: int, progress: bool) -> dict:
    """Issue 8's arena check and source-policy check, written into the report folder; their summary entries."""
    from evobot_sim.studies.arena_check import close_share, write_arena_report
    from evobot_sim.studies.source_check import write_source_report

    chk = close_share(layout, n_poses=cfg.arena_poses, seed=cfg.seed)
    write_arena_report([chk], out)
    src = check_sources(cfg, layout, W, names, workers, progress, out)
    if src is None:
        return {"arena_check": arena_summary(chk),
                "source_check": {"verdict": "no source task to check", "transfer_evaluable": False}}
    write_source_report(src, out)
    return {"arena_check": arena_summary(chk), "source_check": {k: v for k, v in src.items() if k != "episodes"}}
