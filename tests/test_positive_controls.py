"""The positive controls of the robot study (Section 4.2): the own-goal source and its check."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from agents.qlearning.fqi import SparseRows
from arena.layout import load_layout
from evobot_sim.studies import robot_exploration
from evobot_sim.studies.robot_study import RobotStudyConfig, run_robot_study
from evobot_sim.studies.transfer_controls import ExplorationLog, learn_fqi

BASE = replace(RobotStudyConfig(), explore_s=200.0, runs=1, run_s=9.0, physics="fast", targets=("T1", "T2"),
               source_starts=2, source_horizon_s=6.0, arena_poses=100, source_learner="fqi",
               representation="bins_gate", own_goal_starts=2)


class _Recorded(ExplorationLog):
    logs: list = []

    def __init__(self, n_features):
        super().__init__(n_features)
        _Recorded.logs.append(self)


def test_the_own_goal_source_is_the_batch_learners_output_for_the_targets_reward(monkeypatch):
    c = replace(BASE, strategies=("epsilon_greedy", "own_goal_source"))
    plain = robot_exploration.explore_job(replace(c, strategies=("epsilon_greedy",)).to_dict())
    monkeypatch.setattr(robot_exploration, "ExplorationLog", _Recorded)
    _Recorded.logs.clear()
    out = robot_exploration.explore_job(c.to_dict())
    (log,) = _Recorded.logs
    for k in ("patterns", "weights", "weights_unrelated", "seen_at"):  # the sources are untouched by the new fit
        assert np.array_equal(plain[k], out[k]), k
    # the target's reward, written out here from the paper's rule, on the very log the job drove
    L = load_layout("evobot")
    xy, bad = np.array(log.xy), np.array(log.bad)
    rows = SparseRows.from_lists(log.idx, log.n_features)
    n = len(log)
    r, done = [], []
    for t in c.targets:
        g = L.goal(t)
        reached = np.hypot(xy[:, 0] - g.center[0], xy[:, 1] - g.center[1]) <= g.radius
        done.append(reached)
        r.append(np.where(reached, 100.0, np.where(bad, -100.0, -10.0)))
    r, done = np.stack(r, axis=1), np.stack(done, axis=1)
    assert done.any(), "no target reached in the log: the test would prove little"
    W, _ = learn_fqi(rows.take(np.arange(n)), np.array(log.actions), rows.take(np.arange(1, n + 1)), r, done, 5, c.fqi)
    assert out["weights_own_goal"].shape == (2, 5 * log.n_features)
    assert np.array_equal(out["weights_own_goal"], W)  # bit for bit


EVAL = replace(BASE, targets=("T1", "T2"), runs=2, strategies=("epsilon_greedy", "own_goal_source", "planner_advice"),
               protocol="eval", eval_points=2, eval_starts=2, eval_horizon_s=6.0)


@pytest.fixture(scope="module")
def eval_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("positive")
    out = {w: run_robot_study(EVAL, d / f"w{w}", workers=w, progress=False) for w in (1, 2)}
    out["paper"] = run_robot_study(replace(EVAL, protocol="paper"), d / "paper", workers=2, progress=False)
    return out, d


def test_the_eval_protocol_is_identical_with_one_and_two_workers(eval_runs):
    s, d = eval_runs
    for f in ("runs.csv", "evaluation.csv", "power.csv", "transfer.csv", "own_goal_check/source_check.json",
              "planner_check/planner_check.json"):
        assert (d / "w1" / f).read_bytes() == (d / "w2" / f).read_bytes(), f
    assert s[1]["evaluation"] == s[2]["evaluation"] and s[1]["power"] == s[2]["power"]
    e = s[1]["evaluation"]["T1"]
    assert set(e) == {"epsilon_greedy", "own_goal_source", "planner_advice"}
    assert e["epsilon_greedy"]["at_s"] == [14 / 3, 9.0]  # 27 steps at 3 Hz, 2 points
    assert set(s[1]["power"]["T1"]["own_goal_source"]) == {"goals", "eval_goals", "eval_final_reach", "eval_time_s"}
    assert set(s[1]["power_visibility"]) == {"own_goal_source", "planner_advice"}


def test_the_eval_protocol_adds_evaluations_and_changes_no_learning_run(eval_runs):
    s, d = eval_runs
    assert (d / "w2" / "runs.csv").read_bytes() == (d / "paper" / "runs.csv").read_bytes()
    assert "evaluation" not in s["paper"] and not (d / "paper" / "evaluation.csv").exists()
    assert set(s["paper"]["power"]["T1"]["own_goal_source"]) == {"goals"}  # the MDD in goals per run, also in "paper"


def test_the_positive_controls_get_their_checks(eval_runs):
    s, d = eval_runs
    own = s[1]["own_goal_check"]
    assert list(own["tasks"]) == ["T1", "T2"] and own["tasks"]["T1"]["stored"]["starts"] == 2
    pl = s[1]["planner_check"]["tasks"]["T1"]
    assert pl["starts"] == 2 and pl["held_share"] == 0.0  # the planner respects the gating: never held
    # the planner starts where the own-goal sources and the random weights start (the source check's reset seeds)
    own_rows = [r.split(",") for r in (d / "w1" / "own_goal_check" / "source_check_episodes.csv").read_text().split()[1:]]
    pl_rows = [r.split(",") for r in (d / "w1" / "planner_check" / "planner_check_episodes.csv").read_text().split()[1:]]
    assert [r[3:6] for r in own_rows if r[1] == "stored"] == [r[2:5] for r in pl_rows]
    assert s[1]["results"]["T1"]["planner_advice"]["advice_share"] > 0.4  # ε = 0.7 of the steps


def test_the_protocol_is_an_option_of_study_demo_and_ablation_and_paper_by_default():
    from evobot_sim.cli import build_parser
    from evobot_sim.commands.demo import _configs

    assert RobotStudyConfig().protocol == "paper"
    demo = _configs(build_parser().parse_args(["demo"]))  # the working configuration: the protocol that sees
    assert (demo["paper"].protocol, demo["working"].protocol) == ("paper", "starts")
    assert _configs(build_parser().parse_args(["study"]))[""].protocol == "paper"
    assert build_parser().parse_args(["ablation"]).protocol is None  # AblationConfig's default: "paper"
    demo = _configs(build_parser().parse_args(["demo", "--protocol", "eval"]))
    assert all(c.protocol == "eval" for c in demo.values())
    study = _configs(build_parser().parse_args(["study", "--protocol", "eval", "--eval-points", "2", "--eval-starts",
                                                "5", "--eval-horizon-s", "30", "--strategies", "epsilon_greedy",
                                                "own_goal_source", "planner_advice"]))[""]
    assert (study.protocol, study.eval_points, study.eval_starts, study.eval_horizon_s) == ("eval", 2, 5, 30.0)
    assert build_parser().parse_args(["ablation", "--protocol", "eval"]).protocol == "eval"
    with pytest.raises(ValueError, match="protocol"):
        RobotStudyConfig(protocol="other")
