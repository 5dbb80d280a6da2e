"""SOM advice's per-episode winner (Algorithm 2, line 3) searched only for the agents whose episode starts.

With one knowledge base per agent an agent's winner depends on its own weights and knowledge base
only; the search over the starting agents must give what the search over every agent gives.
"""

from __future__ import annotations

import numpy as np

from agents.exploration.strategies import SOMAdvice, ZeroTieSOMAdvice
from evobot_sim.paper2d.study import _RandomMap


def test_masked_winner_search_is_the_full_one():
    B, D = 6, 50
    g = np.random.default_rng(0)
    kbs = [_RandomMap(int(g.integers(2, 9)), D, np.random.default_rng([1, b])) for b in range(B)]
    s = SOMAdvice(kbs, 0.3, winner="episode")
    W = g.standard_normal((B, D))
    s.start_episode(W, g, None)
    for _ in range(30):
        W = W + g.standard_normal((B, D)) * 0.3
        mask = g.random(B) < 0.4
        win, cos = s._winners(W)
        want_win, want_cos = np.where(mask, win, s._win), np.where(mask, cos, s._cos)
        s.start_episode(W, g, mask)
        np.testing.assert_array_equal(s._win, want_win)
        np.testing.assert_array_equal(s._cos, want_cos)


def test_zero_tie_winner_still_draws_for_every_agent():
    B, D = 4, 20
    kbs = [_RandomMap(5, D, np.random.default_rng([2, b])) for b in range(B)]
    s = ZeroTieSOMAdvice(kbs, 0.3, winner="episode")
    W = np.zeros((B, D))
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    s.start_episode(W, r1, None)
    s.start_episode(W, r1, np.array([True, False, False, False]))
    for _ in range(2):  # the reference: every zero agent drawn for, at each start
        [r2.integers(0, 5) for _ in range(B)]
    assert r1.random() == r2.random()
