"""``evobot-sim bench target``: one robot target run timed part by part, beside the raw physics loop.

A robot study spends most of its workers' time in its target runs (step 3 of Section 4.2:
T1..T3 learned from scratch with one arm's exploration).  Its physics floor (control steps ÷
(workers × raw rate), :mod:`evobot_sim.robot.floor`) says how much of that time physics must
take; this benchmark says where the rest goes.  It runs one target job of the demo's working
configuration (``tiles_gate`` features, the controlled-starts protocol, 300 s per target)
twice per round, interleaved with :func:`evobot_sim.robot.floor.raw_rate`:

* **plain**: :func:`evobot_sim.studies.target_runs.target_job` as the study runs it;
* **by part**: the same job with a stopwatch around the calls of each part (below), each
  part's time *exclusive* of the parts it calls (a stack of open timers), so the parts add
  up to the job.  The job's result is the plain run's, bit for bit
  (``tests/test_bench_target.py``), and the timers are removed afterwards.

Parts, by the function whose calls are timed:

=====================  =====================================================================
physics                ``World.step`` (motor command + 80 sub-steps), the rays, the base pose
encoders               ``RobotHandle.wheel_angle_pair``
EKF                    the EKF's predict and updates (``ScalarPoseMixin``; ``LeanEKF``'s)
localisation           the estimator's step around the EKF (odometry noise, the fix)
noise draws            ``EvoBotEnv._draws``
IR model               ``EvoBotEnv._sense_ir`` (the range model on the rays' distances)
features               ``EvoBotEnv._features``
obs + info             ``EvoBotEnv._obs`` and ``_info``
env step rest          the rest of ``EvoBotEnv.step`` (gating, bits, rewards, checks)
resets                 ``EvoBotEnv.reset`` (placing the robot, a fresh estimator)
task wrapper           the study's one-agent task around the env
Q values               the learner's ``q`` / ``q_task`` (the greedy action's values)
learning               the learner's ``update`` / ``reset_traces`` (Q(λ))
advice + selection     the exploration strategy (ε-greedy, SOM advice's winner and advice)
episode loop           the rest of :func:`agents.episodes.learn`
setup                  the rest of the job (the worlds, the learner, the starts, the results)
=====================  =====================================================================

Reported: each part's seconds, share of the job and µs per control step; the raw loop's rate
before and after each round and the job's multiple of its own floor (control steps ÷ raw rate).
The timers cost about a microsecond per timed call; the plain and by-part job times are both
printed.  Wall clock (a per-call CPU clock read costs more than some parts).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

__all__ = ["demo_target_config", "register_bench"]


def demo_target_config(**overrides):
    """The demo's working configuration (``evobot-sim demo``), with ``overrides``."""
    from evobot_sim.commands.demo import DEMO, DEMO_CONFIGS, DEMO_STRATEGIES
    from evobot_sim.studies.robot_config import RobotStudyConfig

    cfg = replace(RobotStudyConfig(), strategies=DEMO_STRATEGIES, **DEMO)
    return replace(cfg, **{**DEMO_CONFIGS["working"], **overrides})


def register_bench(sub) -> None:
    p = sub.add_parser("target", help="one robot target run timed part by part, beside the raw physics loop",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--strategy", default="som_advice", choices=("epsilon_greedy", "som_advice", "greedy"),
                   help="the arm (default som_advice)")
    p.add_argument("--run-s", type=float, default=None, help="simulated seconds per target (default: the demo's)")
    p.add_argument("--nodes", type=int, default=4, help="knowledge-base nodes (random weights; default 4)")
    p.add_argument("--rounds", type=int, default=2, help="rounds of raw loop / plain job / timed job (default 2)")
    p.add_argument("--raw-s", type=float, default=2.0, help="seconds of each raw-loop measurement (default 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=run)


def run(args) -> int:
    from evobot_sim.robot.floor import raw_rate
    from evobot_sim.studies import target_runs
    from evobot_sim.studies.target_parts import PARTS, random_kb, timed_job

    cfg = demo_target_config(**({} if args.run_s is None else {"run_s": args.run_s}))
    with tempfile.TemporaryDirectory() as tmp:
        kb_path = Path(tmp) / "kb.npz"
        sha = random_kb(kb_path, cfg.representation, args.nodes, args.seed)
        job = (cfg.to_dict(), args.strategy, 0, str(kb_path), sha)
        target_runs.target_job(*job)  # warm-up: imports, compiled kernels, caches
        rounds = []
        for _ in range(args.rounds):
            rate0 = raw_rate(cfg.physics, seconds=args.raw_s, arena=cfg.arena).rate
            t = time.perf_counter()
            out = target_runs.target_job(*job)
            plain = time.perf_counter() - t
            _, watch, timed = timed_job(*job)
            rate1 = raw_rate(cfg.physics, seconds=args.raw_s, arena=cfg.arena).rate
            rounds.append({"raw_rate": [round(rate0, 1), round(rate1, 1)], "plain_s": round(plain, 3),
                           "timed_s": round(timed, 3), "control_steps": int(out["steps"].sum()),
                           "parts_s": {k: round(v, 4) for k, v in watch.seconds.items()},
                           "calls": dict(watch.calls)})
    summary = {"strategy": args.strategy, "representation": cfg.representation, "protocol": cfg.protocol,
               "physics": cfg.physics, "run_s": cfg.run_s, "rounds": rounds}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    for i, r in enumerate(rounds):
        n, parts, rate = r["control_steps"], r["parts_s"], sum(r["raw_rate"]) / 2
        print(f"round {i + 1}: {args.strategy}, {cfg.representation}, {n} control steps; raw loop "
              f"{r['raw_rate'][0]:.0f} / {r['raw_rate'][1]:.0f} steps/s (before / after); job {r['plain_s']:.2f} s "
              f"plain, {r['timed_s']:.2f} s by part; {r['plain_s'] * rate / n:.2f}x its own floor at the mean raw rate")
        for k in PARTS:
            s = parts[k]
            print(f"  {k:<20} {s:8.3f} s {100 * s / r['timed_s']:5.1f} %  {1e6 * s / n:8.1f} us/step")
        beyond = r["timed_s"] - parts["physics"]
        print(f"  beyond physics: {beyond:.3f} s = {beyond / parts['physics']:.2f}x the job's own physics time")
    return 0
