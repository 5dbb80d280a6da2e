"""evobot_sim/paper2d/world.py: moves, bumps, bounds, env bits, rewards, batched evaluation."""

from __future__ import annotations

import numpy as np
import pytest

from agents.features import FeatureSpec
from evobot_sim.paper2d.world import ACTION_NAMES, KinematicWorld2D

SPEC = FeatureSpec.paper_2d(size=30, bins=100)
PAT = {f"task{i + 1}": p for i, p in enumerate(np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 1]], float))}


@pytest.fixture(scope="module")
def world():
    return KinematicWorld2D("paper2d")


@pytest.fixture(scope="module")
def oworld():
    return KinematicWorld2D("paper2d_obstacles")


# ---------------------------------------------------------------------------- moves
EXPECTED = {  # the authors' transition.m: v*dt = 1.2 along each moving axis
    "up": (0, 1.2), "right": (1.2, 0), "down": (0, -1.2), "left": (-1.2, 0),
    "up-right": (1.2, 1.2), "up-left": (-1.2, 1.2), "down-right": (1.2, -1.2), "down-left": (-1.2, -1.2),
    "stay": (0, 0),
}


def test_each_action_moves_exactly(world):
    assert ACTION_NAMES == tuple(EXPECTED)
    pos = np.full((9, 2), 15.0)
    new, bumped = world.step(pos, np.arange(9))
    np.testing.assert_allclose(new - pos, [EXPECTED[n] for n in ACTION_NAMES], atol=1e-12)
    assert not bumped.any()
    np.testing.assert_array_equal(pos, 15.0)  # input untouched
    assert not np.shares_memory(new, pos)


def test_euclidean_diagonals_keep_the_speed():
    w = KinematicWorld2D("paper2d", diagonal="euclidean")
    d, _ = w.step(np.full((9, 2), 15.0), np.arange(9))
    np.testing.assert_allclose(np.linalg.norm(d - 15.0, axis=1), [1.2] * 8 + [0.0])


def test_bump_stays_and_costs_100(world):
    pos = np.array([[0.6, 15.0], [15.0, 29.4], [29.0, 29.0], [15.0, 15.0]])
    new, bumped = world.step(pos, np.array([3, 0, 4, 3]))  # left, up, up-right into walls; left is free
    np.testing.assert_array_equal(bumped, [True, True, True, False])
    np.testing.assert_array_equal(new[:3], pos[:3])
    r, reached = world.task_rewards(world.env_bits(new), bumped, PAT["task2"][None])
    np.testing.assert_array_equal(r[:, 0], [-100, -100, -100, -10])
    assert not reached.any()


def test_moves_cannot_jump_through_a_thin_obstacle(oworld):
    # bar_v is x 9.5..10.5: a 1.2 move from 9.4 would land at 10.6, past the bar
    pos = np.array([[9.4, 5.0], [10.6, 5.0], [9.4, 11.0], [8.0, 9.0]])
    new, bumped = oworld.step(pos, np.array([1, 3, 1, 0]))  # right, left, right (above bar), up into bar_h
    np.testing.assert_array_equal(bumped, [True, True, False, True])
    np.testing.assert_array_equal(new[bumped], pos[bumped])


def test_invalid_actions_are_refused(world):
    for a in (-1, 9):
        with pytest.raises(ValueError, match="actions"):
            world.step(np.zeros((1, 2)) + 15, np.array([a]))


@pytest.mark.parametrize("name", ["paper2d", "paper2d_obstacles"])
def test_random_walks_never_leave_the_free_space(name):
    w = KinematicWorld2D(name)
    rng = np.random.default_rng(1)
    pos = w.random_free_positions(rng, 2000)
    assert w.is_free(pos).all()
    n_bumps = 0
    for _ in range(200):
        pos, bumped = w.step(pos, rng.integers(0, 9, 2000))
        n_bumps += bumped.sum()
        assert w.is_free(pos).all()
        assert ((pos >= 0.5) & (pos <= 29.5)).all()
    assert n_bumps > 0


def test_random_free_positions_are_uniform_and_seeded(world, oworld):
    a = world.random_free_positions(np.random.default_rng(7), 50_000)
    b = world.random_free_positions(np.random.default_rng(7), 50_000)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.mean(axis=0) - 15.0).max() < 0.2 and a.min() >= 0.5 and a.max() <= 29.5
    o = oworld.random_free_positions(np.random.default_rng(7), 50_000)
    assert oworld.is_free(o).all()
    # the L-shaped bars cover 12 of 29^2 = 841 free units: ~1.4 % fewer samples in their bounding box
    in_l = ((o[:, 0] > 4.5) & (o[:, 0] < 10.5) & (o[:, 1] < 10.5)).mean()
    assert abs(in_l - (6 * 10 - 12) / (841 - 12)) < 0.01


# ---------------------------------------------------------------------------- env bits and goals
def test_env_bits_at_the_stimuli(world):
    pos = np.array([[28, 28], [21, 7], [3, 29], [23.5, 27], [15, 15], [21, 10], [21, 10.0001]], float)
    np.testing.assert_array_equal(
        world.env_bits(pos),
        [[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]],
    )


def test_goal_match_rules(world):
    bits = np.array([[1, 0, 0, 1], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]], float)
    P = np.stack([PAT[f"task{i}"] for i in range(1, 6)])
    contains = world.goal_reached(bits, P, "contains")
    exact = world.goal_reached(bits, P, "exact")
    np.testing.assert_array_equal(contains, [[1, 0, 0, 1, 1], [1, 0, 0, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 0]])
    np.testing.assert_array_equal(exact, [[0, 0, 0, 0, 1], [1, 0, 0, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 0]])
    with pytest.raises(ValueError):
        world.goal_reached(bits, P, "equal")


def test_reward_precedence_goal_then_bump(world):
    bits = np.array([[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]], float)
    r, reached = world.task_rewards(bits, np.array([True, False, True]), PAT["task1"][None])
    np.testing.assert_array_equal(r[:, 0], [100, 100, -100])
    np.testing.assert_array_equal(reached[:, 0], [True, True, False])


# ---------------------------------------------------------------------------- batched == per-agent
def reference_step(world, p, a):
    """One agent, plain Python: move, then test the end point and 400 points along the move."""
    d = world.moves[a]
    q = (p[0] + d[0], p[1] + d[1])
    lo, hi = world.free_lo, world.free_hi
    if not (lo[0] <= q[0] <= hi[0] and lo[1] <= q[1] <= hi[1]):
        return p, True
    for t in np.linspace(0, 1, 401)[1:]:
        x, y = p[0] + t * d[0], p[1] + t * d[1]
        for blo, bhi in zip(world.box_lo, world.box_hi):
            if blo[0] < x < bhi[0] and blo[1] < y < bhi[1]:
                return p, True
    return q, False


def test_batched_step_bits_rewards_equal_a_per_agent_loop(oworld):
    rng = np.random.default_rng(11)
    B = 300
    # starts near the bars and the stimuli too, so bumps and goals both occur
    pos = np.vstack([oworld.random_free_positions(rng, B - 100), rng.uniform([8.5, 0.5], [11.5, 11.5], (100, 2))])
    pos = pos[oworld.is_free(pos)]
    acts = rng.integers(0, 9, len(pos))
    new, bumped = oworld.step(pos, acts)
    bits = oworld.env_bits(new)
    P = np.stack(list(PAT.values()))
    rew, reached = oworld.task_rewards(bits, bumped, P)
    assert bumped.any() and not bumped.all()
    for i in range(len(pos)):
        q, b = reference_step(oworld, tuple(pos[i]), acts[i])
        assert b == bumped[i]
        np.testing.assert_allclose(new[i], q, atol=1e-12)
        ref_bits = [float(np.hypot(q[0] - c[0], q[1] - c[1]) <= 3.0) for c in oworld.stimulus_centers]
        np.testing.assert_array_equal(bits[i], ref_bits)
        for t, p in enumerate(P):
            hit = all(ref_bits[s] == 1.0 for s in range(4) if p[s] == 1)
            assert reached[i, t] == hit
            assert rew[i, t] == (100 if hit else (-100 if b else -10))


# ---------------------------------------------------------------------------- evaluation
def toward_weights(target, spec=SPEC, noise=0.0, seed=0):
    """A hand-built linear Q that prefers the actions moving toward ``target``."""
    W = np.zeros((9, spec.n_features))
    centres = (np.arange(100) + 0.5) * 0.3
    for a, (dx, dy) in enumerate(np.sign(list(EXPECTED.values()))):
        W[a, 4:104] = dx * np.sign(target[0] - centres)
        W[a, 104:204] = dy * np.sign(target[1] - centres)
    return W + noise * np.random.default_rng(seed).normal(size=W.shape)


def reference_evaluate(world, W, spec, pattern, starts, horizon, mode):
    """Per-agent Python loop of the evaluation protocol (no ties: W has noise)."""
    out = []
    for r in range(W.shape[0]):
        rets = []
        for p in starts[r]:
            p, ret = np.array(p), 0.0
            for _ in range(horizon):
                phi = spec.encode(p, world.env_bits(p[None])[0])
                a = int(np.argmax(W[r] @ phi))
                q, b = world.step(p[None], np.array([a]))
                p = q[0]
                bits = world.env_bits(q)[0]
                hit = all(bits[s] == 1 for s in range(4) if pattern[s] == 1)
                if mode == "authors":
                    ret += 100 if hit else -10
                    continue
                ret += 100 if hit else (-100 if b[0] else -10)
                if hit:
                    break
            rets.append(ret)
        out.append(np.mean(rets))
    return np.array(out)


@pytest.mark.parametrize("mode", ["paper", "authors"])
def test_evaluate_greedy_equals_a_per_start_loop(oworld, mode):
    R, n, H = 3, 15, 40
    W = np.stack([toward_weights((28, 27), noise=0.3, seed=s) for s in range(R)])
    got = oworld.evaluate_greedy(W, SPEC, "task1", np.random.default_rng(5), n_starts=n, horizon=H, mode=mode)
    starts = oworld.random_free_positions(np.random.default_rng(5), R * n).reshape(R, n, 2)
    np.testing.assert_allclose(got, reference_evaluate(oworld, W, SPEC, PAT["task1"], starts, H, mode))


def test_toward_goal_policy_beats_random_weights(world):
    rng = np.random.default_rng(0)
    good = toward_weights((28, 27))[None]
    bad = rng.normal(size=(5, 9, SPEC.n_features))
    g = world.evaluate_greedy(good, SPEC, "task1", rng)
    b = world.evaluate_greedy(bad, SPEC, "task1", rng)
    # from anywhere the goal is at most ~24 diagonal steps away: return >= 100 - 10 * 24
    assert g[0] > -150 and b.max() < -500 and g[0] > b.max() + 300
    # the same weights are a poor policy for the far task 2
    assert world.evaluate_greedy(good, SPEC, "task2", rng)[0] < g[0] - 300
    # authors' mode keeps scoring +100 per step in the goal: higher than stopping
    assert world.evaluate_greedy(good, SPEC, "task1", rng, mode="authors")[0] > 1000


def test_evaluate_greedy_is_reproducible_and_per_task(world):
    W = np.stack([toward_weights((28, 27)), toward_weights((21, 7))])
    a = world.evaluate_greedy(W, SPEC, np.stack([PAT["task1"], PAT["task2"]]), np.random.default_rng(3))
    b = world.evaluate_greedy(W, SPEC, np.stack([PAT["task1"], PAT["task2"]]), np.random.default_rng(3))
    c = world.evaluate_greedy(W, SPEC, np.stack([PAT["task1"], PAT["task2"]]), np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == (2,) and (a > -150).all()  # each W is good at its own task
    swapped = world.evaluate_greedy(W, SPEC, np.stack([PAT["task2"], PAT["task1"]]), np.random.default_rng(3))
    assert (swapped < a - 300).all()


def test_tabular_and_onehot_agree_on_equivalent_weights(world):
    W = toward_weights((28, 27), noise=0.1)
    tab = FeatureSpec.paper_2d(kind="tabular")
    Wt = (W[:, 4:104, None] + W[:, None, 104:204]).reshape(9, -1)  # cell = i * 100 + j
    a = world.evaluate_greedy(W, SPEC, "task5", np.random.default_rng(2))
    b = world.evaluate_greedy(Wt, tab, "task5", np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)


def test_exact_match_needs_the_exact_pattern(world):
    # a policy that parks at (27, 27.5), well inside both s1 and s4: pattern {s1, s4}
    good = toward_weights((27.0, 27.5))[None]
    ev = lambda task, match: world.evaluate_greedy(good, SPEC, task, np.random.default_rng(1), match=match)[0]  # noqa: E731
    assert ev("task1", "contains") > -150  # s1 present: reached under the authors' rule
    assert ev("task1", "exact") < -500  # s4 present too: never the exact pattern {s1}
    assert ev("task5", "exact") > -150


def test_evaluate_greedy_checks_shapes(world):
    with pytest.raises(ValueError, match="W must be"):
        world.evaluate_greedy(np.zeros((2, 8, SPEC.n_features)), SPEC, "task1", np.random.default_rng(0))
    with pytest.raises(ValueError, match="one task pattern"):
        world.evaluate_greedy(np.zeros((2, 9, SPEC.n_features)), SPEC, np.zeros((3, 4)), np.random.default_rng(0))
    with pytest.raises(ValueError, match="mode"):
        world.evaluate_greedy(np.zeros((9, SPEC.n_features)), SPEC, "task1", np.random.default_rng(0), mode="x")
    # all-zero weights tie everywhere: ties are broken at random, not "always up"
    z = world.evaluate_greedy(np.zeros((2, 9, SPEC.n_features)), SPEC, "task1", np.random.default_rng(0))
    assert z.shape == (2,) and np.isfinite(z).all()
