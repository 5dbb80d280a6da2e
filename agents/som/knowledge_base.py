"""The GSOM as a knowledge base of value functions (Section 3.1, "online" update).

A task's knowledge is its linear Q weight matrix W (n_actions × n_features); the map
stores flattened row-major vectors of length D = n_actions·n_features (``W.ravel()``),
which is what :mod:`agents.exploration.strategies` reads through :attr:`KnowledgeBase.nodes` and
:attr:`KnowledgeBase.node_norms`.

Online update (Section 3.1): :meth:`KnowledgeBase.add_task` trains Algorithm 1 on
{current node weights} ∪ {w_T}; the raw task weights are not trained on again (they are kept
only in the retention archive, :mod:`agents.som.retention`, which the paper's rule never reads).  The very first
add (empty knowledge base) trains a fresh map of ``config.initial_nodes`` nodes drawn
uniform in [0, 1) (as the authors' ``GSOM_add_new.m``) on {w_T} alone.  (That code
restarts from a random map whenever the map still has ≤ N nodes; here a non-empty
knowledge base always continues from its nodes.)
:meth:`KnowledgeBase.build` does the same with a whole set of task vectors at once.
Non-finite (divergent) task weights are refused with :class:`KnowledgeBaseError`.

Reproducibility: the k-th training call (k = :attr:`n_updates`, 0-based) draws all its
randomness (initial nodes, input draws, ties) from ``np.random.default_rng([seed, k])``.
``seed`` and ``n_updates`` are saved, so a loaded knowledge base continues exactly as
the one that was saved would have.

File format: :mod:`agents.som.kb_file` (written atomically, validated on load).
"""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path
from typing import NamedTuple

import numpy as np

from agents.io.npz import file_problem, one_line
from agents.similarity import cosine_to_rows, row_norms
from agents.som.gsom import GSOM, GSOMConfig, TrainLog
from agents.som.kb_file import (FORMAT_VERSION, KnowledgeBaseError, kb_file_bytes, norms_finite, read_kb_file,
                               write_kb_file)
from agents.som.retentive import GrowthRule, repair, vigilance_add
from agents.som.retention import RetentionRecord

__all__ = ["FORMAT_VERSION", "KnowledgeBase", "KnowledgeBaseError", "QuantisationReport", "file_problem",
           "task_vectors"]

class QuantisationReport(NamedTuple):
    """Best cosine (Eq. 1) of each input, its winning node, and the mean of 1 - cos."""

    best_cosine: np.ndarray
    winners: np.ndarray
    mean_error: float

    def to_dict(self) -> dict:
        return {"best_cosine": self.best_cosine.tolist(), "winners": self.winners.tolist(),
                "mean_quantisation_error": self.mean_error}


def task_vectors(w, n_actions: int, n_features: int, what: str = "task weights") -> tuple[np.ndarray, bool]:
    """Task weights ``w`` as (M, D) float64 rows and whether ``w`` was a single task.

    Accepts (A, F), (D,), (M, D) and (M, A, F); refuses no vectors, non-finite values and
    vectors whose |w|² overflows with :class:`KnowledgeBaseError` (``what`` starts the message).
    """
    try:
        a = np.asarray(w, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise KnowledgeBaseError(f"{what} are not numbers: {one_line(exc)}") from None
    A, F, D = n_actions, n_features, n_actions * n_features
    if a.ndim == 1 and a.shape[0] == D or a.ndim == 2 and a.shape == (A, F):
        X, single = a.reshape(1, D), True
    elif a.ndim == 2 and a.shape[1] == D or a.ndim == 3 and a.shape[1:] == (A, F):
        X, single = a.reshape(a.shape[0], D), False
    else:
        raise KnowledgeBaseError(
            f"{what} have shape {a.shape}; expected ({A}, {F}), ({D},), (M, {D}) or (M, {A}, {F})")
    if X.shape[0] == 0:
        raise KnowledgeBaseError(f"{what}: no vectors given")
    if not np.isfinite(X).all():
        bad = np.flatnonzero(~np.isfinite(X).all(axis=1)).tolist()
        raise KnowledgeBaseError(
            f"{what} contain non-finite values (divergent learning?) in vector(s) {_short_list(bad)}; refused")
    if not norms_finite(X):
        raise KnowledgeBaseError(f"{what} are too large (|w|² overflows: divergent learning?); refused")
    return np.ascontiguousarray(X), single


def _short_list(idx: list[int], n: int = 10) -> str:
    """``[1, 5, 7]``, or the first ``n`` and how many more (one short line for any count)."""
    return str(idx) if len(idx) <= n else f"{str(idx[:n])[:-1]}, ... ({len(idx) - n} more)]"


class KnowledgeBase:
    """A growing SOM over value-function weight vectors.

    Parameters
    ----------
    n_actions, n_features : int
        Shape (A, F) of one task's weight matrix.
    fingerprint : str, optional
        Feature-spec fingerprint the weights refer to (checked on :meth:`load`).
    config : GSOMConfig, optional
        Algorithm 1 hyperparameters.
    seed : int, optional
        Non-negative seed; ``None`` draws one from the OS (and stores it).
    rule : GrowthRule, optional
        How tasks are stored (default: the paper's online update).
    """

    def __init__(self, n_actions: int, n_features: int, fingerprint: str | None = None,
                 config: GSOMConfig | None = None, seed: int | None = 0, rule: GrowthRule | None = None):
        if int(n_actions) != n_actions or int(n_features) != n_features or n_actions < 1 or n_features < 1:
            raise KnowledgeBaseError(
                f"n_actions and n_features must be positive integers, got {n_actions}, {n_features}")
        if seed is None:
            seed = int(np.random.SeedSequence().entropy)
        if int(seed) != seed or seed < 0:
            raise KnowledgeBaseError(f"seed must be a non-negative integer, got {seed!r}")
        self.n_actions, self.n_features = int(n_actions), int(n_features)
        self.fingerprint = fingerprint or ""
        self.config = config or GSOMConfig()
        self.rule = rule or GrowthRule()
        self.seed = int(seed)
        self.n_tasks = 0
        self.n_updates = 0
        self.last_log: TrainLog | None = None
        self._gsom: GSOM | None = None
        self.retention: RetentionRecord | None = RetentionRecord(self.dim)  # None: a format-1 file's
        self._set_cache()

    # ------------------------------------------------------------------ what exploration reads
    def _set_cache(self) -> None:
        if self._gsom is None:
            self._nodes = np.zeros((0, self.dim))
        else:
            self._nodes = self._gsom.nodes  # read-only view
        self._nodes.flags.writeable = False
        self._norms = row_norms(self._nodes)
        self._norms.flags.writeable = False

    @property
    def nodes(self) -> np.ndarray:
        """Node weights (N, n_actions·n_features), read-only."""
        return self._nodes

    @property
    def node_norms(self) -> np.ndarray:
        """Cached Euclidean norms of :attr:`nodes` (refreshed whenever nodes change)."""
        return self._norms

    dim = property(lambda self: self.n_actions * self.n_features, doc="D = n_actions·n_features.")
    n_nodes = property(lambda self: self._nodes.shape[0], doc="N.")
    side = property(lambda self: 0 if self._gsom is None else self._gsom.side, doc="Grid side.")
    is_empty = property(lambda self: self._gsom is None, doc="No task added yet.")

    @property
    def errors(self) -> np.ndarray:
        return np.zeros(0) if self._gsom is None else self._gsom.errors

    def node(self, i: int) -> np.ndarray:
        """Weights of node ``i`` as an (n_actions, n_features) array (a copy)."""
        if not -self.n_nodes <= int(i) < self.n_nodes:
            raise IndexError(f"node {i} out of range for {self.n_nodes} nodes")
        return self._nodes[int(i)].reshape(self.n_actions, self.n_features).copy()

    def grid_position(self, i: int) -> tuple[int, int]:
        """(row, col) of node ``i`` (row-major, see :mod:`agents.som.gsom`)."""
        return divmod(int(i), self.side)

    # ------------------------------------------------------------------ inputs
    def _vectors(self, w, what: str = "task weights") -> tuple[np.ndarray, bool]:
        """(M, D) float64 rows and whether ``w`` was a single task (:func:`task_vectors`)."""
        return task_vectors(w, self.n_actions, self.n_features, what)

    # ------------------------------------------------------------------ training
    def _train(self, X: np.ndarray, progress: bool) -> TrainLog:
        rng = np.random.default_rng([self.seed, self.n_updates])
        rec, rule = self.retention, self.rule
        if rule.retentive and rec is None:
            raise KnowledgeBaseError(f"growth rule {rule.rule!r} needs the task archive, which a format-1 "
                                     "knowledge base lacks")
        if rule.rule == "vigilance" and self._gsom is not None and X.shape[0] == 1:
            gsom, log = vigilance_add(GSOM(self._nodes, self.config, rng, errors=self.errors),
                                      lambda: rec.winners(self._nodes), X[0], rule.rho)
        else:
            if self._gsom is None:  # first add: fresh uniform [0, 1) map on the new tasks alone
                gsom, inputs = GSOM.random(self.dim, self.config, rng), X
            else:  # Section 3.1: {current node weights} ∪ {new task weights}
                gsom, inputs = GSOM(self._nodes, self.config, rng), np.vstack([self._nodes, X])
            log = gsom.train(inputs, progress=progress)
            if rule.retentive:  # lift every stored task the training left below ρ
                gsom, fix = repair(gsom, np.vstack([rec.archive, X]), rule.rho)
                log.repair = fix.to_dict()
        self._gsom, self.last_log = gsom, log
        self.n_updates += 1
        self._set_cache()
        if rec is not None:
            rec.record(X, self._nodes, self._norms)
        return log

    def add_task(self, w, progress: bool = False) -> TrainLog:
        """Store one task's weights ``w`` ((A, F) or (D,)) by the online update."""
        X, single = self._vectors(w)
        if not single:
            raise KnowledgeBaseError(f"add_task takes one task's weights, got {X.shape[0]}; use build()")
        log = self._train(X, progress)
        self.n_tasks += 1
        return log

    def build(self, weight_vectors, progress: bool = False) -> TrainLog:
        """Store a set of task weights ((M, A, F) or (M, D)) in one training."""
        X, _ = self._vectors(weight_vectors)
        log = self._train(X, progress)
        self.n_tasks += X.shape[0]
        return log

    # ------------------------------------------------------------------ lookup
    def _require_nodes(self) -> None:
        if self._gsom is None:
            raise KnowledgeBaseError("the knowledge base is empty: add a task first")

    def similarities(self, w) -> np.ndarray:
        """Eq. 1 between ``w`` and every node: (N,) for one task, (B, N) for a batch."""
        self._require_nodes()
        X, single = self._vectors(w, "query weights")
        c = cosine_to_rows(self._nodes, X, self._norms)
        return c[0] if single else c

    def winner(self, w) -> tuple[int, float]:
        """Most cosine-similar node (lowest index on ties) and its cosine."""
        c = np.atleast_2d(self.similarities(w))[0]
        k = int(c.argmax())
        return k, float(c[k])

    def quantisation_report(self, inputs) -> QuantisationReport:
        """Best cosine of each input among the nodes and the mean quantisation error 1 - cos."""
        self._require_nodes()
        X, _ = self._vectors(inputs, "inputs")
        c = cosine_to_rows(self._nodes, X, self._norms)
        win = c.argmax(axis=1)
        best = c[np.arange(len(X)), win]
        return QuantisationReport(best, win, float(np.mean(1.0 - best)))

    def summary(self) -> dict:
        return {"nodes": self.n_nodes, "side": self.side, "dim": self.dim, "n_actions": self.n_actions,
                "n_features": self.n_features, "fingerprint": self.fingerprint, "n_tasks": self.n_tasks,
                "n_updates": self.n_updates, "seed": self.seed, "format_version": FORMAT_VERSION,
                "total_error": float(self.errors.sum()), "config": asdict(self.config),
                "growth_rule": asdict(self.rule)}

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        """Write the versioned ``.npz`` atomically (a failed save leaves the old file intact)."""
        write_kb_file(path, self)

    def to_bytes(self) -> bytes:
        """The file :meth:`save` writes, as bytes (to write with other files, or to hash)."""
        return kb_file_bytes(self)

    @classmethod
    def load(cls, path: str | os.PathLike, fingerprint: str | None = None) -> "KnowledgeBase":
        """Read and validate a file written by :meth:`save` (:class:`KnowledgeBaseError` naming the file if unusable).

        ``fingerprint``: if given, the stored feature fingerprint must equal it.
        """
        f = read_kb_file(path, fingerprint)
        try:
            kb = cls(f.n_actions, f.n_features, f.fingerprint, f.config, f.seed, f.rule)
            kb.retention = f.retention
            kb.n_tasks, kb.n_updates = f.n_tasks, f.n_updates
            if f.side:
                kb._gsom = GSOM(f.nodes, f.config, errors=f.errors)
                kb._set_cache()
        except (ValueError, MemoryError) as exc:  # e.g. n_actions·n_features too large for an empty map
            raise KnowledgeBaseError(f"{Path(path)}: unusable knowledge base: {one_line(exc)[:300]}") from None
        return kb
