"""The knowledge base's file: a versioned ``.npz``, written atomically, validated field by field on load.

File format (``.npz``, version :data:`FORMAT_VERSION`; written atomically through
:func:`agents.io.atomic.atomic_write_bytes`, read with ``allow_pickle=False``):

================  ==========================================================
``format_version``  int, :data:`FORMAT_VERSION`
``nodes``           float64 (side², n_actions·n_features), row-major grid order
``side``            int, grid side (0 for an empty knowledge base)
``errors``          float64 (side²,), error vector e of the last training (Eq. 2)
``config``          str, :class:`~agents.som.gsom.GSOMConfig` as JSON
``fingerprint``     str, :attr:`agents.features.FeatureSpec.fingerprint` ("" if unknown)
``n_actions``, ``n_features``, ``n_tasks`` (tasks added), ``n_updates`` (training calls): int
``seed``            str (decimal; seeds may exceed 64 bits)
``growth_rule``     str, :class:`~agents.som.retentive.GrowthRule` as JSON (format 2)
``archive``         float64 (n_tasks, D), every stored task vector (format 2)
``retention``       float64 (n_tasks, n_updates), the retention matrix R (format 2,
                    :mod:`agents.som.retention`; NaN before a task was stored)
================  ==========================================================

Format 1 files (before the growth rules: no growth rule, archive or retention) still load; their
:attr:`KnowledgeBase.retention` is ``None`` (the matrix is absent) and stays so.

Growth rule: ``rule=GrowthRule("vigilance", rho)`` or ``"repair"`` stores tasks so
that every stored task keeps a best cosine ≥ ρ (:mod:`agents.som.retentive`); the
default ``"paper"`` is the online update above, bit for bit.

Loading validates all of it and raises ``KnowledgeBaseError("<path>: <problem>")`` (one
line) for every file it cannot use: a missing path, a folder or other non-regular file,
not a zip / ``.npz`` (empty, truncated, garbage, a plain ``.npy``), missing entries,
entries that are not arrays or hold objects, wrong dtypes or shapes, an unknown
``format_version``, sizes that disagree (``side``, ``nodes``, ``n_actions·n_features``),
non-finite or overflowing nodes, negative errors, a bad config or seed.  It also
removes stale temporary files of that path left by killed writers
(:func:`agents.io.atomic.remove_stale_temps`; the file is opened by
:func:`agents.io.npz.read_npz`).  :func:`file_problem` and :func:`task_vectors` are the
checks the CLI applies to its weight files.

Reading validates all of it and raises ``KnowledgeBaseError("<path>: <problem>")`` (one line) for
every file it cannot use: a missing path, a folder or other non-regular file, not a zip / ``.npz``
(empty, truncated, garbage, a plain ``.npy``), missing entries, entries that are not arrays or hold
objects, wrong dtypes or shapes, an unknown ``format_version``, sizes that disagree (``side``,
``nodes``, ``n_actions·n_features``), non-finite or overflowing nodes, negative errors, a bad config
or seed.  It also removes stale temporary files of that path left by killed writers
(:func:`agents.io.atomic.remove_stale_temps`; the file is opened by :func:`agents.io.npz.read_npz`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from agents.io.atomic import atomic_write_bytes
from agents.io.npz import npz_bytes, one_line, read_npz
from agents.som.config import GSOMConfig
from agents.som.retention import RetentionRecord
from agents.som.retentive import GrowthRule

__all__ = ["FORMAT_VERSION", "READABLE_VERSIONS", "KBFields", "KnowledgeBaseError", "kb_file_bytes", "norms_finite",
           "read_kb_file", "write_kb_file"]

FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
_INT_KEYS = ("format_version", "side", "n_actions", "n_features", "n_tasks", "n_updates")
_STR_KEYS = ("config", "fingerprint", "seed")
_KEYS = _INT_KEYS + _STR_KEYS + ("nodes", "errors")
_KEYS_V2 = ("growth_rule", "archive", "retention")


class KnowledgeBaseError(ValueError):
    """A knowledge-base file or a task vector that cannot be used (one-line message)."""


class KBFields(NamedTuple):
    """What a valid file holds, checked."""

    n_actions: int
    n_features: int
    side: int
    nodes: np.ndarray
    errors: np.ndarray
    fingerprint: str
    config: GSOMConfig
    seed: int
    rule: GrowthRule
    retention: RetentionRecord | None
    n_tasks: int
    n_updates: int


def norms_finite(X: np.ndarray) -> bool:
    """|x|² of every row is finite (no overflow)."""
    with np.errstate(over="ignore"):
        return bool(np.isfinite(np.einsum("ij,ij->i", X, X)).all())


def write_kb_file(path: str | os.PathLike, kb) -> None:
    """Write ``kb`` (a :class:`~agents.som.knowledge_base.KnowledgeBase`) atomically: a failed write leaves the old file."""
    atomic_write_bytes(path, kb_file_bytes(kb))


def kb_file_bytes(kb) -> bytes:
    """The file :func:`write_kb_file` writes, as bytes."""
    arrays = {
        "format_version": np.int64(FORMAT_VERSION), "nodes": np.asarray(kb._nodes, dtype=np.float64),
        "side": np.int64(kb.side), "errors": kb.errors, "config": np.str_(kb.config.to_json()),
        "fingerprint": np.str_(kb.fingerprint), "n_actions": np.int64(kb.n_actions),
        "n_features": np.int64(kb.n_features), "n_tasks": np.int64(kb.n_tasks),
        "n_updates": np.int64(kb.n_updates), "seed": np.str_(str(kb.seed)),
        "growth_rule": np.str_(kb.rule.to_json()),
    }
    if kb.retention is not None:  # a KB loaded from a format-1 file has none: the keys are left out
        arrays.update(archive=kb.retention.archive, retention=kb.retention.matrix)
    return npz_bytes(**arrays)


def read_kb_file(path: str | os.PathLike, fingerprint: str | None = None) -> KBFields:
    """Read and validate a knowledge-base file; ``fingerprint``, if given, must equal the stored one."""
    p = Path(path)

    def fail(problem: str):
        raise KnowledgeBaseError(f"{p}: {problem}")

    d = read_npz(p, fail, "knowledge-base", _KEYS, _KEYS_V2)
    v = {}
    for k in _INT_KEYS:
        a = d[k]
        if a.shape != () or a.dtype.kind not in "iu":
            fail(f"{k} must be an integer scalar, got dtype {a.dtype} shape {a.shape}")
        v[k] = int(a)
    for k in _STR_KEYS + (("growth_rule",) if "growth_rule" in d else ()):
        if d[k].shape != () or d[k].dtype.kind != "U":
            fail(f"{k} must be a string scalar, got dtype {d[k].dtype} shape {d[k].shape}")
        v[k] = str(d[k])
    if v["format_version"] not in READABLE_VERSIONS:
        fail(f"unknown format version {v['format_version']} (this version reads {READABLE_VERSIONS})")
    if v["format_version"] >= 2 and "growth_rule" not in d:
        fail("missing key growth_rule (format 2 files have it)")
    if fingerprint is not None and v["fingerprint"] != fingerprint:
        fail(f"feature fingerprint {v['fingerprint']!r} does not match the expected {fingerprint!r}")
    A, F, side = v["n_actions"], v["n_features"], v["side"]
    if A < 1 or F < 1 or side < 0 or v["n_tasks"] < 0 or v["n_updates"] < 0:
        fail(f"invalid sizes n_actions={A} n_features={F} side={side} n_tasks={v['n_tasks']}")
    if (side == 0) != (v["n_tasks"] == 0):
        fail(f"inconsistent: side {side} with {v['n_tasks']} tasks")
    nodes, errors = d["nodes"], d["errors"]
    if nodes.dtype != np.float64 or nodes.shape != (side * side, A * F):
        fail(f"nodes have dtype {nodes.dtype} shape {nodes.shape}; expected float64 ({side * side}, {A * F}) "
             f"for a {side}x{side} grid of {A}x{F} weights")
    if errors.dtype != np.float64 or errors.shape != (side * side,):
        fail(f"errors have dtype {errors.dtype} shape {errors.shape}; expected float64 ({side * side},)")
    if not (np.isfinite(nodes).all() and np.isfinite(errors).all()):
        fail("nodes or errors contain non-finite values")
    if not norms_finite(nodes):
        fail("nodes are too large (|w|² overflows)")
    if (errors < 0).any():
        fail("errors must be non-negative (Eq. 2 adds 1 - cos >= 0)")
    try:
        config = GSOMConfig.from_json(v["config"])
    except (ValueError, TypeError, RecursionError) as exc:  # RecursionError: absurdly nested JSON
        fail(f"bad GSOM config: {one_line(exc)[:300]}")
    try:
        seed = int(v["seed"])
    except ValueError as exc:
        fail(f"bad seed: {one_line(exc)[:300]}")
    if seed < 0:
        fail(f"seed must be non-negative, got {seed}")
    try:
        rule = GrowthRule.from_json(v["growth_rule"]) if "growth_rule" in v else GrowthRule()
    except (ValueError, TypeError, RecursionError) as exc:
        fail(f"bad growth rule: {one_line(exc)[:300]}")
    rec = None
    if ("archive" in d) != ("retention" in d):
        fail("archive and retention must be both present or both absent")
    if "archive" in d:
        rec = RetentionRecord(A * F)
        rec.archive, rec.matrix = d["archive"], d["retention"]
        why = rec.problem(v["n_tasks"], v["n_updates"])
        if why:
            fail(why)
    elif rule.retentive:
        fail(f"growth rule {rule.rule!r} needs the task archive, which is missing")
    return KBFields(A, F, side, nodes, errors, v["fingerprint"], config, seed, rule, rec, v["n_tasks"],
                    v["n_updates"])
