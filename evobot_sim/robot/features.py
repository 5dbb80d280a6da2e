"""The EvoBot's feature specs (Section 4.2): the paper's 803 bins, tile coding, tabular, and the gate block.

The robot's state is (x, y, heading) in the 1.8 m arena; the environment bits are the three
source locations' indicators.  These factories build :class:`agents.features.FeatureSpec`s, which
know nothing of the robot: the numbers here (arena size, bins, tiles) are the robot's choices.

The **gate block** (a deviation beyond the paper; ``n_gate = 0`` in the paper's spec) is a one-hot of
the safe-action gating pattern of the state, which of the 3 IR sensors reads "close" (2³ = 8
patterns, index ``4·L + 2·C + R``; :func:`gate_pattern`).

A saved knowledge base fits the robot's features only if its file's feature fingerprint and
shape are those of the representation asked for (:func:`load_robot_kb`).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from agents.features import Dimension, FeatureSpec
from agents.som.knowledge_base import KnowledgeBase, KnowledgeBaseError

from evobot_sim.robot.drive import N_ACTIONS

__all__ = ["N_GATE_PATTERNS", "ROBOT_REPRESENTATIONS", "gate_pattern", "load_robot_kb", "paper_robot_spec",
           "robot_spec", "robot_tabular_spec", "robot_tiles_spec"]

#: the robot study's representations: the paper's separate bins, tile coding, tabular (+ the gate block)
ROBOT_REPRESENTATIONS = ("bins", "tiles", "tabular", "bins_gate", "tiles_gate")
N_GATE_PATTERNS = 8  #: (L, C, R) "close" patterns of the robot's 3 IR sensors


def gate_pattern(close: Sequence[bool]) -> int:
    """Index 4·L + 2·C + R of the (left, centre, right) "close" readings (the gate block's one-hot)."""
    left, centre, right = close
    return 4 * bool(left) + 2 * bool(centre) + bool(right)


def paper_robot_spec(size: float = 1.8, n_env: int = 3) -> FeatureSpec:
    """EvoBot: 300 x-bins + 300 y-bins over [0, size) m, 200 heading bins over [-π, π), 3 bits (803)."""
    return FeatureSpec(
        (
            Dimension("x", 0.0, size, 300),
            Dimension("y", 0.0, size, 300),
            Dimension("heading", -np.pi, np.pi, 200, periodic=True),
        ),
        n_env=n_env,
    )


def robot_tiles_spec(size: float = 1.8, n_env: int = 3, n_tilings: int = 8, tiles: int = 10,
                     heading_tiles: int = 8, hash_size: int = 0) -> FeatureSpec:
    """EvoBot, tile coding: 8 tilings of 10 × 10 × 8 tiles over (x, y, heading), 3 bits first.

    8 · (11 · 11 · 8) = 7,744 tile features + 3 = 7,747 (no hashing needed).  Why these
    sizes: a tile is 18 cm × 18 cm × 45° — the breadth of generalisation, about 5.5
    straight steps (33 mm each, :mod:`evobot_sim.robot.drive`) and one spin step (54.6°);
    with 8 tilings the resolution is 2.25 cm and 5.6°, finer than one step (33 mm,
    15.6° per curve step), so neighbouring states a step apart stay distinguishable.
    8 = 2^3 tilings is the smallest power of two that resolves a step (4 would give
    4.5 cm); S&B suggest a power of two ≥ 4k = 12 for k = 3 dimensions, i.e. 16 — twice
    the features and twice the learning cost per step, which the speed target (tiles
    ≤ ~1.1x the per-step cost of bins) does not leave room for.
    """
    return FeatureSpec(
        (
            Dimension("x", 0.0, size, tiles),
            Dimension("y", 0.0, size, tiles),
            Dimension("heading", -np.pi, np.pi, heading_tiles, periodic=True),
        ),
        n_env=n_env, kind="tiles", n_tilings=n_tilings, hash_size=hash_size,
    )


def robot_tabular_spec(size: float = 1.8, cells: int = 18, heading_cells: int = 8) -> FeatureSpec:
    """EvoBot, tabular: 18 × 18 × 8 = 2,592 cells of 10 cm × 10 cm × 45° (no env bits).

    A cell is the goal radius (10 cm, 3 straight steps) by one spin step; one hour of
    exploration (10,800 steps) visits each cell about 4 times on average — coarse, but
    still learnable, unlike the 300 · 300 · 200 = 18 M cells of the paper's bins.
    """
    return FeatureSpec(
        (
            Dimension("x", 0.0, size, cells),
            Dimension("y", 0.0, size, cells),
            Dimension("heading", -np.pi, np.pi, heading_cells, periodic=True),
        ),
        kind="tabular",
    )


def robot_spec(representation: str = "bins", size: float = 1.8, n_env: int = 3) -> FeatureSpec:
    """The robot spec of a representation: "bins" (:func:`paper_robot_spec`), "tiles", "tabular";
    "bins_gate" / "tiles_gate": the same with the gate block (8 gating-pattern indicators) appended."""
    if representation in ("bins_gate", "tiles_gate"):
        base = robot_spec(representation[:-5], size=size, n_env=n_env)
        return dataclasses.replace(base, n_gate=N_GATE_PATTERNS)
    if representation == "bins":
        return paper_robot_spec(size=size, n_env=n_env)
    if representation == "tiles":
        return robot_tiles_spec(size=size, n_env=n_env)
    if representation == "tabular":
        return robot_tabular_spec(size=size)
    raise ValueError(f"representation must be one of {ROBOT_REPRESENTATIONS}, got {representation!r}")


def load_robot_kb(path, representation: str, size: float = 1.8, n_env: int = 3) -> KnowledgeBase:
    """A saved knowledge base that fits the robot's ``representation`` features: its fingerprint, its action and
    feature counts; else a one-line :class:`KnowledgeBaseError` naming the file and the features it holds."""
    specs = {r: robot_spec(r, size=size, n_env=n_env) for r in ROBOT_REPRESENTATIONS}
    spec = specs[representation] if representation in specs else robot_spec(representation, size=size, n_env=n_env)
    kb = KnowledgeBase.load(path)
    if kb.fingerprint != spec.fingerprint:
        known = {s.fingerprint: r for r, s in specs.items()}
        held = f"{known[kb.fingerprint]!r} features" if kb.fingerprint in known else "unknown features"
        raise KnowledgeBaseError(f"{path}: feature fingerprint {kb.fingerprint!r} ({held}) does not match the "
                                 f"study's representation {representation!r} ({spec.fingerprint!r})")
    if (kb.n_actions, kb.n_features) != (N_ACTIONS, spec.n_features):
        raise KnowledgeBaseError(f"{path}: holds {kb.n_actions} actions x {kb.n_features} features, the study's "
                                 f"{representation!r} representation needs {N_ACTIONS} x {spec.n_features}")
    return kb
