"""``evobot-sim demo`` and ``evobot-sim study``: the robot transfer study of Section 4.2 — the main job.

The EvoBot explores its arena at random, discovers the source tasks S1–S3 by adaptive
clustering, learns them in parallel off-policy, stores them in a GSOM knowledge base, then
learns the targets T1–T3 with SOM advice and with ε-greedy exploration (ε = 0.7).  A report
folder gets the clusters map, the knowledge-base map, returns per target × strategy with
95% CIs, learning curves, a short mp4 and frames, runs.csv and summary.json.

``demo`` is a reduced scale that finishes in about two minutes on 2 cores (30 min of
exploration, 4 runs of 300 s per target × strategy, the "fast" physics profile);
``study`` defaults to the paper's scale (1 h, 10 runs, default physics); ``--kb FILE``
adds the new source tasks to a saved knowledge base (continual learning across studies;
its feature fingerprint must be that of ``--representation``).  ``--representation``
picks the state features: "bins" (the paper's 803, default), "tiles" (conjunctive tile
coding, 7,747) or "tabular" (2,592 cells).  ``study --strategies`` adds the optional
zero-initialised controls ``epsilon_greedy_zero`` and ``som_advice_zero``.
The paper's 2D simulation study is ``evobot-sim paper2d``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

from agents.features import ROBOT_REPRESENTATIONS

from evobot_sim.errors import InputError
from evobot_sim.studies import source_check
from evobot_sim.studies.robot_study import DEFAULT_STRATEGIES, STRATEGIES

DEMO = dict(explore_s=1800.0, runs=4, run_s=300.0, physics="fast", source_starts=10, arena_poses=2000)


def _add_common(p) -> None:
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="processes (default 2); results do not depend on it")
    p.add_argument("--epsilon", type=float, default=0.7)
    p.add_argument("--arena", default="evobot",
                   help="arena layout: a name in arena/ (evobot, evobot_open) or a .toml file (default: evobot)")
    p.add_argument("--kb", default=None, help="start from this saved knowledge base (.npz) instead of an empty one")
    p.add_argument("--localization", choices=("tracked", "evobot"), default="tracked",
                   help="EKF profile: 'tracked' (position fixes) or 'evobot' (the real sensors only; drifts)")
    p.add_argument("--representation", choices=ROBOT_REPRESENTATIONS, default="bins",
                   help="state features: the paper's separate bins (default), tile coding, or tabular")
    p.add_argument("--backend", choices=("process", "ray"), default="process",
                   help="local process pool (default) or Ray (pip install -e .[ray]); same results")
    p.add_argument("--json", action="store_true", help="print the JSON summary on stdout")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def register(sub) -> None:
    p = sub.add_parser("demo", help="the robot study at a reduced scale (about two minutes)", description=__doc__)
    p.add_argument("--out", default="results/demo", help="report folder (default: results/demo)")
    p.add_argument("--full", action="store_true", help="the paper's scale")
    _add_common(p)
    p.set_defaults(scale="demo")
    q = sub.add_parser("study", help="the robot transfer study (paper scale by default)", description=__doc__)
    q.add_argument("--out", default="results/study")
    q.add_argument("--explore-s", type=float, default=None, help="seconds of random exploration (paper: 3600)")
    q.add_argument("--runs", type=int, default=None, help="runs per target × strategy (paper: 10)")
    q.add_argument("--run-s", type=float, default=None, help="seconds per run (paper: 300)")
    q.add_argument("--physics", choices=("default", "fast"), default=None)
    q.add_argument("--strategies", nargs="+", choices=STRATEGIES, default=None, metavar="STRATEGY",
                   help=f"strategies to run (default: {' '.join(DEFAULT_STRATEGIES)}; all: {' '.join(STRATEGIES)})")
    _add_common(q)
    q.set_defaults(scale="study", full=True)


def run(args) -> int:
    from evobot_sim.studies.robot_study import RobotStudyConfig, run_robot_study

    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    if not 0.0 <= args.epsilon <= 1.0:
        raise InputError(f"--epsilon must lie in [0, 1], got {args.epsilon}")
    cfg = replace(RobotStudyConfig(), seed=args.seed, epsilon=args.epsilon, arena=args.arena,
                  localization=args.localization, representation=args.representation)
    if not args.full:
        cfg = replace(cfg, **DEMO)
    for name in ("explore_s", "runs", "run_s", "physics", "strategies"):
        v = getattr(args, name, None)
        if v is not None:
            cfg = replace(cfg, **{name: tuple(v) if name == "strategies" else v})
    if cfg.runs < 1 or cfg.run_s <= 0 or cfg.explore_s <= 0:
        raise InputError("--runs, --run-s and --explore-s must be positive")
    summary = run_robot_study(cfg, args.out, workers=args.workers, progress=not args.no_progress, kb_in=args.kb,
                              backend=args.backend)
    if args.json:
        json.dump(summary, sys.stdout, indent=2, default=str)
        print()
        return 0
    print(f"report: {args.out}/ in {summary['wall_time_s']} s  (source tasks found: {', '.join(summary['source_tasks']) or 'none'}; "
          f"features: {summary['representation']}, {summary['n_features']})")
    for target, row in summary["results"].items():
        cells = "  ".join(f"{s}: {v['mean_return']:8.0f} ± {v['ci95']:.0f}" for s, v in row.items())
        print(f"  {target}  {cells}")
    print(f"  {summary['paper']}")
    print(f"  arena check: {summary['arena_check']['line']}")
    src = summary["source_check"]
    for line in (source_check.lines(src) if "tasks" in src else [f"source-policy check: {src['verdict']}"]):
        print(f"  {line}")
    return 0
