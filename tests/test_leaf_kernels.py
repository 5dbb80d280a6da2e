"""The compiled leaves (``agents.qlearning.kernels.leaf``: no reference counting) compute what the same
functions compiled with numba's defaults compute, on seeded inputs.

The whole loops are checked against the numpy reference in ``tests/test_paper2d_kernel.py``;
here each leaf is checked against its own source compiled the ordinary way.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from agents.qlearning import kernels as qk
from evobot_sim.paper2d import world_kernel as wk
from evobot_sim.paper2d.config import Paper2DConfig
from evobot_sim.paper2d.nav import GoalNav
from evobot_sim.paper2d.world import KinematicWorld2D


def _counted(fn):
    """``fn``'s source compiled with numba's default options (reference counting on)."""
    return njit(fn.py_func)


@pytest.fixture(scope="module")
def arrays():
    world = KinematicWorld2D("paper2d")
    spec = Paper2DConfig().spec(world)
    P = np.array([world.layout.task_pattern(n) for n in world.layout.task_names])
    env = GoalNav(world, spec, P, 5, per_agent=True)
    env.reset(np.random.default_rng(1), np.ones(5, bool))
    return env, wk.WorldArrays(env)


def test_world_step_and_features(arrays):
    env, wa = arrays
    steps = [(wk.world_step, wk.active_features), (_counted(wk.world_step), _counted(wk.active_features))]
    states = [(env.pos.copy(), env.bits.copy()) for _ in steps]
    g = np.random.default_rng(2)
    for _ in range(400):
        a = g.integers(0, 9, size=5)
        outs = []
        for (step, feats), (pos, bits) in zip(steps, states):
            act = np.zeros((5, wa.max_active), np.int64)
            res = [step(pos, bits, b, a[b], wa.moves, wa.free_lo, wa.free_hi, wa.centers, wa.radii, wa.req, wa.n_req,
                        wa.rewards) for b in range(5)]
            n = [feats(pos, bits, b, wa.low, wa.scale, wa.top, wa.offset, wa.onehot, wa.n_env, act[b]) for b in range(5)]
            outs.append((res, n, act.copy(), pos.copy(), bits.copy()))
        assert outs[0][:2] == outs[1][:2]
        for x, y in zip(outs[0][2:], outs[1][2:]):
            np.testing.assert_array_equal(x, y)


def test_q_greedy_and_qlambda_step():
    B, A, F = 3, 9, 40
    g = np.random.default_rng(3)
    W0 = g.random((B, A, F))
    W0[1, :, :10] = 0.5  # ties
    runs = []
    for q_active, greedy, step in ((qk.q_active, qk.greedy_batch, qk.qlambda_step),
                                   (_counted(qk.q_active), _counted(qk.greedy_batch), _counted(qk.qlambda_step))):
        W = W0.copy()
        tr = qk.SparseTraces(B, A * F)
        rng = np.random.default_rng(4)
        feats = np.random.default_rng(5)
        log = []
        for t in range(300):
            act = np.sort(feats.choice(F, size=(B, 3), replace=True), axis=1)
            act_n = np.sort(feats.choice(F, size=(B, 3), replace=True), axis=1)
            q, qn = np.zeros((B, A)), np.zeros((B, A))
            for b in range(B):
                q_active(W, b, act[b], 3, q[b])
                q_active(W, b, act_n[b], 3, qn[b])
            a = np.zeros(B, np.int64)
            greedy(q, rng, a)
            a[0] = t % A  # some non-greedy actions: Watkins' cut
            for b in range(B):
                log.append(step(W, b, a[b], act[b], 3, q[b], qn[b], -10.0, t % 50 == 49, 0.3, 0.9, 0.81, True, True,
                                False, qk.TRACE_FLOOR, tr.slot, tr.idx, tr.val, tr.n))
            if t % 50 == 49:
                tr.clear()
        runs.append((W, log, rng.random()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1] and runs[0][2] == runs[1][2]
