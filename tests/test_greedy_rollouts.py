"""The compiled greedy evaluation (``paper2d.greedy_rollouts``) against the numpy reference and its own
step-by-step loop, where its shortcuts act: rollouts that stand still or cycle are parked, tie blocks
are drawn with parked rollouts in them, and the rest of the horizon is added in closed form.  The
returns and the generator state must stay the reference's.
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.exploration.strategies import EpsilonGreedy
from agents.qlearning.qlambda import ParallelQLambda
from evobot_sim.paper2d.config import Paper2DConfig
from evobot_sim.paper2d.fast_learn import learn_compiled
from evobot_sim.paper2d.nav import EndMask, GoalNav
from evobot_sim.paper2d.world import KinematicWorld2D
from evobot_sim.paper2d import greedy_rollouts as gr
from evobot_sim.paper2d.greedy_rollouts import evaluate_greedy_compiled
from evobot_sim.paper2d.world_kernel import evaluation_inputs

UP, STAY = 0, 8


@pytest.fixture(scope="module")
def world():
    return KinematicWorld2D("paper2d")


def _weights(kind, spec, g):
    W = g.random((6, 9, spec.n_features)) * 10 - 5
    if kind == "stay":  # every rollout stays where it starts: closed form from the first step
        W[:, STAY] += 100.0
    elif kind == "wall":  # walk up into the top wall, then bump there
        W[:, UP] += 100.0
    elif kind == "mixed":  # some stay, some walk into a wall, some wander
        W[0, STAY] += 100.0
        W[1, UP] += 100.0
        W[2, 3] += 100.0  # left
    elif kind == "tied_wall":  # bumping rows with ties: tie blocks keep being drawn while they stand still
        W[:, UP] += 100.0
        W[:3, 5] = W[:3, UP]  # up-left ties with up
        W[3, STAY] = W[3, UP]
    return W


@pytest.mark.parametrize("kind", ["stay", "wall", "mixed", "tied_wall", "random"])
@pytest.mark.parametrize("horizon", [1, 7, 100])
def test_held_rollouts_return_the_references(world, kind, horizon):
    spec = Paper2DConfig().spec(world)
    W = _weights(kind, spec, np.random.default_rng([3, horizon]))
    P = np.array([world.layout.task_pattern(world.layout.task_names[i % 5]) for i in range(6)])
    r1, r2 = np.random.default_rng(7), np.random.default_rng(7)
    np.testing.assert_array_equal(evaluate_greedy_compiled(world, W, spec, P, r2, 30, horizon),
                                  world.evaluate_greedy(W, spec, P, r1, 30, horizon))
    assert r1.random() == r2.random()


def test_learned_weights_evaluate_as_the_reference(world):
    c = Paper2DConfig()
    spec = c.spec(world)
    P = np.array([world.layout.task_pattern(n) for n in world.layout.task_names])
    rng = np.random.default_rng(5)
    learner = ParallelQLambda(5, 1, world.n_actions, spec.n_features, c.qlambda, rng)
    env = GoalNav(world, spec, P, 5, per_agent=True)
    learn_compiled(env, learner, 0, EndMask(EpsilonGreedy(0.3)), 4, rng, max_steps=400)
    W = learner.weights(0)
    r1, r2 = np.random.default_rng(8), np.random.default_rng(8)
    np.testing.assert_array_equal(evaluate_greedy_compiled(world, W, spec, P, r2),
                                  world.evaluate_greedy(W, spec, P, r1))
    assert r1.random() == r2.random()


@pytest.mark.parametrize("kind", ["stay", "wall", "mixed", "tied_wall", "random", "zeros"])
def test_parked_rollouts_are_the_step_by_step_loop(world, kind):
    spec = Paper2DConfig().spec(world)
    P = np.array([world.layout.task_pattern(world.layout.task_names[i % 5]) for i in range(6)])
    for seed in range(4):
        W = np.zeros((6, 9, spec.n_features)) if kind == "zeros" else _weights(kind, spec, np.random.default_rng(seed))
        q_of, feat, req, arena = evaluation_inputs(world, spec, W, P, 6, 25)
        args = (q_of.rows, q_of.env_rows, q_of.F, q_of.n_env, *feat, req, *arena, 6, 25, 60)
        r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
        ret = np.zeros(6 * 25)
        assert gr._rollouts(*args, r2, ret)
        np.testing.assert_array_equal(ret, gr._rollouts_step_by_step(*args, r1))
        assert r1.random() == r2.random()
