"""The layout file's TOML parser and validator (format 1; schema in :mod:`arena.layout`).

:class:`Parser` turns the dictionary :mod:`tomllib` reads into a validated
:class:`arena.layout.Layout`; every failure is a one-line :class:`arena.layout.LayoutError`
``<file>: <problem>``.  Split out of :mod:`arena.layout` (module-size guide); the public
entry points stay there (:func:`arena.layout.loads_layout`, :func:`arena.layout.load_layout`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .geometry import box_inside_rect, inside_rect, point_box_distance
from .layout_types import (_NAME, _TOL, LAYOUT_FORMAT_VERSION, Box, Circle, Layout, LayoutError, Task,
                           Walls)

__all__ = ["Parser"]


class Parser:
    """Turns the TOML dictionary into a :class:`Layout`, failing with one-line messages."""

    def __init__(self, source: str) -> None:
        self.src = source

    def fail(self, problem: str) -> None:
        raise LayoutError(self.src, problem)

    def table(self, d: Any, where: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
        if not isinstance(d, dict):
            self.fail(f"{where} must be a table, got {_tname(d)}")
        unknown = sorted(set(d) - set(required) - set(optional))
        if unknown:
            allowed = ", ".join(sorted(required + optional))
            self.fail(f"unknown key {unknown[0]!r} in {where} (allowed: {allowed})")
        missing = [k for k in required if k not in d]
        if missing:
            self.fail(f"missing key {missing[0]!r} in {where}")
        return d

    def number(self, v: Any, where: str, positive: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f"{where} must be a number, got {_tname(v)}")
        x = float(v)
        if not math.isfinite(x):
            self.fail(f"{where} must be finite, got {x}")
        if positive and x <= 0:
            self.fail(f"{where} must be positive, got {_fmt(x)}")
        return x

    def pair(self, v: Any, where: str, positive: bool = False) -> tuple[float, float]:
        if not isinstance(v, list) or len(v) != 2:
            self.fail(f"{where} must be a list of 2 numbers [x, y], got {_tname(v)}")
        return (self.number(v[0], f"{where}[0]", positive), self.number(v[1], f"{where}[1]", positive))

    def string(self, v: Any, where: str) -> str:
        if not isinstance(v, str):
            self.fail(f"{where} must be a string, got {_tname(v)}")
        return v

    def name(self, v: Any, where: str) -> str:
        s = self.string(v, where)
        if not _NAME.match(s):
            self.fail(f"{where} {s!r} is not a valid name (letters, digits, '_', '.', '-')")
        return s

    def colour(self, v: Any, where: str) -> tuple[float, float, float, float]:
        if not isinstance(v, list) or len(v) != 4:
            self.fail(f"{where} must be a list of 4 numbers [r, g, b, a], got {_tname(v)}")
        c = tuple(self.number(x, f"{where}[{i}]") for i, x in enumerate(v))
        if any(x < 0 or x > 1 for x in c):
            self.fail(f"{where} components must lie in [0, 1], got {list(c)}")
        return c  # type: ignore[return-value]

    def array_of_tables(self, v: Any, key: str) -> list:
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            self.fail(f"{key} must be an array of tables ([[{key}]]), got {_tname(v)}")
        return v

    # ---------------------------------------------------------------- sections
    def parse(self, d: dict) -> Layout:
        top = self.table(d, "the top level", ("units", "size", "walls"),
                         ("format", "description", "obstacles", "stimuli", "goals", "tasks"))
        fmt = top.get("format", LAYOUT_FORMAT_VERSION)
        if isinstance(fmt, bool) or fmt != LAYOUT_FORMAT_VERSION:
            self.fail(f"unsupported format {fmt!r} (this version reads format {LAYOUT_FORMAT_VERSION})")
        units = self.string(top["units"], "units")
        if not units.strip():
            self.fail("units must not be empty")
        description = self.string(top.get("description", ""), "description")
        size = self.table(top["size"], "[size]", ("width", "height"))
        W = self.number(size["width"], "size.width", positive=True)
        H = self.number(size["height"], "size.height", positive=True)
        walls = self.walls(top["walls"], W, H)
        obstacles = tuple(self.box(b, i) for i, b in enumerate(self.array_of_tables(top.get("obstacles", []), "obstacles")))
        stimuli = tuple(self.circle(c, i, "stimulus") for i, c in enumerate(self.array_of_tables(top.get("stimuli", []), "stimuli")))
        goals = tuple(self.circle(c, i, "goal") for i, c in enumerate(self.array_of_tables(top.get("goals", []), "goals")))
        for kind, items in (("obstacle", obstacles), ("stimulus", stimuli), ("goal", goals)):
            seen: set[str] = set()
            for it in items:
                if it.name in seen:
                    self.fail(f"duplicate {kind} name {it.name!r}")
                seen.add(it.name)
        tasks = self.tasks(top.get("tasks", {}), [s.name for s in stimuli])
        layout = Layout(self.src, W, H, units, walls, obstacles, stimuli, goals, tasks, description)
        self.check_geometry(layout)
        return layout

    def walls(self, v: Any, W: float, H: float) -> Walls:
        w = self.table(v, "[walls]", ("border",), ("thickness", "height", "colour"))
        if not isinstance(w["border"], bool):
            self.fail(f"walls.border must be true or false, got {_tname(w['border'])}")
        height = self.number(w["height"], "walls.height", positive=True) if "height" in w else None
        colour = self.colour(w["colour"], "walls.colour") if "colour" in w else None
        if not w["border"]:
            if "thickness" in w:
                self.fail("walls.thickness is set but walls.border is false")
            return Walls(False, 0.0, height, colour)
        if "thickness" not in w:
            self.fail("missing key 'thickness' in [walls] (required when border = true)")
        t = self.number(w["thickness"], "walls.thickness", positive=True)
        if 2 * t >= min(W, H):
            self.fail(f"walls.thickness {_fmt(t)} leaves no free space in a {_fmt(W)} x {_fmt(H)} arena")
        return Walls(True, t, height, colour)

    def box(self, v: dict, i: int) -> Box:
        where = f"obstacles[{i}]"
        if isinstance(v.get("name"), str) and _NAME.match(v["name"]):
            where = f"obstacle {v['name']!r}"
        b = self.table(v, where, ("name", "center", "size"), ("height", "colour"))
        return Box(
            self.name(b["name"], f"{where} name"),
            self.pair(b["center"], f"{where} center"),
            self.pair(b["size"], f"{where} size", positive=True),
            self.number(b["height"], f"{where} height", positive=True) if "height" in b else None,
            self.colour(b["colour"], f"{where} colour") if "colour" in b else None,
        )

    def circle(self, v: dict, i: int, kind: str) -> Circle:
        where = f"{'stimuli' if kind == 'stimulus' else 'goals'}[{i}]"
        if isinstance(v.get("name"), str) and _NAME.match(v["name"]):
            where = f"{kind} {v['name']!r}"
        c = self.table(v, where, ("name", "center", "radius"))
        return Circle(
            self.name(c["name"], f"{where} name"),
            self.pair(c["center"], f"{where} center"),
            self.number(c["radius"], f"{where} radius", positive=True),
        )

    def tasks(self, v: Any, stimulus_names: list[str]) -> tuple[Task, ...]:
        if not isinstance(v, dict):
            self.fail(f"[tasks] must be a table of name = [stimulus names], got {_tname(v)}")
        out, patterns = [], {}
        for name, stim in v.items():
            self.name(name, "task name")
            where = f"task {name!r}"
            if not isinstance(stim, list) or not stim or not all(isinstance(s, str) for s in stim):
                self.fail(f"{where} must be a non-empty list of stimulus names, got {_tname(stim)}")
            for s in stim:
                if s not in stimulus_names:
                    known = ", ".join(stimulus_names) or "none"
                    self.fail(f"{where} names unknown stimulus {s!r} (stimuli: {known})")
            if len(set(stim)) != len(stim):
                self.fail(f"{where} lists a stimulus twice")
            key = frozenset(stim)
            if key in patterns:
                self.fail(f"tasks {patterns[key]!r} and {name!r} have the same stimuli")
            patterns[key] = name
            out.append(Task(name, tuple(stim)))
        return tuple(out)

    # ---------------------------------------------------------------- geometry
    def check_geometry(self, L: Layout) -> None:
        arena_lo, arena_hi = np.zeros(2) - _TOL, np.array([L.width, L.height]) + _TOL
        free_lo, free_hi = L.free_lo - _TOL, L.free_hi + _TOL
        size = f"{_fmt(L.width)} x {_fmt(L.height)}"
        for b in L.obstacles:
            if not box_inside_rect(b.lo, b.hi, arena_lo, arena_hi):
                self.fail(f"obstacle {b.name!r} (x {_fmt(b.lo[0])}..{_fmt(b.hi[0])}, y {_fmt(b.lo[1])}..{_fmt(b.hi[1])}) "
                          f"is not inside the {size} arena")
        lo, hi = L.obstacle_lo, L.obstacle_hi
        for kind, items in (("stimulus", L.stimuli), ("goal", L.goals)):
            for c in items:
                p = np.asarray([c.center])
                where = f"{kind} {c.name!r} centre ({_fmt(c.center[0])}, {_fmt(c.center[1])})"
                if not inside_rect(p, arena_lo, arena_hi)[0]:
                    self.fail(f"{where} is outside the {size} arena")
                if not inside_rect(p, free_lo, free_hi)[0]:
                    self.fail(f"{where} lies inside the border wall")
                if not len(L.obstacles):
                    continue
                if kind == "stimulus":
                    hit = np.all((p > lo) & (p < hi), axis=1)  # centre strictly inside box k
                    if hit.any():
                        self.fail(f"obstacle {L.obstacles[int(np.argmax(hit))].name!r} overlaps the centre of stimulus {c.name!r}")
                else:
                    hit = point_box_distance(p, lo, hi)[0] < c.radius - _TOL
                    if hit.any():
                        self.fail(f"obstacle {L.obstacles[int(np.argmax(hit))].name!r} overlaps goal {c.name!r}")


def _tname(v: Any) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if isinstance(v, str):
        return f"the string {v!r}"
    return f"{type(v).__name__} {v!r}"


def _fmt(x: float) -> str:
    return f"{x:g}"
