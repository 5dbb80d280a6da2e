"""The scripted planner of the robot study's positive control (evobot_sim/robot/planner.py)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from arena.layout import load_layout
from evobot_sim.envs.evobot import EvoBotEnv
from evobot_sim.robot.model import RobotModel
from evobot_sim.robot.planner import GoalField, OccupancyGrid, Planner, astar

L = load_layout("evobot")


def test_the_grid_is_inflated_by_the_urdfs_footprint():
    g = OccupancyGrid(L, margin=0.0)
    assert g.inflation == RobotModel.load().footprint_radius
    free = g.centres[~g.occupied]
    assert (g.clearance[~g.occupied] >= g.inflation).all() and (g.clearance[g.occupied] < g.inflation).all()
    # a free cell's centre keeps the footprint off every wall and box
    assert (free >= np.asarray(L.free_lo) + g.inflation).all() and (free <= np.asarray(L.free_hi) - g.inflation).all()
    for b in L.obstacles:
        gap = np.maximum(np.maximum(np.asarray(b.lo) - free, free - np.asarray(b.hi)), 0.0)
        assert np.hypot(gap[:, 0], gap[:, 1]).min() >= g.inflation


@pytest.mark.parametrize("goal", ["T1", "T2", "T3"])
def test_the_goal_field_gives_astars_costs_along_free_paths(goal):
    g = OccupancyGrid(L)
    f = GoalField(g, L.goal(goal).center)
    for xy in [(0.2, 1.6), (1.6, 0.2), (1.6, 1.6), (0.2, 0.2)]:
        s = g.nearest_free(g.cell(xy))
        path, cost = astar(g, s, f.goal_cell)
        assert path[0] == s and path[-1] == f.goal_cell
        assert cost == pytest.approx(f.cost[s], rel=1e-9)
        walk = f.path(s)
        assert walk[-1] == f.goal_cell and not any(g.occupied[c] for c in walk)
        assert all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1 for a, b in zip(walk, walk[1:]))


def test_the_planner_reaches_every_target_from_fixed_starts_without_touching_an_obstacle():
    """Seeded starts (reset seeds) on T1-T3; at every step no contact between the robot and a wall or box, and
    the robot never held by the gating (the planner picks only safe actions)."""
    for task in ("T1", "T2", "T3"):
        env = EvoBotEnv(arena="evobot", task=task, tasks=(), terminate_on_goal=True, max_episode_steps=240,
                        physics="fast")
        planner = Planner.for_task(env.layout, task)
        w = env.world
        try:
            for seed in (3, 17, 29):
                _, info = env.reset(seed=seed)
                start = info["pose"][:2].copy()
                for _ in range(240):
                    _, _, term, trunc, info = env.step(planner.act(info["estimate"], info["safe_mask"]))
                    assert not info["held"]
                    for body in w.static_ids[1:]:  # walls and obstacles (not the floor)
                        assert not p.getContactPoints(w.robot.body_id, body, physicsClientId=w.client_id), (task, seed)
                        near = p.getClosestPoints(w.robot.body_id, body, 0.05, physicsClientId=w.client_id)
                        assert all(c[8] > 0 for c in near), (task, seed)
                    if term or trunc:
                        break
                assert term, f"{task} not reached from {start} (seed {seed})"
                assert math.dist(info["estimate"][:2], env.layout.goal(task).center) <= env.layout.goal(task).radius
        finally:
            env.close()


def test_the_pursuit_turns_toward_the_path_and_respects_the_safe_actions():
    pl = Planner.for_task(L, "T2")  # T2 at (1.40, 1.00)
    x, y = 1.40, 0.70  # straight below the goal, a clear line up
    assert pl.act((x, y, math.pi / 2)) == 0  # facing it: straight
    assert pl.act((x, y, math.pi / 2 - 0.3)) == 1  # a little to the right of it: curve left
    assert pl.act((x, y, -math.pi / 2)) in (3, 4)  # facing away: spin
    only_right = np.array([False, False, True, False, True])
    assert pl.act((x, y, math.pi / 2 - 0.3), only_right) in (2, 4)


@pytest.mark.parametrize("name", ["evobot", "evobot_open"])
def test_the_grids_edge_costs_at_once_are_the_neighbours_costs_bit_for_bit(name):
    from evobot_sim.robot.planner import _MOVES, _edge_costs

    grid = OccupancyGrid(load_layout(name), RobotModel.load())
    want = np.full((len(_MOVES), grid.nx, grid.ny), np.inf)
    for i in range(grid.nx):
        for j in range(grid.ny):
            if not grid.occupied[i, j]:
                for (a, b), cost in grid.neighbours((i, j)):
                    want[_MOVES.index((a - i, b - j)), i, j] = cost
    got = _edge_costs(grid)
    assert got.tobytes() == want.tobytes()
    assert np.isfinite(got).sum() > 0.5 * got.size and not np.isfinite(got[:, grid.occupied]).any()
