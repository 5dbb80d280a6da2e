"""The robot study's configuration (Section 4.2): one frozen dataclass, the strategies and source learners.

Everything the study depends on is a field of :class:`RobotStudyConfig` (printed into every
summary.json); :mod:`evobot_sim.studies.robot_study` runs it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from agents.qlearning.fqi import FQIConfig
from agents.som.gsom import GSOMConfig
from agents.som.retentive import GrowthRule
from agents.qlearning.qlambda import QLambdaConfig
from evobot_sim.robot.features import ROBOT_REPRESENTATIONS
from evobot_sim.strategy_registry import StrategyRegistry

__all__ = ["REGISTRY", "ADVISED", "POSITIVE_CONTROLS", "PROTOCOLS", "DEFAULT_STRATEGIES", "RobotStudyConfig", "SFQL", "SOURCE_LEARNERS", "STRATEGIES", "ZERO_INIT",
           "make_env"]

#: the robot study's arms and their seed ids (the target runs' streams use them).
#: som_advice_kb_update: SOM advice whose knowledge base also receives each target it learned
#: (Algorithm 2's last line), so T2 and T3 can use T1 (and T2); greedy: ε = 0; *_zero: zero-initialised
#: weights; fixed_source / unrelated_kb: the transfer controls (transfer_controls.py); som_advice_td: the
#: advising node chosen by TD error (agents/exploration/advice_selection.py); sfql, sfql_oracle_w (the
#: target's true reward weights), sfql_frozen (GPI over frozen sources) and gpi_advice (SOM advice's
#: ε-advice chosen by GPI over the sources' ψ): successor features (robot_sfql.py); the positive controls
#: own_goal_source (fixed-source advice from a source fitted, by the study's batch learner on the same exploration
#: log, for the target's own goal: transfer_controls.own_goal_sources) and planner_advice (ε-advice from a scripted
#: A* + pure-pursuit driver to the target's goal: evobot_sim/robot/planner.py, planner_check.py)
REGISTRY = StrategyRegistry("robot study", {
    "epsilon_greedy": 0, "som_advice": 1, "som_advice_kb_update": 2, "greedy": 3,
    "epsilon_greedy_zero": 4, "som_advice_zero": 5, "fixed_source": 6, "unrelated_kb": 7, "som_advice_td": 8,
    "sfql": 9, "sfql_oracle_w": 10, "gpi_advice": 11, "sfql_frozen": 12,
    "own_goal_source": 13, "planner_advice": 14})
STRATEGIES = REGISTRY.names
SOURCE_LEARNERS = ("online", "fqi")
DEFAULT_STRATEGIES = STRATEGIES[:4]
ADVISED = ("som_advice", "som_advice_kb_update", "som_advice_zero", "fixed_source", "unrelated_kb", "som_advice_td",
           "own_goal_source")
CONTROLS = ("fixed_source", "unrelated_kb")  # need more than the study's knowledge base
ZERO_INIT = ("epsilon_greedy_zero", "som_advice_zero")
SFQL = ("sfql", "sfql_oracle_w", "gpi_advice", "sfql_frozen")  # need the sources' successor features from step 1 (robot_sfql.py)
POSITIVE_CONTROLS = ("own_goal_source", "planner_advice")  # arms that certainly carry knowledge of the target's goal
#: "paper": the paper's target protocol (Section 4.2: the return and the goals of each run); "eval": the same
#: learning runs, plus greedy evaluation episodes of the learner's weights at fixed points of each run from a fixed
#: set of starts (as the 2D study's evaluation curves, Section 4.1; evaluation.py); "starts": the same arms and
#: budget, every target episode from a start at a controlled path distance from the goal and at most episode_s
#: long (controlled_starts.py)
PROTOCOLS = ("paper", "eval", "starts")


@dataclass(frozen=True)
class RobotStudyConfig:
    """Everything the robot study depends on; defaults are the paper's scale."""

    arena: str = "evobot"
    seed: int = 0
    explore_s: float = 3600.0  # paper: 1 h of random exploration
    targets: tuple[str, ...] = ("T1", "T2", "T3")
    runs: int = 10
    run_s: float = 300.0  # paper: 300 s per run
    epsilon: float = 0.7  # paper, both strategies
    strategies: tuple[str, ...] = DEFAULT_STRATEGIES
    winner: str = "episode"
    physics: str = "default"  # "fast": 10 solver iterations (bounded drift, tests/test_world.py)
    localization: str = "tracked"  # fitted profiles: "tracked" (position fixes) or "evobot" (drifts)
    control_hz: float = 3.0
    representation: str = "bins"  # "bins" (paper), "tiles" or "tabular"
    # the checks, run after the exploration: frozen greedy source policies vs random
    # weights (source_check.py) and the share of poses that count as "close" (arena_check.py)
    source_starts: int = 20
    source_horizon_s: float = 60.0
    arena_poses: int = 5000
    # engine "dense": the one "auto" picks for the 803 bins anyway (same numbers); for the larger tile and
    # tabular vectors Watkins' cuts after most exploratory steps make the deferred engine flush every weight
    # of the task anyway, 2-3x slower than dense here (evobot-sim bench env --representation ...)
    qlambda: QLambdaConfig = field(default_factory=lambda: QLambdaConfig(cut_traces=True, engine="dense"))
    gsom: GSOMConfig = field(default_factory=GSOMConfig)
    # how the sources are learned from the exploration stream ("online": the paper's Q(lambda);
    # "fqi": fitted Q iteration on the logged stream, transfer_controls.py), and the unrelated-goal sources of
    # the unrelated_kb control (as many as the layout has stimuli; learned only when that strategy runs)
    source_learner: str = "online"
    fqi: FQIConfig = field(default_factory=FQIConfig)
    # how the knowledge base stores tasks (agents/som/retentive.py): the paper's online update
    # ("paper", the default) or a retentive rule ("vigilance", "repair") keeping every stored task >= kb_rho;
    # it matters where the KB receives tasks after the build (som_advice_kb_update, a --kb that grows)
    kb_rule: str = "paper"
    kb_rho: float = 0.95
    # the positive controls' checks: random starts of the own-goal sources' check (vs random weights) and of
    # the planner's reach check (the same starts)
    own_goal_starts: int = 40
    # the target protocol (PROTOCOLS); "eval": eval_points evaluations per run (after each eval_points-th of
    # run_s), each eval_starts greedy episodes of at most eval_horizon_s from the same starts for every arm and run
    protocol: str = "paper"
    eval_points: int = 3
    eval_starts: int = 8
    eval_horizon_s: float = 60.0
    # "starts": every target episode starts at a path length in [start_min_m, start_max_m] from the goal and
    # ends at it or after episode_s
    start_min_m: float = 0.2
    start_max_m: float = 0.6
    episode_s: float = 30.0

    def __post_init__(self) -> None:
        if self.representation not in ROBOT_REPRESENTATIONS:
            raise ValueError(f"representation must be one of {ROBOT_REPRESENTATIONS}, got {self.representation!r}")
        bad = [s for s in self.strategies if s not in STRATEGIES]
        if bad:
            raise ValueError(f"unknown strategies {bad} (known: {', '.join(STRATEGIES)})")
        if self.source_learner not in SOURCE_LEARNERS:
            raise ValueError(f"source_learner must be one of {SOURCE_LEARNERS}, got {self.source_learner!r}")
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if min(self.eval_points, self.eval_starts, self.own_goal_starts) < 1 or not self.eval_horizon_s > 0:
            raise ValueError("eval_points, eval_starts and own_goal_starts must be >= 1 and eval_horizon_s > 0")
        if not (0 <= self.start_min_m < self.start_max_m) or not self.episode_s > 0:
            raise ValueError(f"need 0 <= start_min_m < start_max_m and episode_s > 0, got {self.start_min_m}, "
                             f"{self.start_max_m}, {self.episode_s}")
        self.growth_rule  # a bad kb_rule or kb_rho: ValueError naming it

    @property
    def growth_rule(self) -> GrowthRule:
        """The knowledge base's growth rule."""
        return GrowthRule(self.kb_rule, self.kb_rho)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "RobotStudyConfig":
        d = dict(d)
        d["qlambda"], d["gsom"] = QLambdaConfig(**d["qlambda"]), GSOMConfig(**d["gsom"])
        d["fqi"] = FQIConfig(**d["fqi"]) if "fqi" in d else FQIConfig()  # summaries written before the growth rules
        d["targets"], d["strategies"] = tuple(d["targets"]), tuple(d["strategies"])
        return cls(**d)

    def steps(self, seconds: float) -> int:
        return int(round(seconds * self.control_hz))


def make_env(c: RobotStudyConfig, task: str | None, steps: int):
    from evobot_sim.envs.evobot import EvoBotEnv

    return EvoBotEnv(arena=c.arena, task=task, tasks=(), max_episode_steps=steps + 1, terminate_on_goal=task is not None,
                     physics=c.physics, control_hz=c.control_hz, localization_profile=c.localization,
                     representation=c.representation)
