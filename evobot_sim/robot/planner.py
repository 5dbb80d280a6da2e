"""A scripted driver to a goal of the arena: A* on an inflated occupancy grid, pure pursuit on the EKF pose.

The positive control of the robot study (Section 4.2): a policy that certainly knows where
the target's goal is, used as the advice of an arm (``planner_advice``) and checked on its own
(:mod:`evobot_sim.studies.planner_check`).  It uses only what the learner's features see, the
EKF estimate, plus the arena layout and the robot's geometry:

Grid (:class:`OccupancyGrid`)
    square cells of ``resolution`` m over the arena; a cell is occupied when its centre lies
    within the robot's footprint radius (read from the URDF by
    :class:`evobot_sim.robot.model.RobotModel`, the only source of the robot's size) plus
    ``margin`` of a wall or an obstacle box.  Free cells closer than ``keep_off`` to an
    obstacle cost more to cross (``keep_off_weight`` × the shortfall, per metre), so paths
    keep off the walls where the arena leaves room: the paper's −100 "close" state is any IR
    range ≤ 0.30 m (:data:`evobot_sim.robot.gating.CLOSE_RANGE_M`).
Paths
    :func:`astar` finds a cheapest 8-connected path between two cells (octile heuristic,
    admissible since every step costs at least its length).  :class:`GoalField` is the same
    search run backwards from the goal over the whole grid (Dijkstra): every cell's cost to
    go and its next cell, so the path from wherever the robot is costs one lookup per
    control step (a re-plan each step) and equals an A* path's cost.
Controller (:class:`Planner`)
    pure pursuit: the lookahead point lies ``lookahead`` m along the path from the estimate's
    cell; the action is the one of the paper's five whose ideal heading change over one
    control step (the track speeds of :mod:`evobot_sim.robot.drive`, the URDF's track width)
    leaves the smallest heading error to it, with a small preference for moving forward.
    The gating is respected: when the robot is close, only the safe actions
    (``info["safe_mask"]``, :mod:`evobot_sim.robot.gating`) are candidates, so the planner is
    never held.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from arena import geometry
from evobot_sim.robot.drive import TRACK_SPEEDS_MM_S, Action, body_twist
from evobot_sim.robot.gating import CLOSE_RANGE_M
from evobot_sim.robot.model import RobotModel

__all__ = ["GoalField", "OccupancyGrid", "Planner", "astar"]

_MOVES = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


class OccupancyGrid:
    """The arena as cells (module docstring): ``occupied`` (nx, ny) bool, ``clearance`` (nx, ny) m to the nearest
    wall or obstacle face, ``weight`` (nx, ny) the cost per metre of crossing a free cell."""

    def __init__(self, layout, model: RobotModel | None = None, resolution: float = 0.02, margin: float = 0.02,
                 keep_off: float = CLOSE_RANGE_M, keep_off_weight: float = 8.0):
        model = model if model is not None else RobotModel.load()
        self.layout, self.resolution = layout, float(resolution)
        self.inflation = float(model.footprint_radius) + float(margin)
        self.nx, self.ny = int(math.ceil(layout.width / resolution)), int(math.ceil(layout.height / resolution))
        ix, iy = np.meshgrid(np.arange(self.nx), np.arange(self.ny), indexing="ij")
        self.centres = np.stack([(ix + 0.5) * resolution, (iy + 0.5) * resolution], axis=-1)  # (nx, ny, 2)
        p = self.centres.reshape(-1, 2)
        lo, hi = np.asarray(layout.free_lo), np.asarray(layout.free_hi)
        d = np.minimum(np.minimum(p - lo, hi - p).min(axis=1), np.inf)  # to the border walls (negative outside)
        if len(layout.obstacles):
            d = np.minimum(d, geometry.point_box_distance(p, layout.obstacle_lo, layout.obstacle_hi).min(axis=1))
        self.clearance = d.reshape(self.nx, self.ny)
        self.occupied = self.clearance < self.inflation
        short = np.clip(keep_off - self.clearance, 0.0, None) / keep_off
        self.weight = 1.0 + keep_off_weight * short

    def cell(self, xy) -> tuple[int, int]:
        """The cell holding the point ``xy`` (clamped into the grid)."""
        i = min(max(int(xy[0] / self.resolution), 0), self.nx - 1)
        j = min(max(int(xy[1] / self.resolution), 0), self.ny - 1)
        return i, j

    def centre(self, c: tuple[int, int]) -> np.ndarray:
        return self.centres[c]

    def neighbours(self, c: tuple[int, int]):
        """(cell, cost) of the free 8-neighbours of ``c``: step length × the mean weight of the two cells."""
        i, j = c
        for di, dj in _MOVES:
            a, b = i + di, j + dj
            if 0 <= a < self.nx and 0 <= b < self.ny and not self.occupied[a, b]:
                if di and dj and (self.occupied[i + di, j] or self.occupied[i, j + dj]):
                    continue  # no corner cutting
                step = self.resolution * (math.sqrt(2.0) if di and dj else 1.0)
                yield (a, b), step * 0.5 * (self.weight[i, j] + self.weight[a, b])

    def nearest_free(self, c: tuple[int, int]) -> tuple[int, int]:
        """``c`` if free, else the free cell whose centre is nearest to ``c``'s."""
        if not self.occupied[c]:
            return c
        free = np.argwhere(~self.occupied)
        k = int(np.argmin(((free - np.array(c)) ** 2).sum(axis=1)))
        return int(free[k, 0]), int(free[k, 1])


def astar(grid: OccupancyGrid, start: tuple[int, int], goal: tuple[int, int]) -> tuple[list, float]:
    """A cheapest path of free cells from ``start`` to ``goal`` and its cost ([], inf if there is none)."""
    h = lambda c: grid.resolution * (max(abs(c[0] - goal[0]), abs(c[1] - goal[1])) + (math.sqrt(2) - 1)  # noqa: E731
                                     * min(abs(c[0] - goal[0]), abs(c[1] - goal[1])))
    g, parent, done = {start: 0.0}, {start: None}, set()
    heap = [(h(start), 0.0, start)]
    while heap:
        _, gc, c = heapq.heappop(heap)
        if c in done:
            continue
        if c == goal:
            path = [c]
            while parent[path[-1]] is not None:
                path.append(parent[path[-1]])
            return path[::-1], gc
        done.add(c)
        for n, cost in grid.neighbours(c):
            if gc + cost < g.get(n, math.inf):
                g[n], parent[n] = gc + cost, c
                heapq.heappush(heap, (gc + cost + h(n), gc + cost, n))
    return [], math.inf


class GoalField:
    """Every free cell's cost to go to ``goal`` (x, y) and its next cell on a cheapest path (module docstring).

    The backward search is run as synchronous relaxation sweeps over the whole grid (Bellman–Ford on the
    8-connected grid, numpy-vectorised), to convergence: the costs of :func:`astar`'s paths."""

    def __init__(self, grid: OccupancyGrid, goal):
        self.grid, self.goal = grid, np.asarray(goal, float)
        g = grid.nearest_free(grid.cell(goal))
        self.goal_cell = g
        nx, ny = grid.nx, grid.ny
        edge = _edge_costs(grid)  # (8, nx, ny): cost of the move m out of each cell (inf where not allowed)
        cost = np.full((nx, ny), np.inf)
        cost[g] = 0.0
        pad = np.full((nx + 2, ny + 2), np.inf)
        for _ in range(nx * ny):
            pad[1:-1, 1:-1] = cost
            via = np.stack([edge[m] + pad[1 + di:1 + di + nx, 1 + dj:1 + dj + ny] for m, (di, dj) in enumerate(_MOVES)])
            new = np.minimum(cost, via.min(axis=0))
            new[g] = 0.0
            if np.array_equal(new, cost):
                break
            cost = new
        pad[1:-1, 1:-1] = cost
        via = np.stack([edge[m] + pad[1 + di:1 + di + nx, 1 + dj:1 + dj + ny] for m, (di, dj) in enumerate(_MOVES)])
        best = via.argmin(axis=0)
        moves = np.array(_MOVES)
        ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        self.cost = cost
        self.next = np.stack([ix + moves[best, 0], iy + moves[best, 1]], axis=-1)
        self.next[~np.isfinite(cost)] = -1
        self.next[g] = g

    def path_length(self, xy) -> float:
        """The length in m of the field's path from ``xy`` to the goal (inf where the goal is out of reach):
        from ``xy`` to its cell's successor, along the cells' centres, then to the goal point."""
        cells = self.path(self.grid.cell(xy))
        if cells[-1] != self.goal_cell:
            return math.inf
        pts = [np.asarray(xy, float), *(self.grid.centre(c) for c in cells[1:]), self.goal]
        return float(sum(math.dist(a, b) for a, b in zip(pts, pts[1:])))

    def path(self, start: tuple[int, int], max_len: int = 100_000) -> list:
        """The cells from ``start`` (or its nearest free cell) to the goal cell, following the field."""
        c = self.grid.nearest_free(start)
        out = [c]
        while c != self.goal_cell and len(out) < max_len:
            n = tuple(int(v) for v in self.next[c])
            if n[0] < 0:
                return out  # unreachable from here
            out.append(n)
            c = n
        return out


def _edge_costs(grid: OccupancyGrid) -> np.ndarray:
    """(8, nx, ny): the cost of each move of :data:`_MOVES` out of every cell, as :meth:`OccupancyGrid.neighbours`
    gives it (the same arithmetic, a whole grid at once; inf where the move is not allowed)."""
    nx, ny, occ, w = grid.nx, grid.ny, grid.occupied, grid.weight
    pad = np.ones((nx + 2, ny + 2), bool)  # outside the grid: occupied
    pad[1:-1, 1:-1] = occ
    wpad = np.zeros((nx + 2, ny + 2))
    wpad[1:-1, 1:-1] = w

    def shifted(a, di, dj):  # a[i + di, j + dj] for every cell (i, j)
        return a[1 + di:1 + di + nx, 1 + dj:1 + dj + ny]

    out = np.full((len(_MOVES), nx, ny), np.inf)
    for m, (di, dj) in enumerate(_MOVES):
        ok = ~occ & ~shifted(pad, di, dj)
        if di and dj:
            ok &= ~shifted(pad, di, 0) & ~shifted(pad, 0, dj)  # no corner cutting
        step = grid.resolution * (math.sqrt(2.0) if di and dj else 1.0)
        out[m][ok] = (step * 0.5 * (w + shifted(wpad, di, dj)))[ok]
    return out


def _heading_changes(model: RobotModel, control_hz: float) -> np.ndarray:
    """The ideal yaw change (rad) of each action over one control step, and whether it moves forward."""
    dyaw = np.zeros(len(Action))
    fwd = np.zeros(len(Action))
    for a in Action:
        v, w = body_twist(TRACK_SPEEDS_MM_S[a], model.track_width)
        dyaw[int(a)], fwd[int(a)] = w / control_hz, v > 0
    return np.stack([dyaw, fwd])


class Planner:
    """The scripted driver to one goal: :meth:`act` maps the EKF estimate and the safe actions to an action."""

    def __init__(self, layout, goal, model: RobotModel | None = None, control_hz: float = 3.0,
                 lookahead: float = 0.12, forward_bonus: float = 0.05, grid: OccupancyGrid | None = None):
        model = model if model is not None else RobotModel.load()
        self.grid = grid if grid is not None else OccupancyGrid(layout, model)
        self.field = GoalField(self.grid, goal)
        self.lookahead, self.forward_bonus = float(lookahead), float(forward_bonus)
        self._dyaw, self._fwd = _heading_changes(model, control_hz)

    @classmethod
    def for_task(cls, layout, task: str, **kw) -> "Planner":
        return cls(layout, layout.goal(task).center, **kw)

    def target_point(self, xy) -> np.ndarray:
        """The pure-pursuit point: ``lookahead`` m along the path from the estimate (the goal near the end)."""
        f, grid = self.field, self.grid
        c = grid.nearest_free(grid.cell(xy))
        p0, travelled = np.asarray(xy, float), 0.0
        while c != f.goal_cell:
            n = tuple(int(v) for v in f.next[c])
            if n[0] < 0:
                break
            travelled = math.dist(p0, grid.centre(n))
            c = n
            if travelled >= self.lookahead:
                return grid.centre(c)
        return f.goal.copy()

    def act(self, estimate, safe_mask=None) -> int:
        """The action toward the pursuit point (module docstring), among the safe ones when ``safe_mask`` is given."""
        x, y, yaw = (float(v) for v in np.asarray(estimate, float)[:3])
        tx, ty = self.target_point((x, y))
        alpha = math.atan2(ty - y, tx - x) - yaw
        err = np.abs((alpha - self._dyaw + math.pi) % (2 * math.pi) - math.pi) - self.forward_bonus * self._fwd
        if safe_mask is not None:
            err = np.where(np.asarray(safe_mask, bool), err, np.inf)
        return int(np.argmin(err))
