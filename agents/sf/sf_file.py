"""Save and load a set of successor features (:class:`agents.sf.successor_features.SuccessorFeatures`).

File format (``.npz``, version :data:`~agents.sf.successor_features.SF_FORMAT_VERSION`, written
atomically through :func:`agents.io.atomic.atomic_write_bytes`, read with ``allow_pickle=False``),
the knowledge base's conventions (:mod:`agents.som.knowledge_base`):

====================  ==========================================================
``format_version``    int
``theta``             float64 (J, A, F, d): ψ_j(s, a) = theta[j, a]ᵀ φ_state(s)
``w``                 float64 (J, d): each policy's task reward weights
``terminal_feature``  int64 (J,): the reward feature ending policy j's episodes (−1: none)
``names``             str, JSON list of J task names
``feature_names``     str, JSON list of d reward-feature names
``fingerprint``       str, the state features' FeatureSpec fingerprint ("" if unknown)
``gamma``             float, the discount ψ was learned with
====================  ==========================================================

A file that cannot be used raises :class:`SuccessorFeaturesError` (a ValueError) whose
message names the file and the problem.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from agents.io.atomic import atomic_write_bytes
from agents.io.npz import npz_bytes, read_npz
from agents.sf.successor_features import SF_FORMAT_VERSION, SuccessorFeatures

__all__ = ["save_successor_features", "sf_file_bytes", "load_successor_features", "SuccessorFeaturesError"]


class SuccessorFeaturesError(ValueError):
    """A successor-features file cannot be used; the message names the file and the problem."""


def save_successor_features(sf: SuccessorFeatures, path: str | os.PathLike) -> None:
    """Write ``sf`` as a versioned ``.npz`` atomically (a failed save leaves the old file intact)."""
    atomic_write_bytes(path, sf_file_bytes(sf, path))


def sf_file_bytes(sf: SuccessorFeatures, path: str | os.PathLike = "successor features") -> bytes:
    """The file :func:`save_successor_features` writes, as bytes (refused, naming ``path``, if ``sf`` is unusable)."""
    why = sf.problem()
    if why:
        raise ValueError(f"{path}: refusing to save: {why}")
    arrays = {"format_version": np.int64(SF_FORMAT_VERSION), "theta": sf.theta, "w": sf.w,
              "terminal_feature": np.asarray(sf.terminal_feature, np.int64), "names": np.str_(json.dumps(list(sf.names))),
              "feature_names": np.str_(json.dumps(list(sf.feature_names))), "fingerprint": np.str_(sf.fingerprint),
              "gamma": np.float64(sf.gamma)}
    return npz_bytes(**arrays)


_SF_KEYS = ("format_version", "theta", "w", "terminal_feature", "names", "feature_names", "fingerprint", "gamma")


def load_successor_features(path: str | os.PathLike, fingerprint: str | None = None) -> SuccessorFeatures:
    """Read and validate a file written by :func:`save_successor_features` (errors: :class:`SuccessorFeaturesError`)."""
    p = Path(path)

    def fail(problem: str):
        raise SuccessorFeaturesError(f"{p}: {problem}")

    d = read_npz(p, fail, "successor-features", _SF_KEYS)
    v = d["format_version"]
    if v.shape != () or v.dtype.kind not in "iu":
        fail(f"format_version must be an integer scalar, got dtype {v.dtype} shape {v.shape}")
    if int(v) != SF_FORMAT_VERSION:
        fail(f"unknown format version {int(v)} (this version reads {SF_FORMAT_VERSION})")
    for k in ("names", "feature_names", "fingerprint"):
        if d[k].shape != () or d[k].dtype.kind != "U":
            fail(f"{k} must be a string scalar, got dtype {d[k].dtype} shape {d[k].shape}")
    if d["gamma"].shape != () or d["gamma"].dtype.kind != "f":
        fail(f"gamma must be a float scalar, got dtype {d['gamma'].dtype} shape {d['gamma'].shape}")
    try:
        names, fnames = json.loads(str(d["names"])), json.loads(str(d["feature_names"]))
    except (ValueError, RecursionError) as exc:
        fail(f"bad names: {' '.join(str(exc).split())[:200]}")
    if not (isinstance(names, list) and isinstance(fnames, list)):
        fail("names and feature_names must be JSON lists")
    sf = SuccessorFeatures(d["theta"], d["w"], d["terminal_feature"], names, fnames, str(d["fingerprint"]),
                           float(d["gamma"]))
    why = sf.problem()
    if why:
        fail(why)
    if fingerprint is not None and sf.fingerprint != fingerprint:
        fail(f"feature fingerprint {sf.fingerprint!r} does not match the expected {fingerprint!r}")
    return sf
