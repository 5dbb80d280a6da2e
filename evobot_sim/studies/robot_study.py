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

Representation (``RobotStudyConfig.representation``): the state features every
learner uses — "bins" (default, the paper's 803), "tiles" (conjunctive tile coding, 7,747)
or "tabular" (2,592 cells); see :mod:`evobot_sim.envs.evobot`.  The agent code is the same;
the knowledge base stores whatever weight vector the representation gives, and its file's
feature fingerprint says which (``kb_in`` is checked against it).

Every run builds its own PyBullet world (a fresh :class:`~evobot_sim.envs.evobot.EvoBotEnv`
per exploration and per target of a run, closed afterwards), so nothing carries from one
run to the next in a worker and results do not depend on how jobs fall on workers.

Jobs (exploration; then the checks' and one per strategy × run) run on the cached process pool or Ray.
This module runs the steps in order and hands each the values it needs; step 1 is
:mod:`.robot_exploration`, step 2's files and step 3's jobs :mod:`.study_jobs` (the runs themselves
:mod:`.target_runs`), the checks :mod:`.study_checks`, and the whole report, from the folder's
figures to ``summary.json``, :func:`evobot_sim.studies.report.write_report`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.features import FeatureSpec
from agents.som.knowledge_base import KnowledgeBase, KnowledgeBaseError
from agents.som.retention import retention_summary
from agents.som.retentive import GrowthRule
from arena.layout_types import Layout

from evobot_sim.errors import InputError
from evobot_sim.robot.drive import N_ACTIONS
from evobot_sim.robot.features import ROBOT_REPRESENTATIONS, robot_spec
from evobot_sim.robot.world import resolve_layout
from evobot_sim.runner import Job, run_jobs
from evobot_sim.studies.arena_check import close_share
from evobot_sim.studies.robot_config import DEFAULT_STRATEGIES, SOURCE_LEARNERS, STRATEGIES, RobotStudyConfig
from evobot_sim.studies.robot_exploration import explore_job
from evobot_sim.studies.study_checks import StudyChecks, plan_checks
from evobot_sim.studies.study_jobs import (build_knowledge_base, plan_target_jobs, skipped_arms, source_names,
                                           write_knowledge)

__all__ = ["RobotStudyConfig", "StudyPlan", "plan_study", "require_goals", "run_robot_study", "run_robot_studies",
           "STRATEGIES", "DEFAULT_STRATEGIES", "SOURCE_LEARNERS"]


def require_goals(layout, names, what: str = "target") -> None:
    """Refuse (naming the layout) a study whose ``names`` are not all goals of ``layout``."""
    goals = [g.name for g in layout.goals]
    missing = [n for n in names if n not in goals]
    if missing:
        raise InputError(f"{layout.source}: has no goal {missing[0]!r} (the study's {what}s: {', '.join(names)}; "
                         f"the layout's goals: {', '.join(goals) or 'none'})")


def _load_kb_in(path, spec: FeatureSpec, representation: str, size: float, n_env: int) -> KnowledgeBase:
    """A saved knowledge base that fits the study's features ``spec``: its fingerprint, action and feature count."""
    kb = KnowledgeBase.load(path)
    if kb.fingerprint != spec.fingerprint:
        known = {robot_spec(r, size=size, n_env=n_env).fingerprint: r for r in ROBOT_REPRESENTATIONS}
        held = f"{known[kb.fingerprint]!r} features" if kb.fingerprint in known else "unknown features"
        raise KnowledgeBaseError(f"{path}: feature fingerprint {kb.fingerprint!r} ({held}) does not match the "
                                 f"study's representation {representation!r} ({spec.fingerprint!r})")
    if (kb.n_actions, kb.n_features) != (N_ACTIONS, spec.n_features):
        raise KnowledgeBaseError(f"{path}: holds {kb.n_actions} actions x {kb.n_features} features, the study's "
                                 f"{representation!r} representation needs {N_ACTIONS} x {spec.n_features}")
    return kb


@dataclass
class StudyPlan:
    """One robot study on its way through the three steps (what :func:`run_robot_study` does in order).

    :func:`plan_study` checks every input and makes the folder; :meth:`exploration` is step 1's
    job; :meth:`targets` builds the knowledge base from its result and returns the checks'
    jobs followed by step 3's (they do not depend on each other, so one pool runs them, on
    any backend); :meth:`finish` hands everything to the report.
    :func:`run_robot_studies` runs several plans with their jobs in one pool (the demo's two
    configurations).
    """

    cfg: RobotStudyConfig
    out: Path
    layout: Layout
    spec: FeatureSpec
    base: KnowledgeBase | None = None
    kb_in: str | None = None
    names: list = field(default_factory=list)  # the discovered source tasks
    kb: KnowledgeBase | None = None
    checks: StudyChecks = field(default_factory=StudyChecks)
    t_kb: float = 0.0
    skipped: dict = field(default_factory=dict)  # arm -> why it did not run (skipped_arms)

    def exploration(self) -> Job:
        return Job(explore_job, {"cfg": self.cfg.to_dict()}, f"explore{':' + self.out.name if self.out.name else ''}")

    def targets(self, explored: dict) -> list[Job]:
        """Step 2 (the knowledge base and every file an arm consults, written); the checks' jobs, then step 3's
        (one pool can run them all)."""
        cfg = self.cfg
        self.names = source_names(self.layout, explored["patterns"])
        self.kb, self.t_kb = build_knowledge_base(explored["weights"], self.base, self.spec, cfg)
        self.skipped = skipped_arms(cfg.strategies, len(explored["weights"]), self.kb.is_empty, self.kb_in)
        arms = [s for s in cfg.strategies if s not in self.skipped]
        kbs = write_knowledge(cfg, self.out, self.kb, explored, self.names, self.spec.fingerprint, arms)
        self.checks = plan_checks(cfg, self.layout, explored, self.names)
        return self.checks.jobs + plan_target_jobs(cfg, arms, kbs, self.names)

    def finish(self, explored: dict, jobs: list[Job], results: list[dict], wall_s: float, workers: int,
               backend: str) -> dict:
        """The checks' results and the arena check, then the report and ``summary.json``; returns the summary
        (``jobs``/``results``: :meth:`targets`'s)."""
        # the report draws with matplotlib: imported when it is written, not with the study (evobot_sim.commands)
        from evobot_sim.studies.report import write_report

        cfg = self.cfg
        n = len(self.checks.jobs)
        checked = self.checks.results(results[:n])
        arena = close_share(self.layout, n_poses=cfg.arena_poses, seed=cfg.seed)
        facts = {"representation": cfg.representation, "n_features": self.spec.n_features,
                 "feature_fingerprint": self.spec.fingerprint, "wall_time_s": round(wall_s, 2),
                 "kb_build_s": round(self.t_kb, 2), "workers": workers, "backend": backend, "kb_in": self.kb_in,
                 # how well the knowledge base still holds every source it stored
                 "kb_retention": retention_summary(self.kb), "kb_nodes": int(self.kb.n_nodes),
                 "skipped_arms": dict(self.skipped), "control_steps": control_steps_of(explored, results)}
        return write_report(cfg, self.out, self.layout, self.names, explored, self.kb, jobs[n:], results[n:], arena,
                            checked, facts)


def plan_study(cfg: RobotStudyConfig, out_dir: str | Path, kb_in: str | Path | None = None) -> StudyPlan:
    """Check every input of a study (arena, targets, ``kb_in``), then make its folder."""
    layout = resolve_layout(cfg.arena)  # a bad arena file fails here, before any work
    require_goals(layout, cfg.targets)
    n_env = len(layout.stimuli)
    spec = robot_spec(cfg.representation, size=layout.width, n_env=n_env)  # = the env's feature_spec
    base = (_load_kb_in(kb_in, spec, cfg.representation, layout.width, n_env)
            if kb_in is not None else None)  # ... a bad KB
    if base is not None and cfg.growth_rule != GrowthRule() and base.rule != cfg.growth_rule:
        raise KnowledgeBaseError(f"{kb_in}: stores tasks with growth rule {base.rule.rule!r} (rho {base.rule.rho:g}), "
                                 f"not the {cfg.kb_rule!r} (rho {cfg.kb_rho:g}) asked for: a saved knowledge base keeps "
                                 "its rule")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)  # only once every input is known to be good
    return StudyPlan(cfg, out, layout, spec, base, None if kb_in is None else str(kb_in))


def run_robot_study(cfg: RobotStudyConfig, out_dir: str | Path, workers: int = 2, progress: bool = True,
                    kb_in: str | Path | None = None, backend: str = "process") -> dict:
    """Run the study; write the report into ``out_dir``; return the JSON summary."""
    t0 = time.perf_counter()
    plan = plan_study(cfg, out_dir, kb_in)
    (explored,) = run_jobs([plan.exploration()], plan.out, workers=1, progress=progress, desc="exploration")
    jobs = plan.targets(explored)
    results = run_jobs(jobs, plan.out, workers=workers, progress=progress, desc="source checks + target runs",
                       backend=backend)
    return plan.finish(explored, jobs, results, time.perf_counter() - t0, workers, backend)


def run_robot_studies(plans: list[StudyPlan], folder: str | Path, workers: int = 2, progress: bool = True,
                      backend: str = "process") -> list[dict]:
    """Several studies with their explorations in one pool and their target runs in another.

    The same jobs as :func:`run_robot_study` would run for each plan (so the same results),
    cached in ``folder/jobs``; pooling keeps both cores busy while one study's exploration
    would run alone.  Every summary's ``wall_time_s`` is the whole pooled run's.
    """
    t0 = time.perf_counter()
    explored = run_jobs([p.exploration() for p in plans], folder, workers=workers, progress=progress,
                        desc="explorations", backend=backend)
    jobs = [p.targets(e) for p, e in zip(plans, explored)]
    flat = run_jobs([j for js in jobs for j in js], folder, workers=workers, progress=progress,
                    desc="source checks + target runs", backend=backend)
    out, k = [], 0
    for p, e, js in zip(plans, explored, jobs):
        out.append((p, e, js, flat[k:k + len(js)]))
        k += len(js)
    wall = time.perf_counter() - t0
    return [p.finish(e, js, res, wall, workers, backend) for p, e, js, res in out]


def control_steps_of(explored: dict, results: list[dict]) -> int:
    """The physics control steps a study ran: the exploration's, and every check's and target run's
    (their ``steps``); the physics floor of its wall time is this over (workers × raw rate)."""
    return int(explored["steps"]) + sum(int(np.sum(r["steps"])) for r in results if "steps" in r)
