"""How far a policy reaches: the checks' reach rate against the start's path length to the goal.

The source check (:mod:`evobot_sim.studies.source_check`), the own-goal sources' check and the
planner's check each drive a policy from the same random starts for ``horizon_s`` seconds and
record, per start, its pose and whether the goal was reached.  A source that reaches its goal
only from nearby fails most random starts of a 1.76 m arena however good it is there; the
positive controls' protocol (:mod:`evobot_sim.studies.controlled_starts`) starts where they reach.
This module takes those checks' episodes, measures each start's **path length** to the
task's goal (the planner's cheapest path on the footprint-inflated occupancy grid,
:meth:`evobot_sim.robot.planner.GoalField.path_length`), and tabulates the reach share per
distance bin (:data:`BINS_M`), in ``reach_distance.csv`` and ``reach_distance.png``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from evobot_sim.results import Plot, Table
from evobot_sim.robot.planner import GoalField, OccupancyGrid
from evobot_sim.robot.model import RobotModel

__all__ = ["BINS_M", "reach_by_distance"]

BINS_M = (0.0, 0.3, 0.6, 0.9, 1.2, 1.5, math.inf)  #: the path-length bins (m)
#: the checks in a study's results (their summary keys), by the name the table gives them
CHECKS = {"sources": "source_check", "own_goal": "own_goal_check", "planner": "planner_check"}


def _starts(result: dict):
    """A check's episodes as (task, policy, x0, y0, reached): the planner's rows have no policy column."""
    if result["check"] == "planner":
        return ((e[0], "planner", e[2], e[3], e[5]) for e in result["episodes"])
    return ((e[0], e[1], e[3], e[4], e[6]) for e in result["episodes"])


def reach_by_distance(checked: dict, layout, out: Path) -> tuple[dict, list]:
    """``{check: {task: {policy: [[bin_lo, bin_hi, starts, reached], ...]}}}`` of a study's check results
    (``checked``: by summary key, None where a check did not run), and the CSV and figure to write into
    ``out`` (none when no check ran)."""
    found = {name: checked[key] for name, key in CHECKS.items() if checked.get(key) is not None}
    if not found:
        return {}, []
    grid, fields = OccupancyGrid(layout, RobotModel.load()), {}
    table, rows = {}, []
    edges = np.array(BINS_M)
    for check, result in found.items():
        table[check] = {}
        for task, policy, x0, y0, reached in _starts(result):
            if task not in fields:
                fields[task] = GoalField(grid, layout.goal(task).center)
            d = fields[task].path_length((float(x0), float(y0)))
            b = int(np.searchsorted(edges, d, side="right") - 1)
            cells = table[check].setdefault(task, {}).setdefault(policy, [[lo, hi, 0, 0] for lo, hi in
                                                                          zip(BINS_M, BINS_M[1:])])
            cells[b][2] += 1
            cells[b][3] += bool(reached)
    for check, tasks in table.items():
        for task, policies in tasks.items():
            for policy, cells in policies.items():
                rows += [[check, task, policy, lo, hi, n, k, round(k / n, 4) if n else ""] for lo, hi, n, k in cells]
    from evobot_sim import plots  # matplotlib: when the figure is drawn (evobot_sim.commands)

    out = Path(out)
    fig, ax = plots.plt.subplots(figsize=(6, 3.5))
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
    header = ["check", "task", "policy", "bin_lo_m", "bin_hi_m", "starts", "reached", "reach_share"]
    return table, [Plot(fig, out / "reach_distance.png", (Table(out / "reach_distance.csv", header, rows),))]
