"""The compiled single-agent Q(lambda) step against its numpy reference: the same numbers, bit for bit.

``ParallelQLambda.compiled`` (the default) runs one agent's step as one numba call
(``agents/qlearning/single_step.py``); ``compiled = False`` runs the numpy reference
(``ParallelQLambda._update_single``).  Both must give identical TD errors, weights, traces and
live trace columns (their order included), and fail on the same step the same way.
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.qlearning.dense import DivergenceError, ParallelQLambda, QLambdaConfig


def _stream(n, F, A, T, seed, k=9, p_term=0.01):
    """Sparse features with non-binary values, rewards, per-task terminals (as tests/test_trace_columns.py)."""
    rng = np.random.default_rng(seed)
    phi = np.zeros((n + 1, F))
    for i in range(n + 1):
        phi[i, rng.choice(F, k, replace=False)] = rng.choice([1.0, 1.0, 0.5, -0.25], k)
    return phi, rng.integers(0, A, n), np.where(rng.random((n, T)) < 0.05, 100.0, -10.0), rng.random((n, T)) < p_term


def _pair(cfg, T, A, F, seed=3):
    compiled = ParallelQLambda(1, T, A, F, cfg, np.random.default_rng(seed))
    numpy_ = ParallelQLambda(1, T, A, F, cfg, np.random.default_rng(seed))
    numpy_.compiled = False
    return compiled, numpy_


def _same_state(x, y):
    assert np.array_equal(x.W, y.W, equal_nan=True) and np.array_equal(x.E, y.E, equal_nan=True)
    assert np.array_equal(x._idx, y._idx) and np.array_equal(x._live, y._live)
    assert np.array_equal(x._state, y._state)


@pytest.mark.parametrize("T", [1, 3])
@pytest.mark.parametrize("cfg", [QLambdaConfig(cut_traces=True), QLambdaConfig(),
                                 QLambdaConfig(trace="accumulating", alpha=0.01, cut_traces=True),
                                 QLambdaConfig(step_cap=False, alpha=0.05), QLambdaConfig(alpha=0.02, init="zeros")])
def test_compiled_step_is_the_numpy_step(cfg, T):
    A, F, n = 5, 1500, 1000
    phi, a, r, term = _stream(n, F, A, T, seed=10 + T)
    x, y = _pair(cfg, T, A, F)
    for k in range(n):
        if k in (300, 650):
            x.reset_traces()
            y.reset_traces()
        d1 = x.update(phi[k][None], a[k:k + 1], r[k][None], phi[k + 1][None], term[k][None])
        d2 = y.update(phi[k][None], a[k:k + 1], r[k][None], phi[k + 1][None], term[k][None])
        assert np.array_equal(d1, d2), k
        if k % 97 == 0:
            _same_state(x, y)
    _same_state(x, y)


def test_long_lists_negative_zeros_and_a_nan_reward_take_the_same_branches():
    A, F, n = 5, 400, 600
    phi, a, r, term = _stream(n, F, A, 1, seed=21, p_term=0.0)
    r[450, 0] = np.nan
    x, y = _pair(QLambdaConfig(alpha=0.02), 1, A, F)
    W = x.W.copy()
    W[0, 0, 0, :40] = -0.0
    x.set_weights(W)
    y.set_weights(W)
    raised = []
    for L in (x, y):
        for k in range(n):
            try:
                L.update(phi[k][None], a[k:k + 1], r[k][None], phi[k + 1][None], term[k][None])
            except DivergenceError as e:
                raised.append((k, str(e)))
                break
    assert len(raised) == 2 and raised[0] == raised[1] and raised[0][0] == 451  # the step after the NaN
    _same_state(x, y)


def test_divergence_raises_before_anything_is_written():
    A, F = 5, 300
    phi, a, r, term = _stream(2, F, A, 1, seed=4)
    x, y = _pair(QLambdaConfig(max_abs_value=1e-3), 1, A, F)  # uniform [0, 1) weights: |Q| > 1e-3
    for L in (x, y):
        W0, E0 = L.W.copy(), L.E.copy()
        with pytest.raises(DivergenceError):
            L.update(phi[0][None], a[:1], r[0][None], phi[1][None], term[0][None])
        assert np.array_equal(L.W, W0) and np.array_equal(L.E, E0)


def test_compiled_q_values_are_the_numpy_sums():
    A, F, T = 5, 1500, 3
    phi, *_ = _stream(50, F, A, T, seed=31)
    x, y = _pair(QLambdaConfig(), T, A, F)
    W = x.W.copy()
    W[0, 1, 2, :200] = -0.0
    W[0, 2, 4, 7] = np.nan
    x.set_weights(W)
    y.set_weights(W)
    for p in phi:
        qx, qy = x.q(p[None]), y.q(p[None])
        assert qx.shape == qy.shape == (1, T, A) and np.array_equal(qx, qy, equal_nan=True)
        assert np.array_equal(np.signbit(qx), np.signbit(qy))
        for t in range(T):
            assert np.array_equal(x.q_task(p[None], t), y.q_task(p[None], t), equal_nan=True)
