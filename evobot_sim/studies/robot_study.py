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

Jobs (exploration; then the checks' and one per strategy × run; last the replay) run on the cached process pool
or Ray.  This module runs the steps in order and hands each the values it needs; step 1 is
:mod:`.robot_exploration`, step 2's files and step 3's jobs :mod:`.study_jobs` (the runs themselves
:mod:`.target_runs`), the checks :mod:`.study_checks`, the replay :mod:`.replay`, and the whole report, from the
folder's figures to ``summary.json``, :func:`evobot_sim.studies.report.write_report`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.features import FeatureSpec
from agents.som.knowledge_base import KnowledgeBase, KnowledgeBaseError
from agents.som.retentive import GrowthRule
from arena.layout_types import Layout

from evobot_sim.results import write_files
from evobot_sim.robot.features import load_robot_kb, robot_spec
from evobot_sim.robot.floor import steps_run
from evobot_sim.robot.world import resolve_layout
from evobot_sim.runner import Job, JobTime, run_jobs, run_jobs_then
from evobot_sim.studies.arena_check import close_share
from evobot_sim.studies.replay import plan_replay
from evobot_sim.studies.robot_config import DEFAULT_STRATEGIES, SOURCE_LEARNERS, STRATEGIES, RobotStudyConfig
from evobot_sim.studies.robot_exploration import explore_job
from evobot_sim.studies.study_checks import StudyChecks, plan_checks
from evobot_sim.studies.study_jobs import knowledge, plan_target_jobs, skipped_arms, source_names

__all__ = ["RobotStudyConfig", "StudyPlan", "plan_study", "run_robot_study", "run_robot_studies",
           "STRATEGIES", "DEFAULT_STRATEGIES", "SOURCE_LEARNERS"]


@dataclass
class StudyPlan:
    """One robot study on its way through its steps (what :func:`run_robot_study` does in order).

    :func:`plan_study` checks every input and makes the folder; :meth:`exploration` is step 1's
    job; :meth:`targets` writes step 2's files (the knowledge base, ...) from its result and returns
    the checks' jobs followed by step 3's (they do not depend on each other, so one pool runs them,
    on any backend); :meth:`replay` is the replay's job, from a target run; :meth:`finish` hands
    everything to the report.  :func:`run_robot_studies` runs several plans with their jobs in one
    pool (the demo's two configurations).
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
        """Step 2's files (the knowledge base and every file an arm consults), written; the checks' jobs, then
        step 3's (one pool can run them all)."""
        cfg, W = self.cfg, explored["weights"]
        self.names = source_names(self.layout, explored["patterns"])
        kb_empty = not len(W) and (self.base is None or self.base.is_empty)
        self.skipped = skipped_arms(cfg.strategies, len(W), kb_empty, self.kb_in)
        arms = [s for s in cfg.strategies if s not in self.skipped]
        self.checks = plan_checks(cfg, self.layout, explored, self.names)
        self.kb, self.t_kb, kbs, files = knowledge(cfg, self.out, self.base, self.spec, explored, self.names, arms)
        jobs = self.checks.jobs + plan_target_jobs(cfg, arms, kbs, self.names, files)
        write_files(files)  # before the jobs run: they are keyed by these files' content
        return jobs

    def replay(self, jobs: list[Job], results: list[dict]) -> list[Job]:
        """The replay's job (none if the run kept no weights): run 0 of SOM advice (its frames show the map), else
        the first target run 0 (``jobs``/``results``: :meth:`targets`'s)."""
        runs = [(j.kwargs, r) for j, r in zip(jobs, results) if "strategy" in j.kwargs and j.kwargs["run"] == 0]
        som = next((r for k, r in runs if k["strategy"] == "som_advice"), None)
        if som is None:
            return plan_replay(self.cfg, runs[0][1] if runs else None)
        panel = (self.out / "knowledge_base.npz", self.out / "source_weights.npz")
        return plan_replay(self.cfg, som, panel if len(self.names) and not self.kb.is_empty else None)

    def finish(self, explored: dict, jobs: list[Job], results: list[dict], replayed: list[dict],
               times: list[JobTime], wall_s: float, workers: int, backend: str) -> dict:
        """The checks' results and the arena check, then the report and ``summary.json``; returns the summary
        (``jobs``/``results``: :meth:`targets`'s; ``replayed``: :meth:`replay`'s; ``times``: every job's, in the
        order they ran: the exploration, :meth:`targets`'s, the replay)."""
        # the report draws with matplotlib: imported when it is written, not with the study (evobot_sim.commands)
        from evobot_sim.studies.report import write_report

        cfg = self.cfg
        n = len(self.checks.jobs)
        facts = {"representation": cfg.representation, "n_features": self.spec.n_features,
                 "feature_fingerprint": self.spec.fingerprint, "wall_time_s": round(wall_s, 2),
                 "kb_build_s": round(self.t_kb, 2), "workers": workers, "backend": backend, "kb_in": self.kb_in,
                 "skipped_arms": dict(self.skipped), "control_steps": control_steps_of(explored, results)}
        checked = self.checks.results(results[:n])
        t = time.perf_counter()
        arena = close_share(self.layout, n_poses=cfg.arena_poses, seed=cfg.seed)
        facts["stages"] = stages(explored, results, n, times, {"knowledge base": self.t_kb,
                                                               "arena check": time.perf_counter() - t})
        return write_report(cfg, self.out, self.layout, self.names, explored, self.kb, jobs[n:], results[n:], arena,
                            checked, replayed[0] if replayed else None, facts)


def plan_study(cfg: RobotStudyConfig, out_dir: str | Path, kb_in: str | Path | None = None) -> StudyPlan:
    """Check every input of a study (arena, targets, ``kb_in``), then make its folder."""
    layout = resolve_layout(cfg.arena, cfg.targets)  # a bad arena file fails here, before any work
    n_env = len(layout.stimuli)
    spec = robot_spec(cfg.representation, size=layout.width, n_env=n_env)  # = the env's feature_spec
    base = (load_robot_kb(kb_in, cfg.representation, layout.width, n_env)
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
    plan, times = plan_study(cfg, out_dir, kb_in), []
    explore = plan.exploration()
    (explored,) = run_jobs([explore], plan.out, workers=1, progress=progress, desc="exploration", times=times)
    jobs = plan.targets(explored)
    results = run_jobs(jobs, plan.out, workers=workers, progress=progress, desc="source checks + target runs",
                       backend=backend, times=times)
    replayed = run_jobs(plan.replay(jobs, results), plan.out, workers=workers, progress=progress, desc="replay",
                        backend=backend, times=times)
    return plan.finish(explored, jobs, results, replayed, times, time.perf_counter() - t0, workers, backend)


def run_robot_studies(plans: list[StudyPlan], folder: str | Path, workers: int = 2, progress: bool = True,
                      backend: str = "process") -> list[dict]:
    """Several studies with their explorations, checks and target runs in one pool, and their replays in another.

    The same jobs as :func:`run_robot_study` would run for each plan (so the same results),
    cached in ``folder/jobs``; pooling keeps both cores busy while one study's exploration
    would run alone, and a study's checks and target runs start as soon as its own exploration
    is done (:func:`~evobot_sim.runner.run_jobs_then`), not after the longest exploration.  Every
    summary's ``wall_time_s`` is the whole pooled run's.
    """
    t0, t_all, t_rep = time.perf_counter(), [], []
    jobs: list[list[Job]] = [[] for _ in plans]

    def targets(k: int, explored_k: dict) -> list[Job]:
        jobs[k] = plans[k].targets(explored_k)
        return jobs[k]

    explored, results = run_jobs_then([p.exploration() for p in plans], targets, folder, workers=workers,
                                      progress=progress, desc="explorations, checks + target runs", backend=backend,
                                      times=t_all)
    t_ex, t_jobs = t_all[:len(plans)], t_all[len(plans):]
    replays = [p.replay(js, res) for p, js, res in zip(plans, jobs, results)]
    replayed = _split(run_jobs([j for js in replays for j in js], folder, workers=workers, progress=progress,
                               desc="replays", backend=backend, times=t_rep), replays)
    times = [[a, *b, *c] for a, b, c in zip(t_ex, _split(t_jobs, jobs), _split(t_rep, replays))]
    wall = time.perf_counter() - t0
    return [p.finish(e, js, res, rep, ts, wall, workers, backend)
            for p, e, js, res, rep, ts in zip(plans, explored, jobs, results, replayed, times)]


def _split(flat: list, groups: list[list]) -> list[list]:
    """``flat`` cut into consecutive pieces as long as each of ``groups``."""
    out, k = [], 0
    for g in groups:
        out.append(flat[k:k + len(g)])
        k += len(g)
    return out


def stages(explored: dict, results: list[dict], n_checks: int, times: list[JobTime], here: dict) -> dict:
    """Where a study's time went, by stage: ``[seconds, control steps]`` of its jobs where they ran (the
    exploration, the checks, the target runs, the replay; a job from the cache counts neither its seconds nor
    its steps: no physics ran for it), then the seconds of the work done ``here`` in this process (no physics
    steps counted there).  A command that knows the machine's raw rate splits each stage's physics from the
    rest (:func:`evobot_sim.robot.floor.floor_report`)."""
    k = 1 + len(results)  # times: the exploration, then the checks' and target runs' jobs, then the replay

    def wall(ts) -> float:
        return round(sum(t.wall_s for t in ts), 3)

    out = {"exploration": [wall(times[:1]), steps_run([explored], times[:1])],
           "checks": [wall(times[1:1 + n_checks]), steps_run(results[:n_checks], times[1:1 + n_checks])],
           "target runs": [wall(times[1 + n_checks:k]), steps_run(results[n_checks:], times[1 + n_checks:k])],
           "replay": [wall(times[k:]), 0]}
    return {**out, **{name: [round(s, 3), 0] for name, s in here.items()}}


def control_steps_of(explored: dict, results: list[dict]) -> int:
    """The physics control steps a study ran: the exploration's, and every check's and target run's
    (their ``steps``); the physics floor of its wall time is this over (workers × raw rate)."""
    return int(explored["steps"]) + sum(int(np.sum(r["steps"])) for r in results if "steps" in r)
