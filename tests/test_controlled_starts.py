"""The robot study's "starts" protocol: starts at a controlled path length from the goal, episodes timed out."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from arena.layout import load_layout
from evobot_sim.envs.evobot import EvoBotEnv
from evobot_sim.errors import InputError
from evobot_sim.robot.planner import GoalField, OccupancyGrid
from evobot_sim.studies.controlled_starts import ControlledStarts, episode_measures
from evobot_sim.studies.robot_study import RobotStudyConfig, run_robot_study


@pytest.fixture(scope="module")
def env():
    e = EvoBotEnv(arena="evobot", task="T1", tasks=(), physics="fast")
    yield e
    e.close()


def test_the_path_length_is_at_least_the_straight_line_and_counts_the_way_round(env):
    L = load_layout("evobot")
    goal = L.goal("T1")
    field = GoalField(OccupancyGrid(L, env.world.model), goal.center)
    rng = np.random.default_rng(0)
    ratios = []
    for _ in range(30):
        xy = env.world.random_free_pose(rng)[:2]
        d = field.path_length(xy)
        assert d >= math.dist(xy, goal.center) - 1e-9
        ratios.append(d / math.dist(xy, goal.center))
    assert max(ratios) > 1.05  # some start lies behind an obstacle or a wall bend: the path goes round it
    assert field.path_length(goal.center) < 0.03  # at the goal: (almost) nothing to go


def test_the_starts_lie_in_the_band_and_are_the_same_for_every_arm(env):
    goal = env.layout.goal("T2")
    a = ControlledStarts(env.world, goal, 0.2, 0.6, np.random.default_rng([0, 18, 1, 0]))
    first = [a() for _ in range(8)]
    assert all(0.2 <= d <= 0.6 for d in a.distances)
    for p in first:
        assert env.world.footprint_clear(p[:2]) and math.dist(p[:2], goal.center) > goal.radius
    env.reset(seed=5)  # another arm's history of the world changes nothing of the starts
    for _ in range(20):
        env.step(0)
    b = ControlledStarts(env.world, goal, 0.2, 0.6, np.random.default_rng([0, 18, 1, 0]))
    assert all(np.array_equal(p, b()) for p in first)
    _, info = env.reset(seed=1, options={"start": first[0]})
    assert np.allclose(info["pose"][:2], first[0][:2], atol=1e-3)


def test_an_impossible_band_is_a_one_line_input_error(env):
    with pytest.raises(InputError, match="no free start at path length 5-6 m"):
        ControlledStarts(env.world, env.layout.goal("T1"), 5.0, 6.0, np.random.default_rng(0), max_tries=50)()
    with pytest.raises(InputError, match="start_min_m < start_max_m"):
        ControlledStarts(env.world, env.layout.goal("T1"), 0.6, 0.2, np.random.default_rng(0))


def test_the_episode_measures_censor_at_the_cap_and_drop_the_episode_the_run_cut_short():
    steps, reached = np.array([3, 10, 6, 4]), np.array([True, False, True, False])  # the last was cut by the budget
    share, t = episode_measures(steps, reached, cap=10, control_hz=2.0)
    assert share == pytest.approx(2 / 3) and t == pytest.approx((3 + 10 + 6) / 3 / 2.0)


STARTS = replace(RobotStudyConfig(), explore_s=200.0, runs=2, run_s=12.0, physics="fast", targets=("T1", "T2"),
                 source_starts=2, source_horizon_s=6.0, arena_poses=100, source_learner="fqi",
                 representation="bins_gate", own_goal_starts=2,
                 strategies=("epsilon_greedy", "own_goal_source", "planner_advice"), protocol="starts", episode_s=4.0)


@pytest.fixture(scope="module")
def starts_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("starts")
    return {w: run_robot_study(STARTS, d / f"w{w}", workers=w, progress=False) for w in (1, 2)}, d


def test_the_starts_protocol_is_identical_with_one_and_two_workers(starts_runs):
    s, d = starts_runs
    for f in ("runs.csv", "controlled_starts.csv", "power.csv"):
        assert (d / "w1" / f).read_bytes() == (d / "w2" / f).read_bytes(), f
    assert s[1]["controlled_starts"] == s[2]["controlled_starts"] and s[1]["power"] == s[2]["power"]
    assert set(s[1]["power"]["T1"]["own_goal_source"]) == {"goals", "reach_share", "time_to_goal_s"}


def test_the_starts_protocol_times_episodes_out_and_starts_in_the_band(starts_runs):
    s, _ = starts_runs
    for t, arms in s[1]["controlled_starts"].items():
        for arm, e in arms.items():
            assert 0.2 <= e["start_distance_m"][0] <= 0.6, (t, arm)
            assert e["time_to_goal_s"][0] <= 4.0 + 1e-9  # censored at the 4 s time-out
    # 12 s of episodes of at most 4 s: the planner's advice reaches the goal more than once per run
    print({t: a["planner_advice"]["goals"] for t, a in s[1]["controlled_starts"].items()})
    assert all(a["planner_advice"]["goals"][0] > 1 for a in s[1]["controlled_starts"].values())


def test_the_starts_options_reach_the_config_of_study_demo_and_ablation():
    from evobot_sim.cli import build_parser
    from evobot_sim.commands.demo import _configs

    args = ["--protocol", "starts", "--start-min-m", "0.1", "--start-max-m", "0.5", "--episode-s", "20"]
    study = _configs(build_parser().parse_args(["study", *args]))[""]
    assert (study.protocol, study.start_min_m, study.start_max_m, study.episode_s) == ("starts", 0.1, 0.5, 20.0)
    assert all(c.episode_s == 20.0 for c in _configs(build_parser().parse_args(["demo", *args])).values())
    a = build_parser().parse_args(["ablation", *args])
    assert (a.protocol, a.start_max_m) == ("starts", 0.5)
    with pytest.raises(ValueError, match="start_min_m < start_max_m"):
        RobotStudyConfig(protocol="starts", start_min_m=0.6, start_max_m=0.2)


def test_the_checks_reach_is_tabulated_against_the_path_length(starts_runs):
    s, d = starts_runs
    table = s[1]["reach_distance"]
    assert set(table) == {"sources", "own_goal", "planner"}
    for check, tasks in table.items():
        for task, policies in tasks.items():
            for policy, cells in policies.items():
                starts = sum(n for _, _, n, _ in cells)
                assert starts == 2 and all(0 <= k <= n for _, _, n, k in cells), (check, task, policy)
    rows = (d / "w1" / "reach_distance.csv").read_text().splitlines()
    assert rows[0].startswith("check,task,policy,bin_lo_m") and len(rows) > 1
    assert (d / "w1" / "reach_distance.csv").read_bytes() == (d / "w2" / "reach_distance.csv").read_bytes()
