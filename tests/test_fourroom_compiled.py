"""The four-room study's compiled loop gives the reference's runs (agents.episodes.learn), arm by arm."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest

from agents.episodes import learn
from agents.exploration import EpsilonBetaGreedy, EpsilonGreedy, SimilarityGatedAdvice, SOMAdvice
from agents.qlearning import QLambdaConfig, make_learner
from agents.sf.kernels import npy_dot
from agents.similarity import cosine_to_rows
from agents.som import GSOMConfig, KnowledgeBase
from arena.grid_layout import load_grid
from evobot_sim.cli import main
from evobot_sim.errors import InputError
from evobot_sim.fourroom.arms import ARMS, WinnerCounter
from evobot_sim.fourroom.fast_learn import compilable, learn_compiled
from evobot_sim.fourroom.fast_sf import pairwise_sum
from evobot_sim.fourroom.features import StateFeatures, TabularStateFeatures, draw_tasks
from evobot_sim.fourroom.kernels import cosines, lane_dot, lane_order
from evobot_sim.fourroom.study import FourRoomConfig, check_size, run_arm
from evobot_sim.fourroom.task_env import FourRoomTaskEnv
from evobot_sim.fourroom.world import FourRoomWorld


@pytest.fixture(scope="module")
def world():
    return FourRoomWorld(load_grid("fourroom"))


def _cfg(engine: str) -> dict:
    c = FourRoomConfig(trials=3, tasks=3, transitions=700, trials_per_job=3, kb_iterations=60, engine=engine)
    return {**asdict(c), "arms": list(c.arms)}


@pytest.mark.parametrize("arm", ARMS)
def test_compiled_arm_equals_the_reference_run(arm):
    """Reward per task, episodes, goals, advised steps, winner shares, GPI shares: the same numbers."""
    ref, fast = run_arm(_cfg("python"), arm, [0, 1, 2]), run_arm(_cfg("compiled"), arm, [0, 1, 2])
    for k, v in ref.items():
        if isinstance(v, np.ndarray):
            assert np.array_equal(v, fast[k], equal_nan=True), (arm, k)
    assert ref["episodes"].min() >= 3


def _task(world, seed, B=4):
    w = draw_tasks(np.random.default_rng(seed), 1, world.n_classes)[0]
    feats = StateFeatures(world)
    cfg = QLambdaConfig(alpha=0.5, gamma=0.95, lam=0.0, init="zeros", engine="dense")
    return FourRoomTaskEnv(world, w, B, feats), make_learner(B, 1, 4, feats.n_features, cfg)


@pytest.fixture(scope="module")
def kbs(world):
    """Knowledge bases of two earlier tasks' Q weights, learned by the reference loop."""
    out = [KnowledgeBase(4, StateFeatures(world).n_features, config=GSOMConfig(n_iter=40), seed=i) for i in range(4)]
    for t in range(2):
        env, learner = _task(world, 10 + t)
        learn(env, learner, 0, EpsilonGreedy(0.3), 1500, np.random.default_rng(t), max_steps=200, step_budget=1500)
        for b, kb in enumerate(out):
            kb.add_task(learner.weights(0)[b])
    return out


@pytest.mark.parametrize("kind", ["epsilon_greedy", "som_advice", "epsilon_beta", "gated"])
def test_compiled_episode_log_equals_learn(world, kbs, kind):
    """Every field of the episode log, per episode: bit for bit, but the SOM cosines (BLAS in the reference)."""
    logs, weights = [], []
    for fast in (False, True):
        env, learner = _task(world, 3)
        inner = {"epsilon_greedy": EpsilonGreedy(0.15), "som_advice": SOMAdvice(kbs, 0.3),
                 "epsilon_beta": EpsilonBetaGreedy(kbs, 0.15, 0.3), "gated": SimilarityGatedAdvice(kbs, 0.4, 0.2)}[kind]
        strategy = inner if kind == "epsilon_greedy" else WinnerCounter(inner, 4, max(len(kb.nodes) for kb in kbs))
        rng = np.random.default_rng(7)
        run = learn_compiled if fast else learn
        assert compilable(env, learner, strategy) is None
        kw = dict(max_steps=200, step_budget=2500)
        logs.append(run(env, learner, 0, strategy, 2500, rng, **kw))
        weights.append((learner.W.copy(), rng.random(), getattr(strategy, "counts", None)))
    a, b = logs
    for f in ("returns", "discounted", "steps", "reached", "advice", "advice_differs", "random", "reuse"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert np.allclose(a.winner_cos, b.winner_cos, rtol=1e-12, atol=1e-15, equal_nan=True)
    assert np.array_equal(weights[0][0], weights[1][0]) and weights[0][1] == weights[1][1]  # weights, rng state
    if kind != "epsilon_greedy":
        assert np.array_equal(weights[0][2], weights[1][2]) and a.advice.sum() > 0


def test_lane_order_sums_are_einsums():
    rng = np.random.default_rng(0)
    for F in (8, 13, 64, 1976):
        for _ in range(20):
            act = np.sort(rng.choice(F, size=min(F, 13), replace=False)).astype(np.int64)
            order = np.zeros(13, np.int64)
            lane_order(act, len(act), F, order)
            M = rng.normal(size=(4, F))
            phi = np.zeros(F)
            phi[act] = 0.3
            q = np.einsum("af,f->a", M, phi)
            assert [lane_dot(M, a, order, len(act), 0.3) for a in range(4)] == q.tolist()


def test_cosines_are_eq1_and_pairwise_sum_is_numpys():
    rng = np.random.default_rng(1)
    nodes = rng.normal(size=(9, 200))
    x = rng.normal(size=200) * (rng.random(200) < 0.5)
    c = np.zeros(9)
    win, xn = cosines(x, np.ascontiguousarray(nodes.T), np.linalg.norm(nodes, axis=1), 9, np.zeros(9), np.zeros(9), c)
    ref = cosine_to_rows(nodes, x)
    assert np.allclose(c, ref, rtol=1e-13) and win == ref.argmax() and xn == np.sqrt(npy_dot(x, x))
    for k in range(1, 40):
        for n in range(1, k + 1):
            row = np.zeros((1, k))
            row[0, :n] = 0.37
            assert pairwise_sum(0.37 * 0.37, n, k) == (row * row).sum(axis=1)[0]


def test_tabular_features_too_many_states_is_a_one_line_input_error(world):
    f = TabularStateFeatures(world, 2)
    f(np.array([0, 1]), np.zeros(2, np.int64))
    with pytest.raises(InputError) as e:
        f(np.array([2]), np.zeros(1, np.int64))
    msg = str(e.value)
    assert "more than max_states=2" in msg and "fourroom.grid" in msg and "\n" not in msg
    assert f(np.array([1]), np.zeros(1, np.int64)).shape == (1, 2)  # the numbering is left as it was
    for bad in (0, (world.n_cells << world.n_objects) + 1, 2.5):
        with pytest.raises(InputError, match="max_states must be an integer in 1.."):
            TabularStateFeatures(world, bad)


def test_a_learner_too_large_for_memory_is_a_one_line_input_error():
    cfg = FourRoomConfig(features="tabular", max_states=600_000)
    with pytest.raises(InputError) as e:
        check_size(cfg, "sfql", 10**4, 4, 600_000, 4)
    assert "GB" in str(e.value) and "lower max_states" in str(e.value) and "\n" not in str(e.value)
    check_size(FourRoomConfig(), "sfql", 10, 4, 1976, 4)  # the study's own size fits


def test_command_tabular_overflow_exits_2_in_one_line(tmp_path, capsys):
    argv = ["fourroom", "--state-features", "tabular", "--max-states", "20", "--trials", "1", "--tasks", "1",
            "--transitions", "100", "--arms", "qlearning", "--workers", "1", "--no-progress", "--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "more than max_states=20" in err and err.count("\n") == 1
