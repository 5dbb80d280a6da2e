"""Exploration strategies with one interface (Algorithm 2 and the paper's Discussion).

Every strategy acts on a *batch* of ``B`` independent agents at once (``B = 1`` for a
single agent) so that sweeps over seeds can run as one numpy computation.

Interface
---------
``start_episode(W, rng, mask)``
    called when the agents in ``mask`` (bool (B,), ``None`` = all) begin an episode;
    ``W`` is the target-task weights, shape (B, A, F).
``select(q, W, phi, rng) -> Decision``
    ``q`` (B, A) is the target task's Q at the current features ``phi`` (B, F).
``end_episode(returns, mask)``
    the (discounted) return of each finished episode; used by policy reuse.
``observe(phi, actions, rewards, phi_next, done)``
    every transition of the target task (a no-op here; see :mod:`agents.exploration.advice_selection`).

Each :class:`Decision` says what the strategy did, per agent: the action, its source
(``GREEDY``, ``RANDOM``, ``ADVICE`` or ``REUSE``), the SOM winner consulted (−1 if none)
and its cosine (NaN if none), so experiments can plot advice statistics.

Strategies here
---------------
:class:`EpsilonGreedy`
    baseline: random with probability ε, else greedy.  ε = 0 is the greedy control.
:class:`SOMAdvice`
    Algorithm 2: with probability ε act greedily w.r.t. the SOM node most cosine-similar
    to the current target weights, otherwise greedily w.r.t. the target.  The winner is
    recomputed every step (``winner="step"``, Algorithm 2 as printed) or once at the start
    of each episode (``winner="episode"``, the authors' ``Q_learn_clustering.m``).
:class:`ZeroTieSOMAdvice`
    SOM advice whose winner, for an all-zero target vector (cosine 0 to every node), is a
    node drawn at random instead of always node 0 (the zero-initialised control).
:class:`EpsilonBetaGreedy`
    Discussion: random with probability ε, SOM advice with β, greedy otherwise.
:class:`SimilarityGatedAdvice`
    Discussion: take the SOM's advice only when the winner's cosine ≥ ``threshold``;
    otherwise act randomly (``fallback="random"``, so exploration never stops) or
    greedily (``fallback="greedy"``).

Greedy ties are broken uniformly at random with the strategy's generator (zero-initialised
weights tie everywhere; picking the first index would always move the same way).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from agents.similarity import cosine_to_rows, row_norms

__all__ = [
    "GREEDY", "RANDOM", "ADVICE", "REUSE", "SOURCE_NAMES",
    "Decision", "KnowledgeSource", "ExplorationStrategy", "greedy_actions",
    "EpsilonGreedy", "SOMAdvice", "ZeroTieSOMAdvice", "EpsilonBetaGreedy", "SimilarityGatedAdvice",
]

GREEDY, RANDOM, ADVICE, REUSE = 0, 1, 2, 3
SOURCE_NAMES = ("greedy", "random", "advice", "reuse")


class Decision(NamedTuple):
    action: np.ndarray  # (B,) int64
    source: np.ndarray  # (B,) int8, one of GREEDY/RANDOM/ADVICE/REUSE
    winner: np.ndarray  # (B,) int64, -1 where no SOM node was consulted
    cosine: np.ndarray  # (B,) float64, NaN where no SOM node was consulted


class KnowledgeSource(Protocol):
    """What advice needs from a knowledge base: node weights (N, A*F) and their norms (N,)."""

    @property
    def nodes(self) -> np.ndarray: ...

    @property
    def node_norms(self) -> np.ndarray: ...


def greedy_actions(q: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Row-wise argmax of ``q`` (B, A) with uniform random tie-breaking."""
    a = q.argmax(axis=1)
    m = q[np.arange(q.shape[0]), a]
    ties = q == m[:, None]
    if (ties.sum(axis=1) > 1).any():
        a = (rng.random(q.shape) * ties).argmax(axis=1)
    return a


class ExplorationStrategy:
    """Base class: greedy everywhere.  Subclasses override :meth:`select`."""

    name = "greedy"

    def start_episode(self, W: np.ndarray, rng: np.random.Generator, mask: np.ndarray | None = None) -> None:
        pass

    def end_episode(self, returns: np.ndarray, mask: np.ndarray | None = None) -> None:
        pass

    def observe(self, phi: np.ndarray, actions: np.ndarray, rewards: np.ndarray, phi_next: np.ndarray,
                done: np.ndarray) -> None:
        """Called by :func:`agents.episodes.learn` after every environment step.

        ``phi`` (B, F) and ``phi_next`` (B, F) are the features before and after the step,
        ``actions`` (B,) the actions taken, ``rewards`` (B,) the *target task's* rewards and
        ``done`` (B,) whether the step reached the target's goal.  Strategies that learn from
        experience override it; the base class ignores it.
        """

    def select(self, q: np.ndarray, W: np.ndarray, phi: np.ndarray, rng: np.random.Generator) -> Decision:
        B = q.shape[0]
        return Decision(greedy_actions(q, rng), np.full(B, GREEDY, np.int8), np.full(B, -1), np.full(B, np.nan))

    def describe(self) -> dict:
        """Parameters for result files."""
        return {"name": self.name}


def _check_prob(name: str, p: float) -> float:
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {p}")
    return float(p)


class EpsilonGreedy(ExplorationStrategy):
    """Random action with probability ``epsilon``, greedy otherwise."""

    name = "epsilon_greedy"

    def __init__(self, epsilon: float):
        self.epsilon = _check_prob("epsilon", epsilon)

    def select(self, q, W, phi, rng):
        B, A = q.shape
        a = greedy_actions(q, rng)
        explore = rng.random(B) < self.epsilon
        a = np.where(explore, rng.integers(0, A, size=B), a)
        src = np.where(explore, RANDOM, GREEDY).astype(np.int8)
        return Decision(a, src, np.full(B, -1), np.full(B, np.nan))

    def describe(self):
        return {"name": self.name, "epsilon": self.epsilon}


class _Advised(ExplorationStrategy):
    """Shared machinery: find the SOM winner for each agent and the advised action."""

    def __init__(self, kb: KnowledgeSource | list[KnowledgeSource], winner: str = "step"):
        if winner not in ("step", "episode"):
            raise ValueError(f"winner must be 'step' or 'episode', got {winner!r}")
        self.kb = kb  # one knowledge base shared by the batch, or a list with one per agent
        self.winner_mode = winner
        self._win: np.ndarray | None = None
        self._cos: np.ndarray | None = None

    def _winners(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """s* = argmax_i c(w_i, w_T) for each agent's flattened target weights (Algorithm 2, line 3)."""
        X = W.reshape(W.shape[0], -1)
        if isinstance(self.kb, (list, tuple)):
            if len(self.kb) != X.shape[0]:
                raise ValueError(f"{len(self.kb)} knowledge bases for {X.shape[0]} agents")
            c = [cosine_to_rows(kb.nodes, x, kb.node_norms) for kb, x in zip(self.kb, X)]
            win = np.array([ci.argmax() for ci in c])
            return win, np.array([ci[w] for ci, w in zip(c, win)])
        c = cosine_to_rows(self.kb.nodes, X, self.kb.node_norms)  # (B, N)
        win = c.argmax(axis=1)
        return win, c[np.arange(c.shape[0]), win]

    def _node_weights(self, win: np.ndarray) -> np.ndarray:
        """The winning node's weights for each agent, (B, A*F)."""
        if isinstance(self.kb, (list, tuple)):
            return np.stack([kb.nodes[w] for kb, w in zip(self.kb, win)])
        return self.kb.nodes[win]

    #: whether the winner search draws random numbers (then it always runs over every agent, in order)
    _winners_draw = False

    def start_episode(self, W, rng, mask=None):
        if self.winner_mode != "episode":
            return
        if (mask is not None and self._win is not None and self._win.shape == (W.shape[0],)
                and isinstance(self.kb, (list, tuple)) and not self._winners_draw):
            # one knowledge base per agent: an agent's winner depends on its own weights and
            # knowledge base only, so only the agents whose episode starts are searched
            X = W.reshape(W.shape[0], -1)
            self._win, self._cos = self._win.copy(), self._cos.copy()
            for b in np.flatnonzero(mask):
                c = cosine_to_rows(self.kb[b].nodes, X[b], self.kb[b].node_norms)
                self._win[b] = c.argmax()
                self._cos[b] = c[self._win[b]]
            return
        win, cos = self._winners(W)
        if self._win is None or mask is None or self._win.shape != win.shape:
            self._win, self._cos = win, cos
        else:
            self._win = np.where(mask, win, self._win)
            self._cos = np.where(mask, cos, self._cos)

    def _advice(self, W: np.ndarray, phi: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.winner_mode == "step" or self._win is None:
            win, cos = self._winners(W)
        else:
            win, cos = self._win, self._cos
        B, A, F = W.shape
        node_w = self._node_weights(win).reshape(B, A, F)
        q_adv = np.einsum("baf,bf->ba", node_w, phi)
        return greedy_actions(q_adv, rng), win, cos

    def describe(self):
        return {"name": self.name, "winner": self.winner_mode}


class SOMAdvice(_Advised):
    """Algorithm 2: with probability ε follow the most similar SOM node's greedy action."""

    name = "som_advice"

    def __init__(self, kb: KnowledgeSource, epsilon: float, winner: str = "step"):
        super().__init__(kb, winner)
        self.epsilon = _check_prob("epsilon", epsilon)

    def select(self, q, W, phi, rng):
        B = q.shape[0]
        a = greedy_actions(q, rng)
        advise = rng.random(B) < self.epsilon
        win = np.full(B, -1)
        cos = np.full(B, np.nan)
        if advise.any():
            a_adv, w_all, c_all = self._advice(W, phi, rng)
            a = np.where(advise, a_adv, a)
            win = np.where(advise, w_all, -1)
            cos = np.where(advise, c_all, np.nan)
        return Decision(a, np.where(advise, ADVICE, GREEDY).astype(np.int8), win, cos)

    def describe(self):
        return {**super().describe(), "epsilon": self.epsilon}


class ZeroTieSOMAdvice(SOMAdvice):
    """SOM advice (Algorithm 2) whose winner search breaks the zero-vector tie at random.

    Eq. 1 is undefined for a zero vector; :mod:`agents.similarity` gives it cosine 0 to
    every node, and ``argmax`` would then always pick node 0.  Here an agent whose
    target weights are all zero gets a node drawn uniformly from its knowledge base with
    the strategy's generator (like greedy ties, :func:`greedy_actions`);
    its cosine is reported as 0.  Agents with non-zero weights are untouched, and no
    random number is drawn unless some agent's weights are zero.
    """

    name = "som_advice_zero"
    _winners_draw = True

    def start_episode(self, W, rng, mask=None):
        self._rng = rng
        super().start_episode(W, rng, mask)

    def select(self, q, W, phi, rng):
        self._rng = rng
        return super().select(q, W, phi, rng)

    def _winners(self, W):
        win, cos = super()._winners(W)
        zero = row_norms(W.reshape(W.shape[0], -1)) == 0.0
        if zero.any():
            kbs = self.kb if isinstance(self.kb, (list, tuple)) else [self.kb] * len(win)
            win = win.copy()
            for b in np.flatnonzero(zero):
                win[b] = self._rng.integers(0, len(kbs[b].nodes))
        return win, cos


class EpsilonBetaGreedy(_Advised):
    """Random with probability ε, SOM advice with β, greedy with 1 − ε − β (Discussion)."""

    name = "epsilon_beta_greedy"

    def __init__(self, kb: KnowledgeSource, epsilon: float, beta: float, winner: str = "step"):
        super().__init__(kb, winner)
        self.epsilon = _check_prob("epsilon", epsilon)
        self.beta = _check_prob("beta", beta)
        if self.epsilon + self.beta > 1.0:
            raise ValueError(f"epsilon + beta must be <= 1, got {self.epsilon + self.beta}")

    def select(self, q, W, phi, rng):
        B, A = q.shape
        a = greedy_actions(q, rng)
        u = rng.random(B)
        rand = u < self.epsilon
        advise = (u >= self.epsilon) & (u < self.epsilon + self.beta)
        a = np.where(rand, rng.integers(0, A, size=B), a)
        win = np.full(B, -1)
        cos = np.full(B, np.nan)
        if advise.any():
            a_adv, w_all, c_all = self._advice(W, phi, rng)
            a = np.where(advise, a_adv, a)
            win = np.where(advise, w_all, -1)
            cos = np.where(advise, c_all, np.nan)
        src = np.where(rand, RANDOM, np.where(advise, ADVICE, GREEDY)).astype(np.int8)
        return Decision(a, src, win, cos)

    def describe(self):
        return {**super().describe(), "epsilon": self.epsilon, "beta": self.beta}


class SimilarityGatedAdvice(_Advised):
    """With probability ε explore: SOM advice if the winner's cosine ≥ ``threshold``, else ``fallback``."""

    name = "similarity_gated_advice"

    def __init__(self, kb: KnowledgeSource, epsilon: float, threshold: float, fallback: str = "random", winner: str = "step"):
        super().__init__(kb, winner)
        if fallback not in ("random", "greedy"):
            raise ValueError(f"fallback must be 'random' or 'greedy', got {fallback!r}")
        if not -1.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must lie in [-1, 1], got {threshold}")
        self.epsilon = _check_prob("epsilon", epsilon)
        self.threshold = float(threshold)
        self.fallback = fallback

    def select(self, q, W, phi, rng):
        B, A = q.shape
        a = greedy_actions(q, rng)
        explore = rng.random(B) < self.epsilon
        src = np.full(B, GREEDY, np.int8)
        win = np.full(B, -1)
        cos = np.full(B, np.nan)
        if explore.any():
            a_adv, w_all, c_all = self._advice(W, phi, rng)
            trusted = explore & (c_all >= self.threshold)
            a = np.where(trusted, a_adv, a)
            src[trusted] = ADVICE
            win = np.where(explore, w_all, -1)
            cos = np.where(explore, c_all, np.nan)
            if self.fallback == "random":
                fall = explore & ~trusted
                a = np.where(fall, rng.integers(0, A, size=B), a)
                src[fall] = RANDOM
        return Decision(a, src, win, cos)

    def describe(self):
        return {**super().describe(), "epsilon": self.epsilon, "threshold": self.threshold, "fallback": self.fallback}
