"""Golden return curves: small seeded runs whose results are pinned in ``tests/golden/*.csv``.

``tests/test_paper2d_golden.py`` recomputes every curve here and compares it with its CSV:
integer columns (environment steps per episode, node counts) exactly, float columns
(returns, greedy evaluations) to a relative tolerance of :data:`REL_TOL` (see the test
for why).  The goldens change only through an explicit command, which rewrites them
atomically and prints what changed, so a changed golden shows in review::

    evobot-sim paper2d regenerate-goldens        # or: python -m evobot_sim.goldens
"""

from __future__ import annotations

import csv
import io
import math
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Callable

from agents.io.atomic import atomic_write_text
from agents.som.knowledge_base import KnowledgeBase

from evobot_sim.fourroom.study import golden_config, run_arm
from evobot_sim.paper2d import ppr, sfql_ppr, storage
from evobot_sim.paper2d import study as paper2d
from evobot_sim.paper2d.config import Paper2DConfig
from evobot_sim.runner import Job, _save, run_jobs
from evobot_sim.studies import robot_exploration, target_runs
from evobot_sim.studies.robot_config import RobotStudyConfig

__all__ = ["GOLDENS", "GOLDEN_STUDY", "REL_TOL", "ABS_TOL", "compute", "compare", "regenerate", "default_dir"]

#: float columns: |a - b| <= ABS_TOL + REL_TOL * |b|
REL_TOL, ABS_TOL = 1e-6, 1e-9
FLOAT_COLUMNS = ("return", "evaluation")


def _study():
    return Paper2DConfig(runs=2, runs_per_job=2, episodes=4, max_steps=150, eval_starts=10, eval_horizon=30,
                         order="paper", epsilon=0.3)


GOLDEN_STUDY = _study()


def _f(x) -> str:
    return repr(float(x))


def sequence_curves() -> tuple[list[str], list[list]]:
    """The 2D study (both strategies, 5 tasks in paper order, 2 runs x 4 episodes)."""
    patterns, names = paper2d.discover_tasks(GOLDEN_STUDY)
    rows = []
    for job in paper2d.sequence_jobs(GOLDEN_STUDY, patterns):  # one job per strategy (runs_per_job = runs)
        s, m = job.kwargs["strategy"], job.fn(**job.kwargs)
        for k, task in enumerate(names):
            for r in range(GOLDEN_STUDY.runs):
                for e in range(GOLDEN_STUDY.episodes):
                    rows.append([s, task, r, e + 1, int(m["steps"][k, r, e]), _f(m["returns"][k, r, e]),
                                 _f(m["evaluation"][k, r, e])])
    return ["strategy", "task", "run", "episode", "steps", "return", "evaluation"], rows


def ppr_curves(engine: str = "numpy") -> tuple[list[str], list[list]]:
    """Figure 5's pipeline: sources 1-4 (4 episodes), then task 5 with PPR / SOM advice / ε-greedy.

    ``engine`` selects the learning loop (the golden is the reference's;
    ``tests/test_paper2d_kernel.py`` recomputes it with ``engine="numba"``).
    """
    p = ppr.PPRConfig(study=replace(GOLDEN_STUDY, engine=engine), source_episodes=4)
    lib = ppr._sources_job(p.to_dict())["weights"].tolist()
    rows = []
    for s in p.strategies:
        res = ppr._target_job(p.to_dict(), lib, s)
        for r in range(GOLDEN_STUDY.runs):
            for e in range(GOLDEN_STUDY.episodes):
                rows.append([s, r, e + 1, int(res["steps"][r, e]), _f(res["evaluation"][r, e])])
    return ["strategy", "run", "episode", "steps", "evaluation"], rows


def sfql_curves(engine: str = "numpy") -> tuple[list[str], list[list]]:
    """The SFQL strategies at the golden scale, in both of ``paper2d sfql``'s settings.

    ``sequence``: the study's sequential job of ``sfql`` (tasks 1-5 in paper order, each
    run's sources its own earlier tasks); ``library``: figure 5's pipeline (sources 1-4,
    4 episodes, their successor features learned off-policy), then task 5 with ``sfql`` and
    ``sfql_oracle_w``.  ``engine`` selects the learning loop (the golden is the reference's;
    ``tests/test_sfql_kernel.py`` recomputes it with ``engine="numba"``).
    """
    c = replace(GOLDEN_STUDY, engine=engine)
    patterns, names = paper2d.discover_tasks(c)
    rows = []
    m = paper2d._sequence_job(c.to_dict(), [list(p) for p in patterns], "sfql", c.epsilon,
                      list(range(c.runs)))
    for k, task in enumerate(names):
        for r in range(c.runs):
            for e in range(c.episodes):
                rows.append(["sequence", "sfql", task, r, e + 1, int(m["steps"][k, r, e]), _f(m["returns"][k, r, e]),
                             _f(m["evaluation"][k, r, e])])
    p = ppr.PPRConfig(study=c, source_episodes=4, strategies=ppr.PPR_SF_STRATEGIES)
    src = sfql_ppr.sources_job(p.to_dict())
    for s in ("sfql", "sfql_oracle_w"):
        res = sfql_ppr.target_job(p.to_dict(), src["theta"].tolist(), src["w"].tolist(), s, ppr.REGISTRY.seed_id(s))
        for r in range(c.runs):
            for e in range(c.episodes):
                rows.append(["library", s, p.target, r, e + 1, int(res["steps"][r, e]), _f(res["returns"][r, e]),
                             _f(res["evaluation"][r, e])])
    return ["setting", "strategy", "task", "run", "episode", "steps", "return", "evaluation"], rows


def fourroom_rewards() -> tuple[list[str], list[list]]:
    """The four-room study (Barreto et al.'s world) at a tiny seeded scale: reward per task of every arm."""
    cfg = golden_config()
    rows = []
    for arm in cfg["arms"]:
        res = run_arm(cfg, arm, list(range(cfg["trials"])))
        for i in range(cfg["trials"]):
            for t in range(cfg["tasks"]):
                rows.append([arm, i, t + 1, int(res["episodes"][i, t]), _f(res["reward"][i, t])])
    return ["arm", "trial", "task", "episodes", "return"], rows


def scaling_nodes() -> tuple[list[str], list[list]]:
    """Figure 6's pipeline at 6 tasks: node count after each task is added (integers)."""
    c = storage.ScalingConfig(n_tasks=6, steps=400, thresholds=(0.3, 0.5))
    W = storage._learn_job(c.to_dict(), [0, c.n_tasks])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "w.npz"
        _save(f, W)
        for g in c.thresholds:
            res = storage._kb_job(c.to_dict(), g, [str(f)], ["golden"])
            rows += [[g, int(t), int(n)] for t, n in zip(res["n_tasks"], res["n_nodes"])]
    return ["G_T", "tasks", "nodes"], rows


def robot_returns() -> tuple[list[str], list[list]]:
    """The robot study's pipeline at a tiny scale: 200 s of exploration, the knowledge base,
    then T1 for 20 s per strategy.  Returns are sums of rewards in {+100, -100, -10}; the
    trajectory is PyBullet's, deterministic for a given pybullet build in DIRECT mode."""
    c = replace(RobotStudyConfig(), explore_s=200.0, runs=1, run_s=20.0, physics="fast", targets=("T1",))
    ex = robot_exploration.explore_job(c.to_dict())
    rows = [["explore", 0, "+".join(map(str, p.astype(int))), float(len(ex["seen_at"])), 0] for p in ex["patterns"]]
    with tempfile.TemporaryDirectory() as tmp:
        kb = KnowledgeBase(5, ex["weights"].shape[1] // 5, None, c.gsom, seed=c.seed)
        kb.build(ex["weights"])
        kb.save(Path(tmp) / "kb.npz")
        for s in c.strategies:
            res = target_runs.target_job(c.to_dict(), s, 0, str(Path(tmp) / "kb.npz"), "golden")
            rows.append([s, 0, "T1", float(res["return"][0]), int(res["goals"][0])])
    return ["strategy", "run", "task", "return", "goals"], rows


GOLDENS: dict[str, Callable[[], tuple[list[str], list[list]]]] = {
    "robot_returns.csv": robot_returns,
    "sequence_returns.csv": sequence_curves,
    "ppr_task5.csv": ppr_curves,
    "scaling_nodes.csv": scaling_nodes,
    "sfql_task5.csv": sfql_curves,
    "fourroom_rewards.csv": fourroom_rewards,
}


def default_dir() -> Path:
    return Path(__file__).resolve().parents[1] / "tests" / "golden"


def to_text(header: list[str], rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def _golden_job(name: str) -> dict:
    header, rows = GOLDENS[name]()
    return {"header": header, "rows": [[str(v) for v in row] for row in rows]}


def compute(name: str) -> tuple[list[str], list[list[str]]]:
    """Recompute golden ``name`` in a worker process; every cell as the string it is written as.

    Like every study job it runs in a single-threaded-BLAS worker (see
    :mod:`evobot_sim.runner`), so the numbers do not depend on this process.
    """
    res = run_jobs([Job(_golden_job, {"name": name}, name)], None, workers=1, progress=False)[0]
    return res["header"], res["rows"]


def _read(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as fh:
        r = list(csv.reader(fh))
    return r[0], r[1:]


def compare(golden: tuple[list[str], list[list[str]]], new: tuple[list[str], list[list[str]]]) -> list[str]:
    """Differences between two tables, as messages (empty = equal within tolerance).

    Cells of the :data:`FLOAT_COLUMNS` are compared with ``ABS_TOL + REL_TOL·|golden|``
    (NaN equals NaN); every other cell (names, integer counts) must be equal.
    """
    (h0, r0), (h1, r1) = golden, new
    if h0 != h1:
        return [f"header {h1} != golden {h0}"]
    if len(r0) != len(r1):
        return [f"{len(r1)} rows != golden {len(r0)}"]
    out = []
    for i, (a, b) in enumerate(zip(r0, r1)):
        for col, x, y in zip(h0, a, b):
            if x == y:
                continue
            if col in FLOAT_COLUMNS:
                fx, fy = float(x), float(y)
                if (math.isnan(fx) and math.isnan(fy)) or abs(fx - fy) <= ABS_TOL + REL_TOL * abs(fx):
                    continue
            out.append(f"row {i + 2} ({', '.join(a[:3])}) {col}: {y} != golden {x}")
    return out


def regenerate(folder: str | Path | None = None, out=sys.stdout) -> int:
    """Recompute every golden, print what changed, rewrite the changed files atomically."""
    folder = Path(folder) if folder else default_dir()
    folder.mkdir(parents=True, exist_ok=True)
    for name in GOLDENS:
        header, rows = compute(name)
        path = folder / name
        if path.exists():
            diff = compare(_read(path), (header, rows))
            if not diff:
                print(f"{name}: unchanged ({len(rows)} rows)", file=out)
                continue
            print(f"{name}: CHANGED ({len(diff)} difference(s))", file=out)
            for line in diff[:20]:
                print(f"  {line}", file=out)
            if len(diff) > 20:
                print(f"  ... and {len(diff) - 20} more", file=out)
        else:
            print(f"{name}: new ({len(rows)} rows)", file=out)
        atomic_write_text(path, to_text(header, rows))
    return 0


if __name__ == "__main__":  # python -m evobot_sim.goldens [DIR]
    sys.exit(regenerate(sys.argv[1] if len(sys.argv) > 1 else None))
