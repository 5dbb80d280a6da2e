"""The four-room world's reward features φ and task weights w (Barreto et al. 2017, Eq. 2), and state features.

Reward features (the paper's φ, as the reference implementation's ``Shapes.features``)
    φ(s, a, s′) ∈ {0, 1}^{K+1}: φ_k = 1 when the transition collects an object of class k,
    φ_K = 1 when it enters the goal.  A task is w = (w_1, ..., w_K, 1); its reward is
    r(s, a, s′) = φ(s, a, s′) · w *exactly* (Eq. 2), since a transition collects at most one
    object and an object never stands on the goal.
Tasks (:func:`draw_tasks`)
    the paper's (and the reference's) draw: w_k uniform in [−1, 1] for each class, +1 at the goal.
State features for the linear learners (:class:`StateFeatures`)
    the exact tabular state (cell × subset of the 12 objects collected: 152 × 4096 states)
    does not fit the dense Θ (B, J, A, F, d) of :class:`agents.sf.SFQLAgent` for J = 20
    policies.  The features here are linear in the cell and in which objects remain:
    one-hot(cell) ⊕ one-hot(cell) ⊗ remaining(i) for each object i, F = n_cells (1 + n_obj),
    scaled to unit norm (each of the 1 + n_remaining active entries is 1/√(1 + n_remaining)),
    so a step of size α moves Q(s, a) by α δ, as the reference's tabular α.  (Documented
    deviation: the reference is tabular over (cell, collected); docs/deviations.md.)
Tabular state features (:class:`TabularStateFeatures`, the reference's table)
    one-hot over the (cell, collected) states, numbered in order of first visit up to a capacity
    ``max_states`` (the dense Θ holds only those): exact, no generalisation across states.
"""

from __future__ import annotations

import numpy as np

from evobot_sim.errors import InputError
from evobot_sim.fourroom.world import FourRoomWorld

__all__ = ["StateFeatures", "TabularStateFeatures", "draw_tasks", "rewards"]


def draw_tasks(rng: np.random.Generator, n_tasks: int, n_classes: int, low: float = -1.0,
               high: float = 1.0) -> np.ndarray:
    """Task weights w (n_tasks, K + 1): w_k ~ U[low, high] per class, 1 for the goal."""
    w = np.ones((n_tasks, n_classes + 1))
    w[:, :n_classes] = rng.uniform(low, high, size=(n_tasks, n_classes))
    return w


def rewards(phi: np.ndarray, w: np.ndarray) -> np.ndarray:
    """r = φ · w (Eq. 2) for a batch of transitions ``phi`` (B, d) under one task ``w`` (d,) or one per agent (B, d)."""
    w = np.asarray(w, float)
    return phi @ w if w.ndim == 1 else np.einsum("bd,bd->b", phi, w)


class StateFeatures:
    """φ_state(cell, collected) (B, F): one-hot(cell) ⊕ one-hot(cell) ⊗ remaining objects, unit norm."""

    def __init__(self, world: FourRoomWorld):
        self.world = world
        self.n_features = world.n_cells * (1 + world.n_objects)

    def names(self) -> list[str]:
        rc = [f"r{r}c{c}" for r, c in self.world.cell_rc]
        return rc + [f"{x}&obj{i}" for x in rc for i in range(self.world.n_objects)]

    def __call__(self, cell: np.ndarray, collected: np.ndarray) -> np.ndarray:
        w = self.world
        cell = np.asarray(cell, np.int64)
        rem = w.remaining(collected)  # (B, n_obj)
        scale = 1.0 / np.sqrt(1.0 + rem.sum(axis=1))
        out = np.zeros((len(cell), self.n_features))
        b = np.arange(len(cell))
        out[b, cell] = scale
        cols = w.n_cells + cell[:, None] * w.n_objects + np.arange(w.n_objects)
        out[b[:, None], cols] = np.where(rem, scale[:, None], 0.0)
        return out


class TabularStateFeatures:
    """φ_state = one-hot of the (cell, collected) state, states numbered on first visit (capacity ``max_states``).

    One numbering serves the whole batch and every task of a run, so a state has the same
    feature in every task (the sources' ψ and the stored Q weights refer to the same states).
    ``max_states`` must lie in 1 .. n_cells·2^n_objects (:attr:`n_states`); a run that visits
    more states than it allows is a bad request, not a bug: both raise
    :class:`evobot_sim.errors.InputError` with a one-line message naming the layout and the number.
    """

    def __init__(self, world: FourRoomWorld, max_states: int):
        self.world, self.n_states = world, world.n_cells << world.n_objects
        if isinstance(max_states, bool) or int(max_states) != max_states or not 1 <= max_states <= self.n_states:
            raise InputError(f"{world.layout.source}: max_states must be an integer in 1..{self.n_states} (the "
                             f"(cell, collected) states of this layout), got {max_states!r}")
        self.n_features = int(max_states)
        self.index: dict[int, int] = {}

    def __call__(self, cell: np.ndarray, collected: np.ndarray) -> np.ndarray:
        keys = np.asarray(collected, np.int64) * self.world.n_cells + np.asarray(cell, np.int64)
        idx = np.empty(len(keys), np.int64)
        for b, k in enumerate(keys.tolist()):
            i = self.index.get(k)
            if i is None:
                i = len(self.index)
                if i >= self.n_features:
                    raise InputError(f"{self.world.layout.source}: the tabular features visited more than max_states="
                                     f"{self.n_features} (cell, collected) states; raise max_states (at most "
                                     f"{self.n_states})")
                self.index[k] = i
            idx[b] = i
        out = np.zeros((len(keys), self.n_features))
        out[np.arange(len(keys)), idx] = 1.0
        return out
