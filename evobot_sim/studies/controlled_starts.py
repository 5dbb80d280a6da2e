"""The robot study's "starts" protocol: target episodes from starts at a controlled distance from the goal.

The paper's robot protocol (Section 4.2) runs each target for ``run_s`` seconds in episodes that
end only at the goal, each new one from a random pose anywhere in the arena.  A policy that
reaches its goal only from nearby (the sources' reach, measured in ``reach_distance.csv``) then
spends most of a run outside the region it knows, and a run counts few goals whatever the
advice knows.  ``RobotStudyConfig(protocol="starts")`` changes only where episodes begin and
how long they may last; the learning, the arms and the budget are the paper's:

Starts (:class:`ControlledStarts`)
    every episode of a target run starts from a collision-free, not-close pose (uniform, as the
    env's own reset draws them) whose **path length** to the target's goal lies in
    ``[start_min_m, start_max_m]``: the length of the planner's cheapest path on the occupancy
    grid inflated by the URDF's footprint (:meth:`evobot_sim.robot.planner.GoalField.path_length`),
    so a start behind an obstacle counts the way round it.  The starts are drawn from their own
    generator, seeded by (seed, 18, target index, run): every arm's run ``r`` meets the same
    starts in the same order (a paired comparison), whatever it does between them.
Episodes
    an episode ends at the goal or after ``episode_s`` seconds (a time-out), then the next one
    starts; the run still ends after ``run_s`` seconds of learning.
Measures (:data:`STARTS_MEASURES`, per run and target, beside the goals per run)
    ``reach_share``: the share of the run's finished episodes (at the goal or timed out) that
    reached the goal; ``time_to_goal_s``: their mean time to the goal, a timed-out episode counted
    at ``episode_s`` (censored).  The episode cut short by the end of the run counts only if it
    reached the goal.

This is a deviation from the paper's protocol, documented in ``docs/results_robot_positive_controls.md``;
``protocol="paper"`` (the default) is unchanged bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evobot_sim.errors import InputError
from evobot_sim.results import Table, mean_ci95
from evobot_sim.robot.planner import GoalField, OccupancyGrid

__all__ = ["STARTS_MEASURES", "ControlledStarts", "episode_cap", "episode_measures", "record_starts", "starts_for",
           "starts_measure", "starts_seed", "starts_table"]

STARTS_MEASURES = ("reach_share", "time_to_goal_s")


def starts_seed(seed: int, target_index: int, run: int) -> list[int]:
    """The seed of the starts of one target run (the same for every arm)."""
    return [int(seed), 18, int(target_index), int(run)]


class ControlledStarts:
    """Draws start poses at path length ``[lo, hi]`` m from one goal of ``world`` (module docstring).

    ``world``: the env's :class:`evobot_sim.robot.world.World` (its uniform free, not-close poses);
    ``goal``: the goal's :class:`arena.layout_types.Circle`.  Calling it returns the next start ``[x, y, yaw]``.
    """

    def __init__(self, world, goal, lo: float, hi: float, rng: np.random.Generator, max_tries: int = 20_000,
                 field: GoalField | None = None):
        if not 0 <= lo < hi:
            raise InputError(f"start distances must satisfy 0 <= start_min_m < start_max_m, got {lo}, {hi}")
        self.world, self.goal, self.lo, self.hi, self.rng = world, goal, float(lo), float(hi), rng
        self.field = field if field is not None else GoalField(OccupancyGrid(world.layout, world.model), goal.center)
        self.max_tries = int(max_tries)
        self.distances: list[float] = []  # the path length of every start drawn, in order

    def __call__(self) -> np.ndarray:
        for _ in range(self.max_tries):
            pose = self.world.random_free_pose(self.rng, avoid=(self.goal,))
            d = self.field.path_length(pose[:2])
            if self.lo <= d <= self.hi:
                self.distances.append(d)
                return pose
        raise InputError(f"{self.world.layout.source}: no free start at path length {self.lo:g}-{self.hi:g} m "
                         f"from the goal at {tuple(self.goal.center)} in {self.max_tries} draws")


def starts_for(c, env, target: str, k: int, run: int, field: GoalField | None = None) -> ControlledStarts | None:
    """The starts of target ``k`` of run ``run`` under the study config ``c`` (None unless ``c.protocol == "starts"``);
    ``field``: a :class:`GoalField` to the target's goal already built on the default grid (the planner's)."""
    if c.protocol != "starts":
        return None
    return ControlledStarts(env.world, env.layout.goal(target), c.start_min_m, c.start_max_m,
                            np.random.default_rng(starts_seed(c.seed, k, run)), field=field)


def episode_cap(c, n: int) -> int:
    """The episode length cap in control steps: ``episode_s`` under "starts", else the run's ``n`` steps."""
    return c.steps(c.episode_s) if c.protocol == "starts" else n


def record_starts(out: dict, k: int, log, starts: ControlledStarts | None, cap: int, control_hz: float) -> None:
    """Target ``k``'s :data:`STARTS_MEASURES` and mean start distance into ``out`` (nothing without starts)."""
    if starts is None:
        return
    T = len(out["goals"])
    for key in (*STARTS_MEASURES, "start_distance_m"):
        out.setdefault(key, np.full(T, np.nan))
    used = log.steps[0] > 0
    out["reach_share"][k], out["time_to_goal_s"][k] = episode_measures(log.steps[0, used], log.reached[0, used], cap,
                                                                       control_hz)
    out["start_distance_m"][k] = float(np.mean(starts.distances))


def episode_measures(steps: np.ndarray, reached: np.ndarray, cap: int, control_hz: float) -> tuple[float, float]:
    """(reach share, mean time to the goal in s, censored at ``cap`` steps) of one run's episodes (module docstring)."""
    steps, reached = np.asarray(steps), np.asarray(reached, bool)
    done = reached | (steps >= cap)
    if not done.any():
        return float("nan"), float("nan")
    t = np.where(reached[done], steps[done], cap)
    return float(reached[done].mean()), float(t.mean() / control_hz)


def starts_measure(run: dict, measure: str, k: int) -> float:
    """One of :data:`STARTS_MEASURES` of a run's target ``k`` (NaN if the run was not under this protocol)."""
    if measure not in STARTS_MEASURES:
        raise ValueError(f"unknown starts measure {measure!r} (known: {', '.join(STARTS_MEASURES)})")
    if measure not in run:
        return float("nan")
    return float(np.asarray(run[measure])[k])


def starts_table(out, targets, runs: dict) -> tuple[dict, Table]:
    """Per target and arm (``runs``: each arm's target-job results): goals per run, :data:`STARTS_MEASURES` and the
    mean start distance (mean, 95 % CI over runs); ``controlled_starts.csv``."""
    table, rows = {}, []
    keys = ("goals", *STARTS_MEASURES, "start_distance_m")
    for k, t in enumerate(targets):
        table[t] = {}
        for a, mine in runs.items():
            res = [r for r in mine if "reach_share" in r]
            if not res:
                continue
            e = table[t][a] = {"runs": len(res)}
            for m in keys:
                mu, hw = mean_ci95(np.array([float(np.asarray(r[m])[k]) for r in res]))
                e[m] = [round(mu, 3), round(hw, 3) if np.isfinite(hw) else None]
            rows.append([a, t, len(res), *(v for m in keys for v in e[m])])
    return table, Table(Path(out) / "controlled_starts.csv",
                        ["arm", "target", "runs", *(f"{m}{s}" for m in keys for s in ("", "_ci95"))], rows)
