"""What Algorithm 1 (:mod:`agents.som.gsom`, Section 3.1) is run with and what it reports.

:class:`GSOMConfig` holds every hyperparameter of Algorithm 1 (σ0, τ1, κ0, τ2 of lines
4-5, G_T of Eq. 3, N_iter, the growth and schedule choices) and validates them;
:class:`TrainLog` records one :meth:`agents.som.gsom.GSOM.train` call, one entry per growth
check (E_i and (E_i - E_{i-1})/N of Eq. 3).  Both are re-exported by :mod:`agents.som.gsom`.
"""

from __future__ import annotations

import json
import math
import numbers
from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["GSOMConfig", "TrainLog", "ENGINES"]

ENGINES = ("auto", "direct", "coef", "span", "coef_compiled")


@dataclass(frozen=True)
class GSOMConfig:
    """Every hyperparameter of Algorithm 1 (defaults: paper + ``GSOM_add_new.m``).

    Parameters
    ----------
    initial_nodes : int
        N, a perfect square (4 = 2×2).
    sigma0, tau1, kappa0, tau2 : float
        σ = σ0·exp(-i/τ1), κ = κ0·exp(-i/τ2).
    growth_threshold : float
        G_T of Eq. 3 (``inf`` disables growth).
    n_iter : int
        N_iter.
    schedule : {"pass", "sample"}, new_error : {"mean", "zero"}
        See the :mod:`agents.som.gsom` docstring.
    max_nodes : int or None
        No growth beyond this many nodes (memory limit).
    h_cutoff : float
        Neighbourhood values h below this are treated as 0.
    engine : {"auto", "direct", "coef", "span", "coef_compiled"}
        How :meth:`agents.som.gsom.GSOM.train` computes (not a hyperparameter: the engines give
        the same map up to rounding; :mod:`agents.som.gsom` docstring).
    """

    initial_nodes: int = 4
    sigma0: float = 50.0
    tau1: float = 1000.0 / math.log(50.0)
    kappa0: float = 0.1
    tau2: float = 1000.0
    growth_threshold: float = 0.3
    n_iter: int = 1000
    schedule: str = "pass"
    new_error: str = "zero"
    max_nodes: int | None = None
    h_cutoff: float = 1e-6
    engine: str = "auto"

    def __post_init__(self) -> None:
        n, cap = self.initial_nodes, self.max_nodes
        integer = lambda v: isinstance(v, numbers.Integral) and not isinstance(v, bool)  # noqa: E731
        pos = lambda v: _real(v) and math.isfinite(v) and v > 0  # noqa: E731
        checks = {
            "initial_nodes": (integer(n) and n >= 1 and math.isqrt(n) ** 2 == n, "a positive perfect square"),
            "sigma0": (pos(self.sigma0), "finite and > 0"), "tau1": (pos(self.tau1), "finite and > 0"),
            "kappa0": (pos(self.kappa0) and self.kappa0 <= 1, "in (0, 1]"), "tau2": (pos(self.tau2), "finite and > 0"),
            "growth_threshold": (_real(self.growth_threshold) and self.growth_threshold >= 0,
                                 ">= 0 (inf: no growth)"),
            "n_iter": (integer(self.n_iter) and self.n_iter >= 1, "a positive integer"),
            "schedule": (self.schedule in ("pass", "sample"), "'pass' or 'sample'"),
            "new_error": (self.new_error in ("mean", "zero"), "'mean' or 'zero'"),
            "max_nodes": (cap is None or integer(cap) and integer(n) and cap >= n,
                          "None or an integer >= initial_nodes"),
            "h_cutoff": (_real(self.h_cutoff) and 0 <= self.h_cutoff < 1, "in [0, 1)"),
            "engine": (self.engine in ENGINES, f"one of {ENGINES}"),
        }
        for name, (ok, what) in checks.items():
            if not ok:
                raise ValueError(f"{name} must be {what}, got {getattr(self, name)!r}")

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "GSOMConfig":
        d = json.loads(text)
        if not isinstance(d, dict):
            raise ValueError("GSOM config JSON must be an object")
        if set(d) - set(cls.__dataclass_fields__):
            raise ValueError(f"unknown GSOM config keys: {sorted(set(d) - set(cls.__dataclass_fields__))}")
        return cls(**d)


def _real(v) -> bool:
    """A real number other than a bool that converts to a float (an int beyond 1e308 does not)."""
    if not isinstance(v, numbers.Real) or isinstance(v, bool):
        return False
    try:
        float(v)
    except (OverflowError, ValueError, TypeError):
        return False
    return True


@dataclass
class TrainLog:
    """What happened in one :meth:`agents.som.gsom.GSOM.train` call, one entry per growth check.

    ``n_nodes[k]`` is the map size after check k (size during step k is
    ``n_nodes[k-1]``, or ``initial_nodes`` for k = 0); ``total_error[k]`` is E_k;
    ``delta_per_node[k]`` = (E_k - E_{k-1})/N (Eq. 3); ``grew[k]`` whether the map grew;
    ``cap_blocked[k]`` whether Eq. 3 held but ``max_nodes`` prevented growth.
    """

    schedule: str
    initial_nodes: int
    engine: str
    n_nodes: np.ndarray
    total_error: np.ndarray
    delta_per_node: np.ndarray
    grew: np.ndarray
    cap_blocked: np.ndarray
    seconds: float = 0.0
    growth_steps: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.growth_steps = np.flatnonzero(self.grew)

    @property
    def final_nodes(self) -> int:
        return int(self.n_nodes[-1]) if len(self.n_nodes) else int(self.initial_nodes)

    def to_dict(self, full: bool = False) -> dict:
        d = {"schedule": self.schedule, "engine": self.engine, "initial_nodes": int(self.initial_nodes),
             "final_nodes": self.final_nodes, "growth_steps": self.growth_steps.tolist(),
             "cap_hits": int(self.cap_blocked.sum()), "seconds": round(self.seconds, 4)}
        if full:
            d.update(n_nodes=self.n_nodes.tolist(), total_error=self.total_error.tolist(),
                     delta_per_node=self.delta_per_node.tolist())
        return d
