"""The robot study's checks as jobs: can this setting show transfer at all?

* the **source check** (:mod:`.source_check`) of the discovered sources that are goals of the
  layout: their frozen greedy policies against random weights (:func:`plan_study_source_check`);
* the **positive controls' checks** (:func:`plan_control_checks`): the own-goal sources against
  random weights (the source check's test, from ``own_goal_starts`` starts) and the planner's own
  reach rate from the same starts (:mod:`.planner_check`).

:class:`StudyChecks` holds their jobs, which run in one pool with the target runs, and turns the
jobs' results into each check's result; the report writes them (:func:`evobot_sim.studies.report.write_report`).
The arena check needs no job (:func:`evobot_sim.studies.arena_check.close_share`).  The words:
``plan_*`` makes a check's jobs (nothing runs), ``run_*`` also runs them, ``write_*`` writes a
check's report (:mod:`.source_check`, :mod:`.planner_check`, :mod:`.arena_check`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from evobot_sim.robot.floor import steps_run
from evobot_sim.runner import Job, run_jobs
from evobot_sim.studies.planner_check import plan_planner_check
from evobot_sim.studies.robot_config import RobotStudyConfig
from evobot_sim.studies.source_check import SourceCheckPlan, plan_source_check

__all__ = ["StudyChecks", "plan_checks", "plan_control_checks", "plan_study_source_check", "run_study_source_check"]


def _env_kwargs(cfg: RobotStudyConfig) -> dict:
    """The study's env settings, for a check's episodes."""
    return dict(physics=cfg.physics, control_hz=cfg.control_hz, localization_profile=cfg.localization,
                representation=cfg.representation)


def plan_study_source_check(cfg: RobotStudyConfig, layout, W, names) -> SourceCheckPlan | None:
    """The source check of the discovered sources ``names`` (weights ``W``) that are goals of the layout
    (``cfg.arena``, resolved; None if there is none: a combined pattern such as "S1+S2" is no goal)."""
    goals = {g.name for g in layout.goals}
    keep = [k for k, n in enumerate(names) if n in goals]
    if not keep:
        return None
    return plan_source_check(W[keep], [names[k] for k in keep], arena=cfg.arena, n_starts=cfg.source_starts,
                             horizon_s=cfg.source_horizon_s, seed=cfg.seed, env_kwargs=_env_kwargs(cfg),
                             layout=layout)


def run_study_source_check(cfg: RobotStudyConfig, layout, W, names, workers: int, progress: bool, folder,
                           backend: str = "process", ran: list[int] | None = None) -> dict | None:
    """:func:`plan_study_source_check`, run (None if there is nothing to check); ``ran`` gets the control steps
    of its jobs that ran, not read from the cache (:func:`evobot_sim.robot.floor.steps_run`)."""
    plan = plan_study_source_check(cfg, layout, W, names)
    if plan is None:
        return None
    times: list = []
    results = run_jobs(plan.jobs, folder, workers=workers, progress=progress, desc="source check", backend=backend,
                       times=times)
    if ran is not None:
        ran.append(steps_run(results, times))
    return plan.result(results)


def plan_control_checks(cfg: RobotStudyConfig, layout, explored: dict) -> dict:
    """The positive controls' checks of the arms in the study, by summary key: the own-goal sources vs random
    weights (``own_goal_starts`` starts) and the planner's own reach rate from the same starts (``layout``:
    ``cfg.arena``, resolved)."""
    out = {}
    if "own_goal_source" in cfg.strategies:
        out["own_goal_check"] = plan_source_check(explored["weights_own_goal"], list(cfg.targets), arena=cfg.arena,
                                                  n_starts=cfg.own_goal_starts, horizon_s=cfg.source_horizon_s,
                                                  seed=cfg.seed, env_kwargs=_env_kwargs(cfg), layout=layout)
    if "planner_advice" in cfg.strategies:
        out["planner_check"] = plan_planner_check(list(cfg.targets), arena=cfg.arena, n_starts=cfg.own_goal_starts,
                                                  horizon_s=cfg.source_horizon_s, seed=cfg.seed,
                                                  env_kwargs=_env_kwargs(cfg))
    return out


@dataclass
class StudyChecks:
    """The study's checks, planned: the source check (None: no discovered source is a goal) and the positive
    controls' checks by summary key."""

    source: SourceCheckPlan | None = None
    controls: dict = field(default_factory=dict)

    @property
    def jobs(self) -> list[Job]:
        """Every check's jobs: the source check's, then each control's."""
        return (self.source.jobs if self.source is not None else []) + [j for p in self.controls.values()
                                                                       for j in p.jobs]

    def results(self, results: list[dict]) -> dict:
        """Each check's result by summary key (``source_check`` None without a source check), from the results
        of :attr:`jobs` in order."""
        n = len(self.source.jobs) if self.source is not None else 0
        out = {"source_check": self.source.result(results[:n]) if self.source is not None else None}
        for name, plan in self.controls.items():
            out[name] = plan.result(results[n:n + len(plan.jobs)])
            n += len(plan.jobs)
        return out


def plan_checks(cfg: RobotStudyConfig, layout, explored: dict, names) -> StudyChecks:
    """The study's checks after its exploration: the discovered sources' and the positive controls'."""
    # the positive controls need no discovered source
    return StudyChecks(plan_study_source_check(cfg, layout, explored["weights"], names),
                       plan_control_checks(cfg, layout, explored))
