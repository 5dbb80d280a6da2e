"""``evobot-sim demo`` and ``evobot-sim study``: the robot transfer study of Section 4.2 — the main job.

The EvoBot explores its arena at random, discovers the source tasks S1–S3 by adaptive
clustering, learns them in parallel off-policy, stores them in a GSOM knowledge base, then
learns the targets T1–T3 with SOM advice and with ε-greedy exploration (ε = 0.7).  A report
folder gets the clusters map, the knowledge-base map, returns per target × strategy with
95% CIs, learning curves, a short mp4 and frames, runs.csv and summary.json.

``demo`` is a reduced scale (30 min of exploration, 4 runs of 300 s per target × arm, the
"fast" physics profile) in two configurations side by side, their jobs in one pool:
``paper`` (sources by online Q(λ) on the paper's 803 features) and ``working`` (sources by
fitted Q iteration on tile coding with the gating pattern, ``tiles_gate``), each with the
arms that tell goal transfer from generic skills: SOM advice, ε-greedy, greedy (ε = 0) and advice
from a knowledge base of unrelated goals; ``working`` adds the positive control ``own_goal_source``
(advice from a source fitted for the target's own goal) and runs its targets under the "starts"
protocol (episodes from 0.2–0.6 m of path to the goal, timed out after 30 s), and the report says
first whether the protocol can see its gain.  ``--strategies`` adds the other controls (every
fixed source, TD-selected advice, ...); ``--representation`` / ``--source-learner`` run one
configuration instead.
``study`` defaults to the paper's scale (1 h, 10 runs, default physics) and configuration;
``--kb FILE`` adds the new source tasks to a saved knowledge base (continual learning
across studies; its feature fingerprint must be that of ``--representation``).
``--representation`` picks the state features: "bins" (the paper's 803, default), "tiles"
(conjunctive tile coding, 7,747), "tabular" (2,592 cells), "bins_gate" / "tiles_gate" (with
the 8 gating-pattern indicators).  ``study --strategies`` adds the optional controls.
Positive controls (``--strategies``; arms that certainly know where the target is):
``own_goal_source`` (fixed-source advice from a source fitted by the batch learner, FQI, on
the same exploration log for the target's own goal; checked against random weights from 40
random starts in ``own_goal_check/``) and ``planner_advice`` (ε-advice from a scripted driver:
A* on the arena's occupancy grid inflated by the robot's footprint, pure pursuit on the EKF
estimate, the gating respected; its own reach rate from the same starts in ``planner_check/``).
Every arm's gain over ε-greedy is printed beside its minimum detectable difference (95 %
level, 80 % power; ``power.csv``).  ``--protocol eval`` adds greedy evaluation episodes of the
learner's weights at fixed points of each run from fixed starts (goals reached, time to the
goal; ``evaluation.csv``); the learning runs are the paper protocol's, unchanged.  ``--protocol starts``
starts every target episode at a controlled path length from the goal and times it out
(``--start-min-m``, ``--start-max-m``, ``--episode-s``; goals, reach share and time to the goal in
``controlled_starts.csv``): the protocol in which both positive controls are seen.
The paper's 2D simulation study is ``evobot-sim paper2d``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

from evobot_sim.ray_backend import add_address_argument
from evobot_sim.studies import source_check
from evobot_sim.studies.robot_config import PROTOCOLS
from evobot_sim.studies.robot_study import DEFAULT_STRATEGIES, SOURCE_LEARNERS, STRATEGIES
from evobot_sim.robot.features import ROBOT_REPRESENTATIONS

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
    p.add_argument("--representation", choices=ROBOT_REPRESENTATIONS, default=None,
                   help="state features: the paper's separate bins (default), tile coding, tabular, or bins/tiles "
                        "with the 8 gating-pattern indicators appended (bins_gate, tiles_gate)")
    p.add_argument("--source-learner", choices=SOURCE_LEARNERS, default=None,
                   help="how the sources are learned from the exploration: 'online' Q(lambda) (the paper, default) "
                        "or 'fqi' (fitted Q iteration on the logged stream)")
    p.add_argument("--source-gamma", type=float, default=None, metavar="GAMMA",
                   help="discount of the fqi sources (default: the paper's 0.9; online sources and the targets keep "
                        "0.9). 0.95 gives the robot the paper's 2D planning horizon in arena widths (docs/deviations.md)")
    add_kb_rule_arguments(p)
    add_protocol_argument(p)
    p.add_argument("--backend", choices=("process", "ray"), default="process",
                   help="local process pool (default) or Ray (pip install -e .[ray]); same results")
    add_address_argument(p)
    p.add_argument("--json", action="store_true", help="print the JSON summary on stdout")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def add_kb_rule_arguments(p) -> None:
    """``--kb-rule`` / ``--kb-rho``: how the study's knowledge base stores tasks."""
    from agents.som.retentive import RULES

    p.add_argument("--kb-rule", choices=RULES, default=None,
                   help="growth rule of the knowledge base: 'paper' (default: the paper's online update) or a "
                        "retentive rule ('vigilance', 'repair') that keeps every stored task >= --kb-rho; it acts "
                        "where the KB receives tasks after its build (som_advice_kb_update, a growing --kb); a "
                        "--kb file keeps the rule it was saved with")
    p.add_argument("--kb-rho", type=float, default=None, metavar="RHO",
                   help="vigilance of a retentive --kb-rule, in (0, 1] (default 0.95)")


STARTS_OPTIONS = ("start_min_m", "start_max_m", "episode_s")  # --protocol starts (controlled_starts.py)


def add_protocol_argument(p) -> None:
    """``--protocol``: the target protocol (RobotStudyConfig.protocol)."""
    p.add_argument("--protocol", choices=PROTOCOLS, default=None,
                   help="target protocol: 'paper' (the default of study and ablation, and of the demo's paper "
                        "configuration: return and goals of each learning run, Section 4.2; the demo's working "
                        "configuration runs 'starts' unless this is given), "
                        "'eval' (the same runs plus greedy evaluation episodes of the learner's weights at fixed "
                        "points of each run from fixed starts: goals reached and time to the goal) or 'starts' "
                        "(the same arms and budget, every episode from a start at a controlled path distance from "
                        "the goal, timed out after --episode-s: goals, reach share, time to the goal; the protocol "
                        "in which both positive controls are seen; docs/deviations.md)")
    p.add_argument("--start-min-m", type=float, default=None, metavar="M",
                   help="--protocol starts: shortest path length from a start to the goal (default 0.2)")
    p.add_argument("--start-max-m", type=float, default=None, metavar="M",
                   help="--protocol starts: longest path length from a start to the goal (default 0.6)")
    p.add_argument("--episode-s", type=float, default=None, metavar="S",
                   help="--protocol starts: an episode times out after this many seconds (default 30)")


def kb_rule_fields(args) -> dict:
    """The RobotStudyConfig fields ``--kb-rule`` / ``--kb-rho`` set (none when neither is given)."""
    if getattr(args, "kb_rho", None) is not None and getattr(args, "kb_rule", None) in (None, "paper"):
        from evobot_sim.errors import InputError

        raise InputError("--kb-rho: is the vigilance of a retentive rule; add --kb-rule vigilance or repair")
    return {k: v for k, v in (("kb_rule", getattr(args, "kb_rule", None)), ("kb_rho", getattr(args, "kb_rho", None)))
            if v is not None}


def _add_strategies(p, default) -> None:
    p.add_argument("--strategies", nargs="+", choices=STRATEGIES, default=None, metavar="STRATEGY",
                   help=f"arms to run (default: {' '.join(default)}; all: {' '.join(STRATEGIES)})")


def register(sub) -> None:
    p = sub.add_parser("demo", help="the robot study at a reduced scale (≤ 5 minutes on 2 cores)", description=__doc__)
    p.add_argument("--out", default="results/demo", help="report folder (default: results/demo)")
    p.add_argument("--full", action="store_true", help="the paper's scale")
    _add_strategies(p, DEMO_STRATEGIES)
    _add_common(p)
    p.set_defaults(scale="demo")
    q = sub.add_parser("study", help="the robot transfer study (paper scale by default)", description=__doc__)
    q.add_argument("--out", default="results/study")
    q.add_argument("--explore-s", type=float, default=None, help="seconds of random exploration (paper: 3600)")
    q.add_argument("--runs", type=int, default=None, help="runs per target × strategy (paper: 10)")
    q.add_argument("--run-s", type=float, default=None, help="seconds per run (paper: 300)")
    q.add_argument("--physics", choices=("default", "fast"), default=None)
    q.add_argument("--eval-points", type=int, default=None, help="--protocol eval: evaluations per run (default 3)")
    q.add_argument("--eval-starts", type=int, default=None, help="--protocol eval: starts per evaluation (default 8)")
    q.add_argument("--eval-horizon-s", type=float, default=None,
                   help="--protocol eval: seconds per evaluation episode (default 60)")
    _add_strategies(q, DEFAULT_STRATEGIES)
    _add_common(q)
    q.set_defaults(scale="study", full=True)


# The demo's two configurations side by side: the paper's (online Q(lambda) sources on its 803
# features) and the one whose sources work (fitted Q iteration on the logged exploration, features with the
# gating pattern); both with the arms that tell goal knowledge from obstacle avoidance.  Every fixed source and
# the TD-selected advice (6 more arms) would triple the demo's cost: they are in `study --strategies`.
DEMO_STRATEGIES = ("epsilon_greedy", "som_advice", "greedy", "unrelated_kb")
#: the working configuration also runs the positive control (advice from a source fitted for the target's own
#: goal on the same log) under the protocol in which it can be seen (controlled starts, within the sources'
#: reach): the line "can this protocol see goal knowledge?" comes before what SOM advice transfers
DEMO_CONFIGS = {"paper": dict(source_learner="online", representation="bins"),
                "working": dict(source_learner="fqi", representation="tiles_gate",
                                strategies=DEMO_STRATEGIES + ("own_goal_source",), own_goal_starts=10,
                                protocol="starts")}


def _configs(args) -> dict:
    """{name: RobotStudyConfig} to run: both demo configurations, or the one the flags name."""
    from evobot_sim.studies.robot_study import RobotStudyConfig

    base = replace(RobotStudyConfig(), seed=args.seed, epsilon=args.epsilon, arena=args.arena,
                   localization=args.localization, protocol=args.protocol or "paper", **kb_rule_fields(args))
    if not args.full:
        base = replace(base, strategies=DEMO_STRATEGIES, **DEMO)
    for name in ("explore_s", "runs", "run_s", "physics", "strategies", "eval_points", "eval_starts", "eval_horizon_s",
                 *STARTS_OPTIONS):
        v = getattr(args, name, None)
        if v is not None:
            base = replace(base, **{name: tuple(v) if name == "strategies" else v})
    chosen = {k: getattr(args, k) for k in ("representation", "source_learner") if getattr(args, k) is not None}
    given = {k for k in ("strategies", "protocol") if getattr(args, k, None) is not None}  # the same in both
    configs = ({name: replace(base, **{k: v for k, v in kw.items() if k not in given})
                for name, kw in DEMO_CONFIGS.items()} if args.scale == "demo" and not chosen
               else {"": replace(base, **chosen)})
    if getattr(args, "source_gamma", None) is not None:
        fqi = [k for k, c in configs.items() if c.source_learner == "fqi"]
        if not fqi:
            from evobot_sim.errors import InputError

            raise InputError("--source-gamma: sets the discount of fqi sources; add --source-learner fqi")
        configs.update({k: replace(configs[k], fqi=replace(configs[k].fqi, gamma=args.source_gamma)) for k in fqi})
    return configs


def run(args) -> int:
    from evobot_sim.runner import ray_session

    with ray_session(args.backend, args.ray_address, args.workers):  # one Ray connection for all the sweeps
        return _run(args)


def _run(args) -> int:
    import time

    from evobot_sim.robot.floor import raw_rate
    from evobot_sim.studies.robot_study import plan_study, run_robot_studies, run_robot_study

    configs = _configs(args)
    progress = not args.no_progress
    if args.kb is not None and "" not in configs:
        from evobot_sim.errors import InputError

        raise InputError("--kb: the demo's two configurations use different features; say which with --representation")
    first = next(iter(configs.values()))
    start_rate = raw_rate(first.physics, seconds=2.0, arena=first.arena).rate  # the floor's rate, before the run
    t0 = time.perf_counter()
    if "" in configs:
        summaries = {"": run_robot_study(configs[""], args.out, workers=args.workers, progress=progress,
                                         kb_in=args.kb, backend=args.backend)}
    else:  # the two configurations' jobs in one pool, cached in the demo folder
        plans = [plan_study(cfg, f"{args.out}/{name}", args.kb) for name, cfg in configs.items()]
        summaries = dict(zip(configs, run_robot_studies(plans, args.out, workers=args.workers, progress=progress,
                                                        backend=args.backend)))
    wall = round(time.perf_counter() - t0, 1)
    floor, floor_line = physics_floor(summaries, configs, args.workers, wall, start_rate)
    if args.json:
        out = summaries[""] if "" in summaries else summaries
        json.dump({**out, "physics_floor": floor}, sys.stdout, indent=2, default=str)
        print()
        return 0
    for name, summary in summaries.items():
        _print(f"{args.out}/{name}" if name else args.out, name, summary)
    print(f"{args.scale} finished in {wall} s ({args.workers} workers); {floor_line}")
    return 0


def physics_floor(summaries: dict, configs: dict, workers: int, wall_s: float,
                  start_rate: float | None = None) -> tuple[dict, str]:
    """The run's wall time against its physics floor: the machine's raw control-step rate is measured now,
    on the same arena and physics profile, for 2 s, and the faster of that and ``start_rate`` (measured before
    the run) taken (so a slower machine's wall time can be read); and where the workers' time went, by stage
    (the studies' ``stages``: physics at that rate, the rest of each stage, and the pool overhead that is left)."""
    from evobot_sim.robot.floor import measured_floor

    cfg = next(iter(configs.values()))
    total = sum(int(s.get("control_steps", 0)) for s in summaries.values())
    stages: dict[str, list] = {}  # every study's stages, summed: [seconds, control steps]
    for s in summaries.values():
        for name, (seconds, n) in s.get("stages", {}).items():
            stages.setdefault(name, [0.0, 0])
            stages[name][0] += seconds
            stages[name][1] += n
    run = sum(n for _, n in stages.values()) if stages else total  # the control steps this run made
    return measured_floor(run, workers, wall_s, cfg.physics, cfg.arena, before=start_rate, stages=stages,
                          cached_steps=total - run)


def _ci(hw) -> str:
    """A 95 % half-width, "n/a" where it is undefined (a single run)."""
    return "n/a" if hw is None or hw != hw else f"{hw:.0f}"


def power_lines(summary: dict) -> list[str]:
    """Every arm's gain over eps-greedy per target and measure, beside its 95 % Welch CI and its MDD (80 % power)."""
    out = []
    for target, arms in summary.get("power", {}).items():
        for arm, measures in arms.items():
            cells = [f"{m} {e['diff']:+.2f} ± {e['ci95']:.2f} (MDD {e['mdd']:.2f}, {e['verdict']})"
                     for m, e in measures.items() if e.get("diff") is not None]
            if cells:
                out.append(f"{target} {arm} - eps-greedy: " + "; ".join(cells))
    return out


def visibility_lines(summary: dict) -> list[str]:
    """One line per positive control: on which targets each measure sees its gain over eps-greedy (95 % CI)."""
    from evobot_sim.studies.power import visibility

    out = []
    for arm, measures in visibility(summary.get("power", {})).items():
        cells = [f"{m}: {'every target' if v['every_target'] else ', '.join(v['targets_seen']) or 'no target'}"
                 for m, v in measures.items()]
        out.append(f"can this protocol see goal knowledge ({arm} vs eps-greedy)? " + "; ".join(cells))
    return out


def _yes(v) -> str:
    return "n/a" if v is None else "yes" if v else "no"


def _print(out: str, name: str, summary: dict) -> None:
    cfg = summary["config"]
    print(f"{name + ': ' if name else ''}{out}/  (sources: {cfg['source_learner']}, "
          f"features: {summary['representation']}, {summary['n_features']}; source tasks found: "
          f"{', '.join(summary['source_tasks']) or 'none'})")
    for target, row in summary["results"].items():
        cells = "  ".join(f"{s}: {v['mean_return']:.0f} ± {_ci(v['ci95'])} ({v['goals_per_run']} goals)"
                          for s, v in row.items() if v.get("runs"))
        if cells:
            print(f"  {target}  {cells}")
    by_why: dict[str, list[str]] = {}
    for arm, why in (summary.get("skipped_arms") or {}).items():
        by_why.setdefault(why, []).append(arm)
    for why, arms in by_why.items():  # one line per reason: the SOM arms' is "no knowledge base to advise"
        print(f"  not run: {', '.join(arms)} ({why})")
    print(f"  {summary['paper']}")
    ret = summary.get("kb_retention", {})
    if ret.get("present") and ret.get("tasks"):
        nodes = (summary.get("som_map") or {}).get("nodes", summary.get("kb_nodes", "?"))
        print(f"  knowledge base: {nodes} nodes for {ret['tasks']} stored tasks; best-node "
              f"cosine of the stored tasks: min {ret['final_min']:.3f}, mean {ret['final_mean']:.3f} (retention)")
    print(f"  arena check: {summary['arena_check']['line']}")
    src = summary["source_check"]
    for line in (source_check.lines(src) if "tasks" in src else [f"source-policy check: {src['verdict']}"]):
        print(f"  {line}")
    for key, what in (("own_goal_check", "own-goal sources"),):
        if key in summary and "tasks" in summary[key]:
            for line in source_check.lines(summary[key]):
                print(f"  {what}: {line.strip()}")
    if "planner_check" in summary:
        from evobot_sim.studies.planner_check import lines as planner_lines

        for line in planner_lines(summary["planner_check"]):
            print(f"  {line}")
    for line in power_lines(summary):
        print(f"  {line}")
    for line in visibility_lines(summary):
        print(f"  {line}")
    answers = summary.get("transfer", {}).get("answers", {}).get("som_advice", {})
    for target, a in answers.items():
        parts = [f"{what} {_yes(a[key])}" for what, key in (
            ("eps-greedy", "beats_epsilon_greedy"), ("greedy", "beats_greedy"),
            ("the unrelated-knowledge control", "beats_unrelated_kb"), ("every fixed source", "beats_every_fixed_source"))
            if a.get(key) is not None]  # an arm that did not run is left out
        print(f"  SOM advice on {target}: beats {', '.join(parts) or 'no other arm ran'}")
        g = a.get("gain_over", {}).get("epsilon_greedy")
        if g:
            print(f"    its return over eps-greedy, {g['return']:+.0f} = {g['from_goals']:+.0f} from goals "
                  f"{g['from_penalties']:+.0f} from penalised steps (close to a wall or held)")
    sel = summary.get("transfer", {}).get("selection", {}).get("som_advice", {})
    for target, e in sel.items():
        if "winner_is_nearest_share" in e:
            print(f"  winner on {target}: mean cosine {e['mean_winner_cosine']}, nearest source ({e['nearest_source']}) "
                  f"{e['winner_is_nearest_share']} of advised steps vs {e['chance_share']} by chance")
