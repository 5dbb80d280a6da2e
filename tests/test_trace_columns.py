"""The single-agent Q(lambda) path's live trace columns: the dense update's numbers, bit for bit.

``ParallelQLambda._update_single`` updates only the columns of the traces that may be non-zero
while they are few (the robot's 7,755 tile features, a handful active per step).  Each test
runs one stream through it and through the general batched update (``active`` given), which
is the dense textbook update, and requires identical TD errors, weights and traces.
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.qlearning import dense
from agents.qlearning.dense import DivergenceError, ParallelQLambda, QLambdaConfig


def _stream(n, F, A, T, seed, k=9, p_term=0.01):
    rng = np.random.default_rng(seed)
    phi = np.zeros((n + 1, F))
    for i in range(n + 1):
        phi[i, rng.choice(F, k, replace=False)] = rng.choice([1.0, 1.0, 0.5, -0.25], k)
    a = rng.integers(0, A, n)
    r = np.where(rng.random((n, T)) < 0.05, 100.0, -10.0)
    term = rng.random((n, T)) < p_term
    return phi, a, r, term


def _pair(cfg, T, A, F, seed=3):
    return (ParallelQLambda(1, T, A, F, cfg, np.random.default_rng(seed)),
            ParallelQLambda(1, T, A, F, cfg, np.random.default_rng(seed)))


def _run(fast, general, phi, a, r, term, resets=()):
    every, sparse_steps = np.ones(1, bool), 0
    A, F = fast.A, fast.F
    for k in range(len(a)):
        if k in resets:
            fast.reset_traces()
            general.reset_traces()
        sparse_steps += len(fast._idx) * dense.SPARSE_SHARE <= A * F
        d1 = fast.update(phi[k][None], a[k:k + 1], r[k][None], phi[k + 1][None], term[k][None])
        d2 = general.update(phi[k][None], a[k:k + 1], r[k][None], phi[k + 1][None], term[k][None], active=every)
        assert np.array_equal(d1, d2, equal_nan=True), k
    assert np.array_equal(fast.W, general.W, equal_nan=True)
    assert np.array_equal(fast.E, general.E, equal_nan=True)
    return sparse_steps


@pytest.mark.parametrize("T", [1, 3])
@pytest.mark.parametrize("cfg", [QLambdaConfig(cut_traces=True), QLambdaConfig(),
                                 QLambdaConfig(trace="accumulating", alpha=0.01, cut_traces=True),
                                 QLambdaConfig(step_cap=False, alpha=0.05)])
def test_live_columns_give_the_dense_updates_numbers(cfg, T):
    A, F, n = 5, 1500, 1200
    phi, a, r, term = _stream(n, F, A, T, seed=T)
    fast, general = _pair(cfg, T, A, F)
    sparse_steps = _run(fast, general, phi, a, r, term, resets=(400, 401, 900))
    assert sparse_steps > 100  # the column path did run (else this test compares the dense update with itself)
    # every column with a non-zero trace is live
    assert set(np.flatnonzero((fast._E2 != 0).any(axis=0))) <= set(fast._idx.tolist())


def test_long_traces_without_cuts_cross_over_to_the_dense_update_and_back():
    A, F, n = 5, 400, 1500  # 9 new columns per step fill 1/8 of the 2000 columns within ~30 steps
    phi, a, r, term = _stream(n, F, A, 1, seed=7, p_term=0.0)
    fast, general = _pair(QLambdaConfig(alpha=0.02), 1, A, F)
    sparse_steps = _run(fast, general, phi, a, r, term, resets=(700,))
    assert 0 < sparse_steps < n


def test_a_negative_zero_weight_keeps_the_dense_update():
    A, F, n = 5, 1500, 200
    phi, a, r, term = _stream(n, F, A, 1, seed=11)
    fast, general = _pair(QLambdaConfig(cut_traces=True), 1, A, F)
    W = fast.W.copy()
    W[0, 0, 0, :50] = -0.0  # the dense update turns these into +0.0 (−0.0 + 0.0)
    fast.set_weights(W)
    general.set_weights(W)
    _run(fast, general, phi, a, r, term)
    w = fast.W[0, 0, 0, :50]
    assert not (np.signbit(w) & (w == 0)).any()  # no −0.0 is left, as in the dense update


def test_a_nan_reward_spoils_every_weight_as_the_dense_update_does():
    A, F = 5, 1500
    phi, a, r, term = _stream(3, F, A, 1, seed=5)
    r[1, 0] = np.nan
    fast, general = _pair(QLambdaConfig(), 1, A, F)
    _run(fast, general, phi[:3], a[:2], r[:2], term[:2])
    assert np.isnan(fast.W).all()
    for L in (fast, general):
        with pytest.raises(DivergenceError):
            L.update(phi[2][None], a[2:3], r[2][None], phi[3][None], term[2][None])


def test_the_batched_path_between_single_agent_steps_is_followed():
    """A step through the batched path writes traces the column list does not know: they are read off again."""
    A, F, n = 5, 1500, 300
    phi, a, r, term = _stream(n, F, A, 1, seed=13)
    fast, general = _pair(QLambdaConfig(cut_traces=True), 1, A, F)
    every = np.ones(1, bool)
    for k in range(n):
        use_general = k % 7 == 3
        d1 = fast.update(phi[k][None], a[k:k + 1], r[k][None], phi[k + 1][None], term[k][None],
                         active=every if use_general else None)
        d2 = general.update(phi[k][None], a[k:k + 1], r[k][None], phi[k + 1][None], term[k][None], active=every)
        assert np.array_equal(d1, d2)
    assert np.array_equal(fast.W, general.W) and np.array_equal(fast.E, general.E)
