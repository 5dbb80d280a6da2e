"""How far a policy reaches: the checks' reach rate against the start's path length to the goal.

The source check (:mod:`evobot_sim.studies.source_check`), the own-goal sources' check and the
planner's check each drive a policy from the same random starts for ``horizon_s`` seconds and
record, per start, its pose and whether the goal was reached.  A source that reaches its goal
only from nearby fails most random starts of a 1.76 m arena however good it is there; the
positive controls' protocol (:mod:`evobot_sim.studies.controlled_starts`) starts where they reach.
This module reads those episode files back, measures each start's **path length** to the
task's goal (the planner's cheapest path on the footprint-inflated occupancy grid,
:meth:`evobot_sim.robot.planner.GoalField.path_length`), and tabulates the reach share per
distance bin (:data:`BINS_M`), in ``reach_distance.csv`` and ``reach_distance.png``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from evobot_sim.results import write_plot
from evobot_sim.robot.planner import GoalField, OccupancyGrid
from evobot_sim.robot.model import RobotModel

__all__ = ["BINS_M", "reach_by_distance"]

BINS_M = (0.0, 0.3, 0.6, 0.9, 1.2, 1.5, math.inf)  #: the path-length bins (m)
#: the checks' episode files in a study folder, by the check's name
CHECKS = {"sources": "source_check_episodes.csv", "own_goal": "own_goal_check/source_check_episodes.csv",
          "planner": "planner_check/planner_check_episodes.csv"}


def _episodes(path: Path) -> list[dict]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def reach_by_distance(out: Path, layout) -> dict:
    """``{check: {task: {policy: [[bin_lo, bin_hi, starts, reached], ...]}}}`` of the study folder ``out``'s checks;
    writes the CSV and the figure (nothing when no check ran)."""
    out = Path(out)
    found = {name: out / rel for name, rel in CHECKS.items() if (out / rel).is_file()}
    if not found:
        return {}
    grid, fields = OccupancyGrid(layout, RobotModel.load()), {}
    table, rows = {}, []
    edges = np.array(BINS_M)
    for check, path in found.items():
        table[check] = {}
        for e in _episodes(path):
            task, policy = e["task"], e.get("policy", "planner")
            if task not in fields:
                fields[task] = GoalField(grid, layout.goal(task).center)
            d = fields[task].path_length((float(e["x0"]), float(e["y0"])))
            b = int(np.searchsorted(edges, d, side="right") - 1)
            cells = table[check].setdefault(task, {}).setdefault(policy, [[lo, hi, 0, 0] for lo, hi in
                                                                          zip(BINS_M, BINS_M[1:])])
            cells[b][2] += 1
            cells[b][3] += e["reached"] == "True"
    for check, tasks in table.items():
        for task, policies in tasks.items():
            for policy, cells in policies.items():
                rows += [[check, task, policy, lo, hi, n, k, round(k / n, 4) if n else ""] for lo, hi, n, k in cells]
    import matplotlib.pyplot as plt  # lazy: matplotlib is heavy (commands/__init__.py)

    fig, ax = plt.subplots(figsize=(6, 3.5))
    mids = [(lo + min(hi, lo + 0.3)) / 2 for lo, hi in zip(BINS_M, BINS_M[1:])]
    for check, tasks in table.items():
        for task, policies in tasks.items():
            for policy, cells in policies.items():
                if policy == "random":
                    continue
                share = [k / n if n else np.nan for _, _, n, k in cells]
                ax.plot(mids, share, marker="o", lw=1, label=f"{check} {task}")
    ax.set_xlabel("path length from the start to the goal (m)")
    ax.set_ylabel("reach share")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=6, ncol=3)
    write_plot(fig, out / "reach_distance.png",
               (out / "reach_distance.csv", ["check", "task", "policy", "bin_lo_m", "bin_hi_m", "starts", "reached",
                                             "reach_share"], rows))
    return table
