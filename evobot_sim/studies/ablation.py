"""When can transfer help the robot at all?  Representation × arena × budget ablation.

The robot study of Section 4.2 (:mod:`.robot_study`) is run on a grid of settings, with
the checks that say whether a transfer result can mean anything there:

* **Representation** (``representations``): the paper's separate one-hot bins of x, y and
  heading ("bins", 803 features), conjunctive tile coding ("tiles") and a coarse table
  ("tabular"); the same agent code, :class:`~agents.features.FeatureSpec`.  With separate
  bins a linear Q is a sum of independent x, y and heading terms and cannot express
  "turn toward the goal from here"; the other two can.
* **Arena** (``arenas``): the paper-like cluttered layout and an open one with the same
  goals (``arena/evobot_open.toml``).  :func:`evobot_sim.studies.arena_check.close_share` reports
  the share of collision-free poses that count as "close" (−100, most actions gated).
* **Budget** (``budgets_s``): every target run lasts the longest budget; a shorter budget
  is the run's first part (same seeds, and nothing in a run depends on its length, so a
  300 s run *is* the first 300 s of a 600 s one — ``tests/test_robot_ablation.py``).
  Returns are reported per 100 s, over the first ``budgets_s[0]`` seconds and over the
  last ``budgets_s[0]`` seconds of the long run, so learning (or its absence) shows.
* **Source-policy check** per cell (:mod:`.source_check`): the frozen greedy policy of
  every source task from random starts, against random weights.  If no stored policy
  beats random ones, the cell's transfer comparison cannot be evaluated, and the report
  says so.

Cost: the grid is explorations (one per cell), source checks, then every cell × strategy
× run as one pool of independent jobs (two workers use both cores).  Defaults are sized
for ~15 minutes on 2 cores (``--full`` in the CLI: T1–T3 and a 30 min budget); the
explorations keep the paper's 1 h.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.qlearning.fqi import FQIConfig
from agents.som.gsom import GSOMConfig
from agents.som.knowledge_base import KnowledgeBase
from agents.qlearning.qlambda import QLambdaConfig

from evobot_sim import plots
from evobot_sim.results import mean_ci95, paired_auc, versions, write_csv, write_summary
from evobot_sim.robot.features import robot_spec
from evobot_sim.robot.floor import steps_run
from evobot_sim.robot.world import resolve_layout
from evobot_sim.runner import Job, run_jobs
from evobot_sim.studies.arena_check import close_share, write_arena_report
from evobot_sim.studies.power import protocol_measures, run_measure
from evobot_sim.studies.report import arm_of
from evobot_sim.studies.robot_config import RobotStudyConfig
from evobot_sim.studies.robot_exploration import explore_job
from evobot_sim.studies.source_check import write_source_report
from evobot_sim.studies.study_checks import run_study_source_check
from evobot_sim.studies.study_jobs import plan_target_jobs, source_names, write_arm_knowledge, write_source_weights

__all__ = ["AblationConfig", "run_ablation"]


@dataclass(frozen=True)
class AblationConfig:
    """The grid and everything each cell's study depends on (the cells share all but two fields)."""

    seed: int = 0
    representations: tuple[str, ...] = ("bins", "tiles", "tabular")
    arenas: tuple[str, ...] = ("evobot", "evobot_open")
    strategies: tuple[str, ...] = ("epsilon_greedy", "som_advice", "greedy")
    targets: tuple[str, ...] = ("T1",)
    runs: int = 10
    budgets_s: tuple[float, ...] = (300.0, 600.0)  # paper: 300 s; each run lasts the longest
    explore_s: float = 3600.0  # paper: 1 h of random exploration per cell
    epsilon: float = 0.7
    physics: str = "fast"  # 10 solver iterations: trajectory error bounded in tests/test_world.py
    localization: str = "tracked"
    source_starts: int = 10
    source_horizon_s: float = 40.0
    arena_poses: int = 5000
    source_learner: str = "online"  # "online" (the paper) or "fqi"
    fqi: FQIConfig = field(default_factory=FQIConfig)  # the fqi learner's options (its discount: --source-gamma)
    qlambda: QLambdaConfig = field(default_factory=lambda: RobotStudyConfig().qlambda)
    gsom: GSOMConfig = field(default_factory=GSOMConfig)
    kb_rule: str = "paper"  # the knowledge base's growth rule (RobotStudyConfig.kb_rule)
    kb_rho: float = 0.95
    protocol: str = "paper"  # the target protocol of every cell (RobotStudyConfig.protocol)
    start_min_m: float = RobotStudyConfig.start_min_m  # "starts": the controlled start distances and time-out
    start_max_m: float = RobotStudyConfig.start_max_m
    episode_s: float = RobotStudyConfig.episode_s

    def __post_init__(self) -> None:
        b = tuple(float(x) for x in self.budgets_s)
        if not b or min(b) <= 0 or list(b) != sorted(b):
            raise ValueError(f"budgets_s must be positive and increasing, got {self.budgets_s}")
        if self.runs < 1 or self.source_starts < 1 or self.arena_poses < 1:
            raise ValueError("runs, source_starts and arena_poses must be >= 1")
        for rep, arena in self.cells:
            self.study(rep, arena)  # validates representation, strategies, ...

    @property
    def cells(self) -> list[tuple[str, str]]:
        return [(r, a) for a in self.arenas for r in self.representations]

    @property
    def run_s(self) -> float:
        return float(max(self.budgets_s))

    def study(self, representation: str, arena: str) -> RobotStudyConfig:
        """The robot study of one cell (its exploration and target runs)."""
        return RobotStudyConfig(arena=arena, seed=self.seed, explore_s=self.explore_s, targets=tuple(self.targets),
                                runs=self.runs, run_s=self.run_s, epsilon=self.epsilon,
                                strategies=tuple(self.strategies), physics=self.physics,
                                localization=self.localization, representation=representation,
                                source_starts=self.source_starts, source_horizon_s=self.source_horizon_s,
                                arena_poses=self.arena_poses, source_learner=self.source_learner,
                                fqi=self.fqi, qlambda=self.qlambda, gsom=self.gsom, kb_rule=self.kb_rule,
                                kb_rho=self.kb_rho, protocol=self.protocol, start_min_m=self.start_min_m,
                                start_max_m=self.start_max_m, episode_s=self.episode_s)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _cell_name(rep: str, arena: str) -> str:
    return f"{arena}-{rep}"


def windows(rewards: np.ndarray, hz: float, first_s: float) -> dict:
    """Return per 100 s over the first ``first_s`` seconds, over the whole run and over its last ``first_s`` seconds.

    ``rewards`` (runs, steps) are per-step rewards; NaN steps (none in a finished run) count as missing.
    """
    n = int(round(first_s * hz))
    per100 = 100.0 * hz  # steps per 100 s
    R = np.asarray(rewards, float)
    return {"first": np.nansum(R[:, :n], axis=1) / (n / per100),
            "all": np.nansum(R, axis=1) / (R.shape[1] / per100),
            "last": np.nansum(R[:, -n:], axis=1) / (n / per100)}


def run_ablation(cfg: AblationConfig, out_dir: str | Path, workers: int = 2, progress: bool = True,
                 backend: str = "process") -> dict:
    """Run the grid; write ``ablation.csv`` / ``.png``, ``arena_check.*``, ``cells/*/`` and ``summary.json``; return the summary."""
    t0 = time.perf_counter()
    out = Path(out_dir)
    layouts = {a: resolve_layout(a, cfg.targets) for a in cfg.arenas}  # a bad arena fails here, before any work
    out.mkdir(parents=True, exist_ok=True)

    # 1. arena check: how much of the floor counts as "close"
    checks = [close_share(layouts[a], n_poses=cfg.arena_poses, seed=cfg.seed) for a in cfg.arenas]
    write_arena_report(checks, out)
    arena_check = {a: c.summary() for a, c in zip(cfg.arenas, checks)}

    # 2. one exploration per cell (paper: 1 h of random driving), all cells in one pool
    studies = {c: cfg.study(*c) for c in cfg.cells}
    t_ex, t_run, ran = [], [], []  # the jobs' times, and the control steps of the checks that ran
    explored = run_jobs([Job(explore_job, {"cfg": studies[c].to_dict()}, f"explore:{_cell_name(*c)}") for c in cfg.cells],
                        out, workers=workers, progress=progress, desc="explorations", backend=backend, times=t_ex)
    steps_ran = steps_run(explored, t_ex)
    explored = dict(zip(cfg.cells, explored))

    # 3. the knowledge base of each cell (Algorithm 1 on its source tasks) and its source-policy check
    jobs, names_of, source, check_steps = [], {}, {}, 0
    for c in cfg.cells:
        rep, arena = c
        s, e = studies[c], explored[c]
        names_of[c] = names = source_names(layouts[arena], e["patterns"])
        W = e["weights"]
        fingerprint = robot_spec(rep, size=layouts[arena].width, n_env=len(layouts[arena].stimuli)).fingerprint
        cell_dir = out / "cells" / _cell_name(*c)
        cell_dir.mkdir(parents=True, exist_ok=True)
        kb = KnowledgeBase(5, W.shape[1] // 5, fingerprint, s.gsom, seed=s.seed)
        if len(W):
            kb.build(W)
        kb.save(cell_dir / "knowledge_base.npz")
        write_source_weights(cell_dir / "source_weights.npz", W, names, e["patterns"], s.arena, s.representation,
                             fingerprint)
        if len(W):  # the cell's arms, with the controls' own knowledge bases (fixed_source, unrelated_kb)
            kbs = write_arm_knowledge(s, cell_dir, cell_dir / "knowledge_base.npz", e, names, fingerprint, s.strategies)
            jobs += plan_target_jobs(s, s.strategies, kbs, names)
        res = run_study_source_check(s, layouts[arena], W, names, workers, progress, out, backend=backend, ran=ran)
        if res is not None:
            check_steps += sum(int(e[7]) for e in res["episodes"])  # the episodes' control steps
            write_source_report(res, cell_dir)
            source[c] = {"verdict": res["verdict"], "transfer_evaluable": res["transfer_evaluable"],
                         "tasks": {n: {"stored_reach": t["stored"]["reach_rate"], "random_reach": t["random"]["reach_rate"],
                                       "reach_diff": t["reach_diff"], "reach_diff_ci95": t["reach_diff_ci95_paired_bootstrap"],
                                       "stored_return": t["stored"]["mean_return"],
                                       "random_return": t["random"]["mean_return"]}
                                   for n, t in res["tasks"].items()}}
        else:
            source[c] = {"verdict": "no source task was discovered", "transfer_evaluable": False, "tasks": {}}

    # 4. every cell x arm x run, one pool
    results = run_jobs(jobs, out, workers=workers, progress=progress, desc="target runs", backend=backend, times=t_run)
    steps_ran += sum(ran) + steps_run(results, t_run)

    # 5. report
    summary = _report(cfg, out, studies, jobs, results, source, arena_check, names_of)
    steps = (sum(int(e["steps"]) for e in explored.values()) + check_steps
             + sum(int(np.sum(r["steps"])) for r in results))  # every control step of physics the grid ran
    summary.update({"wall_time_s": round(time.perf_counter() - t0, 2), "workers": workers, "backend": backend,
                    "control_steps": steps, "control_steps_run": steps_ran})  # run: not read from the cache
    write_summary(out, summary)
    return summary


def _cell_of(job: Job) -> tuple[str, str]:
    return job.kwargs["cfg"]["representation"], job.kwargs["cfg"]["arena"]


def _report(cfg: AblationConfig, out: Path, studies, jobs, results, source, arena_check, names_of) -> dict:
    hz = studies[cfg.cells[0]].control_hz  # every cell's study shares it
    first = float(cfg.budgets_s[0])
    # the arms: the strategies, with fixed_source split per source (fixed_source:S1, ...)
    arms = list(dict.fromkeys(arm_of(j.kwargs, names_of[_cell_of(j)]) for j in jobs)) or list(cfg.strategies)
    rows, table, diffs, per_run = [], {}, {}, {}
    for c in cfg.cells:
        for st in arms:
            mine = [r for j, r in zip(jobs, results) if _cell_of(j) == c and arm_of(j.kwargs, names_of[c]) == st]
            if not mine:
                continue
            for k, target in enumerate(cfg.targets):
                w = windows(np.stack([m["rewards"][k] for m in mine]), hz, first)
                per_run[(c, st, target)] = w
                goals = np.array([m["goals"][k] for m in mine], float)
                entry = {}
                for key in ("first", "all", "last"):
                    mean, hw = mean_ci95(w[key])
                    entry[key] = [round(mean, 2), round(hw, 2)]
                entry["goals"] = round(float(goals.mean()), 2)
                for m in protocol_measures(cfg.protocol)[1:]:  # the protocol's own measures, mean and 95 % CI
                    mean, hw = mean_ci95(np.array([run_measure(r, m, k, hz) for r in mine]))
                    entry[m] = [round(mean, 3), round(hw, 3) if np.isfinite(hw) else None]
                table[f"{_cell_name(*c)}:{st}:{target}"] = entry
                rows.append([c[1], c[0], target, st, len(mine), *entry["first"], *entry["all"], *entry["last"],
                             entry["goals"], source[c]["transfer_evaluable"], arena_check[c[1]]["close_share"]])
    # SOM advice against each other strategy, per cell, target and window (Welch 95% CI over runs)
    for (c, st, target), w in per_run.items():
        ref = per_run.get((c, "som_advice", target))
        if st == "som_advice" or ref is None:
            continue
        diffs[f"{_cell_name(*c)}:som_advice-{st}:{target}"] = {
            key: [paired_auc(ref[key][:, None], w[key][:, None])[f] for f in ("diff", "diff_ci95")] for key in w}
    head = ["arena", "representation", "target", "strategy", "runs", f"return_per_100s_first_{first:g}s", "ci95",
            f"return_per_100s_all_{cfg.run_s:g}s", "ci95", f"return_per_100s_last_{first:g}s", "ci95",
            "goals_per_run", "source_beats_random", "arena_close_share"]
    write_csv(out / "ablation.csv", head, rows)
    _figure(cfg, out, rows, arms)
    return {"study": "robot_ablation", "config": cfg.to_dict(), "versions": versions(), "arena_check": arena_check,
            "source_check": {_cell_name(*c): v for c, v in source.items()}, "returns_per_100s": table,
            "som_advice_minus": diffs,
            "files": ["ablation.png", "ablation.csv", "arena_check.png", "arena_check.csv", "summary.json"]}


def _figure(cfg: AblationConfig, out: Path, rows: list, arms: list[str]) -> None:
    cells = [(a, r) for a in cfg.arenas for r in cfg.representations]
    fig, axes = plots.plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    width = 0.8 / max(1, len(arms))
    for ax, (col, label) in zip(axes, ((5, f"first {cfg.budgets_s[0]:g} s"), (9, f"last {cfg.budgets_s[0]:g} s of {cfg.run_s:g} s"))):
        for i, st in enumerate(arms):
            ys = [[r[col], r[col + 1]] for cell in cells for r in rows
                  if (r[0], r[1]) == cell and r[3] == st and r[2] == cfg.targets[0]]
            if len(ys) != len(cells):
                continue
            y = np.array(ys)
            ax.bar(np.arange(len(cells)) + (i - (len(arms) - 1) / 2) * width, y[:, 0], width, yerr=y[:, 1],
                   capsize=2, label=st)
        ax.set_xticks(range(len(cells)), [f"{a}\n{r}" for a, r in cells], fontsize=7)
        ax.set_title(f"{cfg.targets[0]}: return per 100 s, {label}", fontsize=9)
        ax.axhline(0, color="k", lw=0.5)
    axes[0].set_ylabel("return per 100 s (mean, 95% CI)")
    axes[0].legend(fontsize=7)
    plots.save(fig, out / "ablation.png")
