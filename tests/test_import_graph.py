"""The three packages import one way: no module imports itself through a chain.

The graph is read from the source with :mod:`ast` (every ``import`` statement, including
those inside functions), so a lazy import that closes a circle counts too.  A package's
``__init__`` imports nothing of its own package except what it names, and ``agents`` /
``arena`` never import ``evobot_sim`` (or pybullet: agents stay physics-free).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agents", "arena", "evobot_sim")


def module_files() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            parts = p.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = p
    return mods


def imports_of(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    """Modules of the three packages that ``name`` imports (``from pkg import sub`` → pkg.sub)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in mods]
            targets = subs if subs and len(subs) == len(node.names) else [mod, *subs]
        else:
            continue
        out.update(t for t in targets if t in mods and t != name)
    return out


def import_graph() -> dict[str, set[str]]:
    mods = module_files()
    return {name: imports_of(name, path, mods) for name, path in mods.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` as [a, b, ..., a], or None (iterative DFS, three colours)."""
    colour = dict.fromkeys(graph, 0)  # 0 new, 1 on the stack, 2 done
    for start in sorted(graph):
        if colour[start]:
            continue
        stack, path = [(start, iter(sorted(graph[start])))], [start]
        colour[start] = 1
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                colour[node] = 2
                stack.pop()
                path.pop()
            elif colour[child] == 1:
                return path[path.index(child):] + [child]
            elif colour[child] == 0:
                colour[child] = 1
                stack.append((child, iter(sorted(graph[child]))))
                path.append(child)
    return None


def test_cycle_finder_sees_a_lazy_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_imports_are_read_inside_functions(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from agents.som import gsom\n    import evobot_sim.cli\n")
    mods = {"agents.som.gsom": src, "evobot_sim.cli": src, "x.m": src}
    assert imports_of("x.m", src, mods) == {"agents.som.gsom", "evobot_sim.cli"}


def test_no_import_cycles():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


@pytest.mark.parametrize("pkg", ["agents", "arena"])
def test_lower_packages_never_import_the_bench(pkg):
    graph = import_graph()
    bad = {m: sorted(d for d in deps if d.startswith("evobot_sim")) for m, deps in graph.items()
           if m.split(".")[0] == pkg}
    assert not {m: d for m, d in bad.items() if d}
    for p in (ROOT / pkg).rglob("*.py"):
        assert "pybullet" not in p.read_text(), f"{p} mentions pybullet"


def test_package_faces_are_thin():
    """Each package ``__init__`` has a docstring and no functions or classes."""
    for name, path in module_files().items():
        if path.name != "__init__.py":
            continue
        tree = ast.parse(path.read_text())
        assert ast.get_docstring(tree), f"{path} has no docstring"
        assert not [n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))], path


# The parts of the bench and which others each may import (README, "Layout"): lower parts never
# import higher ones, so e.g. the robot never needs the studies and the 2D study never needs PyBullet.
SHARED = {"evobot_sim", "evobot_sim.errors", "evobot_sim.plots", "evobot_sim.results", "evobot_sim.render",
          "evobot_sim.render_panel", "evobot_sim.runner", "evobot_sim.strategy_registry"}
MAY_IMPORT = {
    "evobot_sim.robot": {"agents", "arena", "evobot_sim.errors"},
    "evobot_sim.paper2d": {"agents", "arena"} | SHARED - {"evobot_sim.render", "evobot_sim.render_panel"},
    # the four-room world is a second task family: agents (public names only) and arena, never the robot
    "evobot_sim.fourroom": {"agents", "arena"} | SHARED,
    "evobot_sim.envs": {"agents", "arena", "evobot_sim.robot", "evobot_sim.paper2d", "evobot_sim.fourroom"} | SHARED,
    "evobot_sim.calibration": {"agents", "arena", "evobot_sim.robot"} | SHARED,
    "evobot_sim.studies": {"agents", "arena", "evobot_sim.robot", "evobot_sim.envs"} | SHARED,
}


def part_of(module: str) -> str:
    p = module.split(".")
    if p[0] == "evobot_sim" and len(p) > 2 and p[1] in ("robot", "paper2d", "fourroom", "studies", "calibration",
                                                         "envs", "commands"):
        return ".".join(p[:2])
    return p[0] if p[0] != "evobot_sim" else module


@pytest.mark.parametrize("part", sorted(MAY_IMPORT))
def test_parts_import_only_lower_parts(part):
    graph = import_graph()
    bad = sorted(f"{m} -> {d}" for m, deps in graph.items() if part_of(m) == part for d in deps
                 if part_of(d) not in MAY_IMPORT[part] | {part})
    assert not bad


# The rooms of ``agents`` and which other rooms each may import: storage (som) and learning (qlearning)
# never need each other; exploration reads a knowledge source through a protocol, not the som room.
# The learners (qlearning, sf) find φ's active features with agents.features.nonzero_features: the
# features room is a leaf they may read.
AGENT_ROOMS_MAY_IMPORT = {
    "agents.io": set(),
    "agents.similarity": set(),
    "agents.features": set(),
    "agents.clustering": set(),
    "agents.qlearning": {"agents.io", "agents.features"},
    "agents.som": {"agents.io", "agents.similarity"},
    "agents.sf": {"agents.io", "agents.qlearning", "agents.features"},
    "agents.exploration": {"agents.similarity", "agents.sf"},
    "agents.episodes": {"agents.exploration", "agents.qlearning"},
}


def agent_room(module: str) -> str:
    return ".".join(module.split(".")[:2])


def test_agents_rooms_are_the_named_ones():
    rooms = {agent_room(m) for m in module_files() if m.startswith("agents.")}
    assert rooms == set(AGENT_ROOMS_MAY_IMPORT)


@pytest.mark.parametrize("room", sorted(AGENT_ROOMS_MAY_IMPORT))
def test_agents_rooms_import_only_their_allowed_rooms(room):
    graph = import_graph()
    bad = sorted(f"{m} -> {d}" for m, deps in graph.items() if agent_room(m) == room for d in deps
                 if d.startswith("agents.") and agent_room(d) not in AGENT_ROOMS_MAY_IMPORT[room] | {room})
    assert not bad
