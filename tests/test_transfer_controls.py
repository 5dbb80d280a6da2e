"""Source learners, the controls that tell goal knowledge from obstacle avoidance, the verdicts."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agents.exploration.strategies import ADVICE, SOMAdvice
from arena.layout import load_layout
from evobot_sim.studies.robot_study import RobotStudyConfig, run_robot_study
from evobot_sim.studies.transfer_controls import FixedNodes, disc_rewards, pattern_rewards, unrelated_goals


def test_fixed_source_control_follows_its_one_node_on_every_advised_step():
    rng = np.random.default_rng(0)
    A, F = 5, 30
    w = rng.normal(size=A * F)
    strat = SOMAdvice(FixedNodes(w), epsilon=1.0)
    for _ in range(50):
        phi = (rng.random((1, F)) < 0.2).astype(float)
        W_T = rng.random((1, A, F))
        d = strat.select(np.einsum("baf,bf->ba", W_T, phi), W_T, phi, rng)
        assert d.source[0] == ADVICE and d.winner[0] == 0
        assert d.action[0] == int(np.argmax(w.reshape(A, F) @ phi[0]))


def test_unrelated_goals_keep_away_from_every_goal_and_obstacle():
    L = load_layout("evobot")
    g = unrelated_goals(L, 3, np.random.default_rng(4))
    assert g.shape == (3, 2)
    np.testing.assert_array_equal(g, unrelated_goals(L, 3, np.random.default_rng(4)))  # seeded
    for p in g:
        assert all(math.dist(p, goal.center) >= 0.36 for goal in L.goals)  # 0.4 m, less a tenth if crowded
        assert (p >= L.free_lo + 0.18).all() and (p <= L.free_hi - 0.18).all()
        for b in L.obstacles:  # Euclidean distance to the box
            gap = np.maximum(np.maximum(np.asarray(b.lo) - p, p - np.asarray(b.hi)), 0.0)
            assert np.hypot(*gap) >= 0.18  # 0.2 m, less a tenth if crowded
    assert min(math.dist(a, b) for i, a in enumerate(g) for b in g[i + 1:]) >= 0.36


def test_rewards_of_patterns_and_discs():
    pats = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    r, reached = pattern_rewards(np.array([1.0, 0, 0]), False, pats)
    assert r.tolist() == [100.0, -10.0] and reached.tolist() == [True, False]
    r, _ = pattern_rewards(np.array([0.0, 0, 0]), True, pats)
    assert r.tolist() == [-100.0, -100.0]
    # a whole log at once is each step's rewards, stacked (the FQI learner's path)
    bits, bad = np.array([[1.0, 0, 0], [0, 0, 0], [1.0, 1.0, 0]]), np.array([False, True, True])
    R, D = pattern_rewards(bits, bad, pats)
    for k in range(3):
        rk, dk = pattern_rewards(bits[k], bool(bad[k]), pats)
        assert R[k].tolist() == rk.tolist() and D[k].tolist() == dk.tolist()
    assert R.tolist() == [[100.0, -10.0], [-100.0, -100.0], [100.0, 100.0]]
    assert pattern_rewards(bits, bad, np.zeros((0, 3)))[0].shape == (3, 0)
    r, reached = disc_rewards(np.array([[0.0, 0.0], [1.0, 1.0]]), np.array([False, True]), np.array([[0.05, 0.0]]))
    assert r[:, 0].tolist() == [100.0, -100.0] and reached[:, 0].tolist() == [True, False]


TINY = replace(RobotStudyConfig(), explore_s=300.0, runs=1, run_s=9.0, physics="fast", targets=("T1",),
               strategies=("epsilon_greedy", "som_advice", "fixed_source", "unrelated_kb", "som_advice_td"),
               source_starts=2, source_horizon_s=6.0, arena_poses=100, source_learner="fqi",
               representation="bins_gate")


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("controls")
    return {w: run_robot_study(TINY, d / f"w{w}", workers=w, progress=False) for w in (1, 2)}, d


def test_controls_are_identical_with_one_and_two_workers(tiny_runs):
    summaries, d = tiny_runs
    assert (d / "w1" / "runs.csv").read_bytes() == (d / "w2" / "runs.csv").read_bytes()
    assert (d / "w1" / "transfer.csv").read_bytes() == (d / "w2" / "transfer.csv").read_bytes()
    s = summaries[1]
    arms = set(s["results"]["T1"])
    assert {"epsilon_greedy", "som_advice", "unrelated_kb", "som_advice_td"} <= arms
    assert {a for a in arms if a.startswith("fixed_source:")} == {f"fixed_source:{n}" for n in s["source_tasks"]}
    assert (d / "w1" / "knowledge_base_unrelated.npz").is_file()
    v = s["transfer"]["differences"]["som_advice"]["T1"]
    assert {"epsilon_greedy", "unrelated_kb"} <= set(v) and set(v["epsilon_greedy"]) == {"return", "goals", "penalised"}
    assert s["source_learning_s"] is not None and s["source_learning_s"] >= 0


def test_a_return_difference_is_its_goals_and_its_penalised_steps(tiny_runs):
    """Every run has the same number of steps, so ΔR = 110 Δgoals − 90 Δpenalised exactly (up to the rounding of the
    two differences to 0.01): the split that tells goal knowledge from keeping off the walls."""
    summaries, _ = tiny_runs
    gains = summaries[1]["transfer"]["answers"]["som_advice"]["T1"]["gain_over"]
    assert set(gains) >= {"epsilon_greedy", "unrelated_kb"}
    for g in gains.values():
        assert abs(g["from_goals"] + g["from_penalties"] - g["return"]) <= 110 * 0.005 + 90 * 0.005 + 1e-6


def test_fqi_sources_learn_the_gating_from_a_short_log(tiny_runs):
    """At this scale (300 s, 2 starts) the reach rate cannot be resolved; what a bug would break is that the
    gate-aware FQI policies get held far less often than random weights (measured: ~0 vs ~0.8 of the steps)."""
    summaries, _ = tiny_runs
    tasks = summaries[1]["source_check"]["tasks"]
    assert tasks, "no source task found in the tiny exploration"
    for t in tasks.values():
        assert t["stored"]["held_share"] < t["random"]["held_share"] - 0.2


def test_the_online_learner_is_still_the_default_and_fqi_sees_the_same_stream(tmp_path):
    from evobot_sim.studies.robot_exploration import explore_job as _explore_job

    assert RobotStudyConfig().source_learner == "online" and RobotStudyConfig().representation == "bins"
    base = replace(TINY, explore_s=40.0, strategies=("epsilon_greedy",))
    on = _explore_job(replace(base, source_learner="online").to_dict())
    fq = _explore_job(base.to_dict())
    np.testing.assert_array_equal(on["seen_at"], fq["seen_at"])  # same trajectory, same discoveries
    np.testing.assert_array_equal(on["patterns"], fq["patterns"])


def test_demo_runs_the_paper_and_the_working_configuration_side_by_side():
    from evobot_sim.cli import build_parser
    from evobot_sim.commands.demo import DEMO_STRATEGIES, _configs

    both = _configs(build_parser().parse_args(["demo"]))
    assert set(both) == {"paper", "working"}
    assert (both["paper"].source_learner, both["paper"].representation) == ("online", "bins")
    assert (both["working"].source_learner, both["working"].representation) == ("fqi", "tiles_gate")
    assert both["paper"].strategies == DEMO_STRATEGIES == ("epsilon_greedy", "som_advice", "greedy", "unrelated_kb")
    # the working configuration adds the positive control, whose check uses 10 starts in the demo
    assert both["working"].strategies == DEMO_STRATEGIES + ("own_goal_source",)
    assert both["working"].own_goal_starts == 10 and both["paper"].own_goal_starts == 40
    for c in both.values():
        assert c.seed == 0 and c.explore_s == 1800.0
    one = _configs(build_parser().parse_args(["demo", "--source-learner", "fqi"]))
    assert list(one) == [""] and one[""].source_learner == "fqi" and one[""].representation == "bins"
    more = _configs(build_parser().parse_args(["demo", "--strategies", "som_advice", "fixed_source"]))
    assert all(c.strategies == ("som_advice", "fixed_source") for c in more.values())
    study = _configs(build_parser().parse_args(["study"]))
    assert list(study) == [""] and study[""].source_learner == "online" and study[""].runs == 10


def test_source_gamma_sets_the_fqi_discount_only():
    from evobot_sim.cli import build_parser
    from evobot_sim.commands.demo import _configs
    from evobot_sim.errors import InputError

    both = _configs(build_parser().parse_args(["demo", "--source-gamma", "0.95"]))
    assert both["working"].fqi.gamma == 0.95 and both["paper"].fqi.gamma == 0.9
    assert both["paper"].qlambda.gamma == both["working"].qlambda.gamma == 0.9  # the targets keep the paper's
    with pytest.raises(InputError, match="--source-gamma"):
        _configs(build_parser().parse_args(["study", "--source-gamma", "0.95"]))  # online sources: refused


def test_source_grid_crosses_fqi_discounts_but_not_online_ones():
    from evobot_sim.studies.source_grid import SourceGridConfig, _label

    cells = SourceGridConfig(learners=("online", "fqi"), representations=("tiles_gate",), seeds=(0,),
                             fqi_gammas=(0.9, 0.95)).cells()
    assert [(c.source_learner, c.fqi.gamma) for c in cells] == [("online", 0.9), ("fqi", 0.9), ("fqi", 0.95)]
    assert [_label(c) for c in cells] == ["online-tiles_gate-0", "fqi-tiles_gate-0", "fqi-g0.95-tiles_gate-0"]
