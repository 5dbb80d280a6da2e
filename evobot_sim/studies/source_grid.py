"""Do the robot's source policies work?  Source learner x representation x exploration length x seed.

Each cell is the robot study's exploration (:func:`evobot_sim.studies.robot_exploration.explore_job`)
followed by its source-policy check (:mod:`evobot_sim.studies.source_check`: each stored
source's frozen greedy policy vs random weights from the same starts, 95 % paired bootstrap
interval of the reach-rate difference).  Per cell and source it records the reach rates, the
difference and its interval, the held share of both policies, how many exploration steps
were in the source's goal (a source never entered cannot be learned), and the learner's
wall time against the exploration's.  Writes ``source_grid.csv`` and ``summary.json``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.qlearning.fqi import FQIConfig

from evobot_sim.results import versions, write_csv, write_summary
from evobot_sim.robot.floor import steps_run
from evobot_sim.robot.world import resolve_layout
from evobot_sim.runner import Job, run_jobs
from evobot_sim.studies.robot_config import RobotStudyConfig
from evobot_sim.studies.robot_exploration import explore_job
from evobot_sim.studies.study_checks import plan_study_source_check
from evobot_sim.studies.study_jobs import source_names

__all__ = ["SourceGridConfig", "run_source_grid"]


@dataclass(frozen=True)
class SourceGridConfig:
    learners: tuple[str, ...] = ("online", "fqi")
    representations: tuple[str, ...] = ("bins", "bins_gate", "tiles_gate")
    explore_s: tuple[float, ...] = (3600.0,)
    seeds: tuple[int, ...] = (0, 1, 2)
    arena: str = "evobot"
    starts: int = 40
    horizon_s: float = 60.0
    physics: str = "fast"
    # the discount of the fqi sources (the online learner keeps the paper's 0.9, shared with the targets)
    fqi_gammas: tuple[float, ...] = (0.9,)
    study: RobotStudyConfig = field(default_factory=RobotStudyConfig)

    def cells(self) -> list[RobotStudyConfig]:
        return [dataclasses.replace(self.study, arena=self.arena, seed=s, explore_s=e, source_learner=lr,
                                    representation=rep, physics=self.physics, source_starts=self.starts,
                                    source_horizon_s=self.horizon_s, strategies=("epsilon_greedy",),
                                    fqi=dataclasses.replace(self.study.fqi, gamma=g))
                for e in self.explore_s for lr in self.learners
                for g in (self.fqi_gammas if lr == "fqi" else (self.study.fqi.gamma,))
                for rep in self.representations for s in self.seeds]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _timed_explore(cfg: dict) -> dict:
    t0 = time.perf_counter()
    out = explore_job(cfg)
    out["wall_s"] = time.perf_counter() - t0
    return out


def _label(c: RobotStudyConfig) -> str:
    g = f"-g{c.fqi.gamma:g}" if c.source_learner == "fqi" and c.fqi.gamma != FQIConfig().gamma else ""
    return f"{c.source_learner}{g}-{c.representation}-{c.seed}"


def _gamma(c: RobotStudyConfig) -> float:
    """The sources' discount: FQI's own, or the paper's Q(lambda) one for the online learner."""
    return c.fqi.gamma if c.source_learner == "fqi" else c.qlambda.gamma


def run_source_grid(cfg: SourceGridConfig, out_dir, workers: int = 2, progress: bool = True) -> dict:
    out = Path(out_dir)
    layout = resolve_layout(cfg.arena)
    cells = cfg.cells()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    t_ex, t_chk = [], []
    explored = run_jobs([Job(_timed_explore, {"cfg": c.to_dict()}, _label(c))
                         for c in cells], out, workers=workers, progress=progress, desc="explorations", times=t_ex)
    names_of = [source_names(layout, e["patterns"]) for e in explored]
    plans = [plan_study_source_check(c, layout, np.asarray(e["weights"]), names) for c, e, names in zip(cells, explored, names_of)]
    flat = run_jobs([j for p in plans if p is not None for j in p.jobs], out, workers=workers, progress=progress,
                    desc="source checks", times=t_chk)  # every cell's checks in one pool
    checks, k = [], 0
    for p in plans:
        n = len(p.jobs) if p is not None else 0
        checks.append(p.result(flat[k:k + n]) if p is not None else {"tasks": {}})
        k += n
    rows, summary = [], []
    for c, e, names, chk in zip(cells, explored, names_of, checks):
        visits = {n: int((np.asarray(e["seen_at"]).reshape(-1, 3)[:, 2] == k).sum()) for k, n in enumerate(names)}
        learn_s = float(e["fqi_seconds"]) if "fqi_seconds" in e else None
        for n, t in chk["tasks"].items():
            lo, hi = t["reach_diff_ci95_paired_bootstrap"]
            row = {"learner": c.source_learner, "source_gamma": _gamma(c), "representation": c.representation,
                   "explore_s": c.explore_s,
                   "seed": c.seed, "source": n, "goal_steps": visits.get(n, 0),
                   "stored_reach": t["stored"]["reach_rate"], "random_reach": t["random"]["reach_rate"],
                   "reach_diff": t["reach_diff"], "ci_lo": lo, "ci_hi": hi, "beats_random": bool(lo > 0),
                   "stored_held": t["stored"]["held_share"], "random_held": t["random"]["held_share"],
                   "learn_s": learn_s, "explore_wall_s": float(e["wall_s"])}
            summary.append(row)
            rows.append(list(row.values()))
        for n in names:
            if n not in chk["tasks"]:  # a combined pattern (no goal of the layout) or never checked
                summary.append({"learner": c.source_learner, "source_gamma": _gamma(c), "representation": c.representation,
                                "explore_s": c.explore_s, "seed": c.seed, "source": n, "goal_steps": visits[n],
                                "checked": False})
    header = ["learner", "source_gamma", "representation", "explore_s", "seed", "source", "goal_steps", "stored_reach", "random_reach",
              "reach_diff", "ci_lo", "ci_hi", "beats_random", "stored_held", "random_held", "learn_s", "explore_wall_s"]
    write_csv(out / "source_grid.csv", header, rows)
    steps = sum(int(e["steps"]) for e in explored) + sum(int(np.sum(r["steps"])) for r in flat)
    result = {"study": "source_grid", "config": cfg.to_dict(), "rows": summary, "versions": versions(),
              "wall_time_s": round(time.perf_counter() - t0, 1), "control_steps": steps,
              "control_steps_run": steps_run(explored, t_ex) + steps_run(flat, t_chk)}  # not read from the cache
    write_summary(out, result)
    return result
