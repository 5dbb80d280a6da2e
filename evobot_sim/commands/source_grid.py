"""``evobot-sim source-grid``: do the robot's source policies work, per source learner x representation?

Each cell explores (the robot study's step 1) and checks every discovered source's frozen
greedy policy against random weights from the same starts (:mod:`evobot_sim.studies.source_grid`).
"""

from __future__ import annotations

import json
import sys

from evobot_sim.studies.robot_config import SOURCE_LEARNERS
from evobot_sim.robot.features import ROBOT_REPRESENTATIONS


def register(sub) -> None:
    p = sub.add_parser("source-grid", help="source learner x representation x exploration x seed: do sources work?",
                       description=__doc__)
    p.add_argument("--out", default="results/source_grid")
    p.add_argument("--learners", nargs="+", choices=SOURCE_LEARNERS, default=None)
    p.add_argument("--representations", nargs="+", choices=ROBOT_REPRESENTATIONS, default=None)
    p.add_argument("--explore-s", type=float, nargs="+", default=None, help="exploration lengths (default 3600)")
    p.add_argument("--fqi-gammas", type=float, nargs="+", default=None, metavar="GAMMA",
                   help="discounts of the fqi sources (default: the paper's 0.9; the online learner keeps 0.9)")
    p.add_argument("--seeds", type=int, default=3, help="exploration seeds 0..N-1 (default 3)")
    p.add_argument("--starts", type=int, default=40, help="start poses per source check (default 40)")
    p.add_argument("--horizon-s", type=float, default=60.0)
    p.add_argument("--arena", default="evobot")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    from dataclasses import replace

    from evobot_sim.robot.floor import measured_floor, raw_rate
    from evobot_sim.studies.source_grid import SourceGridConfig, run_source_grid

    cfg = replace(SourceGridConfig(), seeds=tuple(range(args.seeds)), starts=args.starts, horizon_s=args.horizon_s,
                  arena=args.arena,
                  **{k: tuple(v) for k, v in (("learners", args.learners), ("representations", args.representations),
                                              ("explore_s", args.explore_s), ("fqi_gammas", args.fqi_gammas))
                     if v is not None})
    before = raw_rate(cfg.cells()[0].physics, seconds=2.0, arena=cfg.arena).rate  # the floor's rate, before the run
    s = run_source_grid(cfg, args.out, workers=args.workers, progress=not args.no_progress)
    run = s["control_steps_run"]  # a job read from the cache ran no physics
    floor, floor_line = measured_floor(run, args.workers, s["wall_time_s"], cfg.cells()[0].physics, cfg.arena,
                                       before=before, cached_steps=s["control_steps"] - run)
    if args.json:
        json.dump({**s, "physics_floor": floor}, sys.stdout, indent=2, default=str)
        print()
        return 0
    print(f"source grid: {args.out}/source_grid.csv in {s['wall_time_s']} s; {floor_line}")
    for r in s["rows"]:
        if r.get("checked", True):
            print(f"  {r['learner']:6s} γ {r['source_gamma']:g} {r['representation']:10s} {r['explore_s']:6.0f} s seed {r['seed']} {r['source']}: "
                  f"reach {r['stored_reach']:.2f} vs {r['random_reach']:.2f} (diff {r['reach_diff']:+.2f} "
                  f"[{r['ci_lo']:+.2f}, {r['ci_hi']:+.2f}]) held {r['stored_held']:.2f} vs {r['random_held']:.2f}, "
                  f"goal steps {r['goal_steps']}")
    return 0
