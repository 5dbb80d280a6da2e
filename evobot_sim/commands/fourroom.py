"""``evobot-sim fourroom``: Barreto et al.'s four-room world (NIPS 2017, Section 5) as a task sequence.

Q-learning, SFQL (w fitted, true w, GPI over frozen sources), SOM advice (paper and retentive
growth rules), ε-β-greedy, similarity-gated advice, greedy and PPR on the same tasks, budget
and seeds.  Writes ``fourroom.png``, ``fourroom.csv`` (the plotted data) and ``fourroom.json``
(summary: second-half reward per task with 95 % CIs, SFQL / Q-learning ratio, advice shares,
wall time) into ``--out``; jobs are cached in ``<out>/jobs/``.  The default is small (4 trials x 5
tasks x 1,200 transitions); ``--full`` is the reference scale, 10 trials x 20 tasks x 20,000 transitions.
"""

from __future__ import annotations

import json
import sys

from evobot_sim.errors import InputError

ARM_NAMES = ("qlearning", "greedy", "som_advice", "som_advice_retentive", "epsilon_beta_greedy", "similarity_gated",
             "ppr", "sfql", "sfql_oracle_w", "gpi_frozen", "sfql_carry_w")  # evobot_sim.fourroom.arms.ARMS (not imported: fast start)


def register(sub) -> None:
    p = sub.add_parser("fourroom", help="Barreto et al.'s four-room task sequence: SFQL, Q-learning, SOM advice, PPR",
                       description=__doc__)
    p.add_argument("--full", action="store_true", help="the reference scale (10 trials x 20 tasks x 20,000 transitions)")
    p.add_argument("--out", default=None, help="output folder (default results/fourroom, or results/fourroom_full)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials", type=int, default=None)
    p.add_argument("--tasks", type=int, default=None)
    p.add_argument("--transitions", type=int, default=None, help="transitions per task")
    p.add_argument("--arms", nargs="+", choices=ARM_NAMES, default=None, help="arms to run (default all)")
    p.add_argument("--state-features", choices=("linear", "tabular"), default=None,
                   help="state features: linear (default) or the reference's table over (cell, collected)")
    p.add_argument("--max-states", type=int, default=None, help="capacity of the tabular numbering (default 60,000)")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2); results do not depend on it")
    p.add_argument("--json", action="store_true", help="print the JSON summary on stdout")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    from evobot_sim.fourroom.report import fig_fourroom
    from evobot_sim.fourroom.study import scaled

    for flag in ("trials", "tasks", "transitions", "workers", "max_states"):
        v = getattr(args, flag)
        if v is not None and v < 1:
            raise InputError(f"--{flag.replace('_', '-')} must be >= 1, got {v}")
    over = dict(trials=args.trials, tasks=args.tasks, transitions=args.transitions, seed=args.seed,
                arms=tuple(args.arms) if args.arms else None, features=args.state_features, max_states=args.max_states)
    if args.trials is not None:
        over["trials_per_job"] = args.trials
    cfg = scaled(args.full, **over)
    out = args.out or ("results/fourroom_full" if args.full else "results/fourroom")
    args.out = out
    summary = fig_fourroom(cfg, out, workers=args.workers, progress=not args.no_progress)
    if args.json:
        json.dump(summary, sys.stdout, indent=2, default=str)
        print()
    else:
        for arm, row in summary["arms"].items():
            print(f"{arm:22s} 2nd-half reward/task {row['second_half_reward_per_task']} ± {row['ci95']}"
                  + (f"   x{row['ratio_vs_qlearning']} of Q-learning" if "ratio_vs_qlearning" in row else ""))
        print(f"fourroom: {out}/fourroom.png (+ .csv, .json) in {summary['wall_time_s']} s")
    return 0
