"""``evobot-sim ablation``: when can transfer help the robot at all?

Runs the robot study (Section 4.2) on a grid of representation × arena, every target run
lasting the longest budget, and reports SOM advice, ε-greedy and the greedy control as
return per 100 s over the first and the last ``budgets[0]`` seconds, with 95% CIs over the
runs, beside each cell's source-policy check (do the stored source policies beat random
weights?) and each arena's share of "close" poses.  Defaults: bins / tiles / tabular ×
evobot / evobot_open, T1, 10 runs, budgets 300 s and 600 s, 1 h of exploration per cell,
"fast" physics — sized for about 15 minutes on 2 cores.  ``--full``: T1–T3 and budgets
300 s and 1800 s (hours).  ``--strategies`` takes every arm of the robot study, the controls
of the transfer study too: ``fixed_source`` (one arm per source, ``fixed_source:S1`` ...), ``unrelated_kb``
and the TD-selected advice ``som_advice_td``; ``--source-learner fqi`` with
``--representations tiles_gate`` is the configuration whose sources work.  Jobs are cached
in ``--out``: a killed run resumes.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

from agents.qlearning.fqi import FQIConfig

from evobot_sim.commands.demo import STARTS_OPTIONS, add_kb_rule_arguments, add_protocol_argument, kb_rule_fields
from evobot_sim.errors import InputError
from evobot_sim.ray_backend import add_address_argument
from evobot_sim.studies.robot_study import SOURCE_LEARNERS, STRATEGIES
from evobot_sim.robot.features import ROBOT_REPRESENTATIONS

FULL = dict(targets=("T1", "T2", "T3"), budgets_s=(300.0, 1800.0))


def register(sub) -> None:
    p = sub.add_parser("ablation", help="representation x arena x budget ablation of the robot study",
                       description=__doc__)
    p.add_argument("--out", default="results/ablation")
    p.add_argument("--full", action="store_true", help="T1-T3 and budgets 300 s and 1800 s (hours)")
    p.add_argument("--representations", nargs="+", choices=ROBOT_REPRESENTATIONS, default=None)
    p.add_argument("--arenas", nargs="+", default=None, help="layout names or .toml files (default: evobot evobot_open)")
    p.add_argument("--strategies", nargs="+", choices=STRATEGIES, default=None)
    p.add_argument("--targets", nargs="+", default=None)
    p.add_argument("--budgets", type=float, nargs="+", default=None, help="seconds, increasing (default 300 600)")
    p.add_argument("--runs", type=int, default=None)
    p.add_argument("--explore-s", type=float, default=None, help="exploration per cell (paper: 3600)")
    p.add_argument("--physics", choices=("default", "fast"), default=None)
    p.add_argument("--source-starts", type=int, default=None)
    p.add_argument("--source-learner", choices=SOURCE_LEARNERS, default=None,
                   help="how each cell learns its sources: 'online' Q(lambda) (the paper) or 'fqi'")
    p.add_argument("--source-gamma", type=float, default=None, metavar="GAMMA",
                   help="discount of the fqi sources (default: the paper's 0.9; needs --source-learner fqi)")
    add_kb_rule_arguments(p)
    add_protocol_argument(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--backend", choices=("process", "ray"), default="process")
    add_address_argument(p)
    p.add_argument("--json", action="store_true", help="print the JSON summary on stdout")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    from evobot_sim.robot.floor import measured_floor, raw_rate
    from evobot_sim.studies.ablation import AblationConfig, run_ablation
    from evobot_sim.runner import ray_session

    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    over = {"representations": args.representations, "arenas": args.arenas, "strategies": args.strategies,
            "targets": args.targets, "budgets_s": args.budgets, "runs": args.runs, "explore_s": args.explore_s,
            "physics": args.physics, "source_starts": args.source_starts, "source_learner": args.source_learner,
            "protocol": args.protocol, **{k: getattr(args, k) for k in STARTS_OPTIONS}}
    kw = dict(FULL) if args.full else {}
    kw.update(kb_rule_fields(args))
    if args.source_gamma is not None:
        if args.source_learner != "fqi":
            raise InputError("--source-gamma: sets the discount of fqi sources; add --source-learner fqi")
        kw["fqi"] = FQIConfig(gamma=args.source_gamma)
    kw.update({k: tuple(v) if isinstance(v, list) else v for k, v in over.items() if v is not None})
    try:
        cfg = replace(AblationConfig(), seed=args.seed, **kw)
    except ValueError as exc:
        raise InputError(f"ablation: {exc}") from None
    if cfg.explore_s <= 0:
        raise InputError(f"--explore-s must be positive, got {cfg.explore_s}")
    before = raw_rate(cfg.physics, seconds=2.0, arena=cfg.arenas[0]).rate  # the floor's rate, before the run
    with ray_session(args.backend, args.ray_address, args.workers):
        summary = run_ablation(cfg, args.out, workers=args.workers, progress=not args.no_progress, backend=args.backend)
    run = summary["control_steps_run"]  # a job read from the cache ran no physics
    floor, floor_line = measured_floor(run, args.workers, summary["wall_time_s"], cfg.physics, cfg.arenas[0],
                                       before=before, cached_steps=summary["control_steps"] - run)
    if args.json:
        json.dump({**summary, "physics_floor": floor}, sys.stdout, indent=2, default=str)
        print()
        return 0
    print(f"ablation: {args.out}/ablation.png (+ .csv, summary.json) in {summary['wall_time_s']} s; {floor_line}")
    for a, chk in summary["arena_check"].items():
        print(f"  arena {a}: {chk['line']}")
    for cell, src in summary["source_check"].items():
        print(f"  {cell}: {src['verdict']}")
    for key, v in summary["returns_per_100s"].items():
        print(f"  {key:45s} first {v['first'][0]:8.1f} ± {v['first'][1]:6.1f}   last {v['last'][0]:8.1f} ± {v['last'][1]:6.1f}"
              f"   goals/run {v['goals']}")
    return 0
