"""The world layout as data (format 1): :class:`Layout`, its parts and :class:`LayoutError`.

A layout (:mod:`arena.layout`: file schema, loading) is the arena of the paper's 2D
simulation world (Section 4.1) or of the robot (Section 4.2): its size and border
walls (:class:`Walls`), box obstacles (:class:`Box`), stimuli and goals
(:class:`Circle`: one environment-feature bit each, or a goal point S1-S3 / T1-T3) and
named tasks (:class:`Task`: the stimuli of a goal pattern), with read-only numpy views
for :mod:`arena.geometry`.  :mod:`arena.parse` builds and validates them;
:mod:`arena.layout` re-exports every public name here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

__all__ = ["LAYOUT_FORMAT_VERSION", "LayoutError", "Walls", "Box", "Circle", "Task", "Layout"]

LAYOUT_FORMAT_VERSION = 1
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
_TOL = 1e-9  # absolute slack for "inside" tests on hand-written decimals


class LayoutError(ValueError):
    """A layout that cannot be used.  The message is one line: ``<file>: <problem>``."""

    def __init__(self, source: str, problem: str) -> None:
        self.source = source
        self.problem = " ".join(str(problem).split())
        super().__init__(f"{source}: {self.problem}")


# ---------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class Walls:
    """The border walls: a band of ``thickness`` along each edge of the arena."""

    border: bool
    thickness: float = 0.0
    height: float | None = None
    colour: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class Box:
    """A named axis-aligned box obstacle: ``center`` and full ``size`` along x and y."""

    name: str
    center: tuple[float, float]
    size: tuple[float, float]
    height: float | None = None
    colour: tuple[float, float, float, float] | None = None

    @property
    def lo(self) -> np.ndarray:
        return np.asarray(self.center) - 0.5 * np.asarray(self.size)

    @property
    def hi(self) -> np.ndarray:
        return np.asarray(self.center) + 0.5 * np.asarray(self.size)


@dataclass(frozen=True)
class Circle:
    """A named point with a radius: a stimulus (one F_e bit) or a goal."""

    name: str
    center: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class Task:
    """A named task: the stimuli whose bits are 1 in its goal pattern."""

    name: str
    stimuli: tuple[str, ...]


def _frozen(a: Any, dtype=np.float64) -> np.ndarray:
    a = np.asarray(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Layout:
    """A validated world layout (see the :mod:`arena.layout` docstring for the file schema).

    The numpy views (``free_lo``, ``obstacle_lo``, ``stimulus_centers``, ...) are read-only
    arrays built once, for the batched geometry of :mod:`arena.geometry`.
    """

    source: str
    width: float
    height: float
    units: str
    walls: Walls
    obstacles: tuple[Box, ...] = ()
    stimuli: tuple[Circle, ...] = ()
    goals: tuple[Circle, ...] = ()
    tasks: tuple[Task, ...] = ()
    description: str = ""

    # ---------------------------------------------------------------- free space
    @cached_property
    def free_lo(self) -> np.ndarray:
        """Lower corner (2,) of the closed free rectangle inside the border walls."""
        t = self.walls.thickness if self.walls.border else 0.0
        return _frozen([t, t])

    @cached_property
    def free_hi(self) -> np.ndarray:
        """Upper corner (2,) of the closed free rectangle inside the border walls."""
        t = self.walls.thickness if self.walls.border else 0.0
        return _frozen([self.width - t, self.height - t])

    @cached_property
    def obstacle_lo(self) -> np.ndarray:
        """Lower corners (K, 2) of the obstacle boxes."""
        return _frozen(np.reshape([b.lo for b in self.obstacles], (-1, 2)))

    @cached_property
    def obstacle_hi(self) -> np.ndarray:
        """Upper corners (K, 2) of the obstacle boxes."""
        return _frozen(np.reshape([b.hi for b in self.obstacles], (-1, 2)))

    # ---------------------------------------------------------------- stimuli and tasks
    @property
    def stimulus_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.stimuli)

    @cached_property
    def stimulus_centers(self) -> np.ndarray:
        """Stimulus centres (S, 2)."""
        return _frozen(np.reshape([s.center for s in self.stimuli], (-1, 2)))

    @cached_property
    def stimulus_radii(self) -> np.ndarray:
        """Stimulus radii (S,)."""
        return _frozen([s.radius for s in self.stimuli])

    @property
    def task_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tasks)

    def task_pattern(self, name: str) -> np.ndarray:
        """The 0/1 environment-feature pattern (S,) of the task called ``name``."""
        for t in self.tasks:
            if t.name == name:
                return np.array([1.0 if s in t.stimuli else 0.0 for s in self.stimulus_names])
        raise KeyError(f"{self.source}: no task {name!r} (tasks: {', '.join(self.task_names) or 'none'})")

    def task_patterns(self) -> np.ndarray:
        """All task patterns (T, S), in file order (the rows of :attr:`task_names`)."""
        return np.reshape([self.task_pattern(n) for n in self.task_names], (-1, len(self.stimuli)))

    def goal(self, name: str) -> Circle:
        for g in self.goals:
            if g.name == name:
                return g
        raise KeyError(f"{self.source}: no goal {name!r}")

    def to_dict(self) -> dict:
        """Plain-data form (JSON-serialisable), for result summaries."""
        def box(b: Box) -> dict:
            return {k: v for k, v in vars(b).items() if v is not None}

        return {
            "format": LAYOUT_FORMAT_VERSION,
            "source": self.source,
            "units": self.units,
            "description": self.description,
            "size": {"width": self.width, "height": self.height},
            "walls": {k: v for k, v in vars(self.walls).items() if v is not None},
            "obstacles": [box(b) for b in self.obstacles],
            "stimuli": [vars(s).copy() for s in self.stimuli],
            "goals": [vars(g).copy() for g in self.goals],
            "tasks": {t.name: list(t.stimuli) for t in self.tasks},
        }
