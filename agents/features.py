"""Binary state features for linear value functions (Section 4 of the paper).

The paper's full feature vector is F = F_e ∪ F_a: the environment-feature bits F_e
(4 stimulus bits in the 2D world, 3 in the robot arena) followed by the agent's state
features F_a.  Three encodings of F_a are offered:

``"onehot"`` (the paper's linear FA)
    one one-hot block per state dimension, concatenated: 100 + 100 bins in 2D,
    300 (x) + 300 (y) + 200 (heading) bins for the robot.  Exactly one bit is set per
    dimension.  With a linear Q the dimensions then enter as independent additive terms.
``"tabular"``
    a single one-hot over the product grid of all dimensions (one feature per cell);
    the environment bits are *not* appended, because in a tabular value function
    the cell already determines them.
``"tiles"`` (conjunctive tile coding, Sutton & Barto 2018, §9.5.4)
    ``n_tilings`` tilings, each a grid over *all* dimensions jointly (``bins`` tiles per
    dimension), offset from one another asymmetrically: tiling i is displaced by
    ``i·(2j+1)/n_tilings`` of a tile width along dimension j (the displacement vector
    (1, 3, 5, …) of §9.5.4), taken modulo one tile.  A non-periodic dimension needs
    ``bins + 1`` tiles per tiling (the displaced grid sticks out by up to one tile); a
    periodic one (heading) has ``bins`` tiles and wraps.  Exactly one tile per tiling is
    active, so ``n_tilings`` state bits are set.  ``hash_size > 0`` folds the
    ``n_tilings · Π tiles`` indices into that many features with a fixed multiplicative
    hash (collisions may then merge two active tiles into one bit).  Environment bits
    come first, as for "onehot".

Layout of a feature vector: ``[env bits (n_env) | state block | gate block (n_gate)]`` —
the authors' MATLAB code (``featsfromstate.m``) puts the environment bits first, and so do
we.  The **gate block** (a deviation beyond the paper; ``n_gate = 0`` in the
paper's specs) is a one-hot of the safe-action gating pattern of the state — which of the
robot's 3 IR sensors reads "close" (2³ = 8 patterns, index ``4·L + 2·C + R``).  Under
safe-action gating an unsafe action does not move the robot (Section 4.2); the paper's
features cannot tell a gated action from a safe one, so a frozen greedy policy can keep
choosing a gated action.  With the gate block, Q(s, a) = w_a·φ(s) has one weight per
(action, pattern): it can learn that an action is held under a pattern.

Binning: bin ``k = floor((x - low) / (high - low) * bins)``, clipped to ``[0, bins-1]``;
a periodic dimension (heading) wraps into ``[low, high)`` first.  (The authors' code
uses ``round(bins * x / high)`` with 1-based indices; the difference only moves bin
edges by half a bin.)  Tiles: ``k = floor(u + o_ij)`` with ``u = (x - low)·bins/span``
and ``o_ij`` the offset above, clipped to ``[0, bins]`` (wrapped modulo ``bins`` when
periodic).

A :class:`FeatureSpec` has a stable :attr:`~FeatureSpec.fingerprint` (a hash of its
canonical JSON form) so a stored weight vector knows what its elements mean.  The
tile parameters enter the canonical form only for "tiles", so the fingerprints of the
"onehot" and "tabular" specs (and every file that stores them) are unchanged.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np

__all__ = ["Dimension", "FeatureSpec", "FEATURE_FORMAT_VERSION", "nonzero_features"]

FEATURE_FORMAT_VERSION = 1
_KINDS = ("onehot", "tabular", "tiles")
_HASH_MULT = 2654435761  # Knuth's multiplicative hash constant (mod 2**32)


@dataclass(frozen=True)
class Dimension:
    """One continuous state dimension cut into ``bins`` equal bins over ``[low, high)``."""

    name: str
    low: float
    high: float
    bins: int
    periodic: bool = False

    def __post_init__(self) -> None:
        if not (np.isfinite(self.low) and np.isfinite(self.high)) or self.high <= self.low:
            raise ValueError(f"dimension {self.name!r}: need finite low < high, got {self.low}, {self.high}")
        if int(self.bins) != self.bins or self.bins < 1:
            raise ValueError(f"dimension {self.name!r}: bins must be a positive integer, got {self.bins}")

    def bin_of(self, x: np.ndarray) -> np.ndarray:
        """Bin index of each value in ``x`` (any shape), as int64."""
        x = np.asarray(x, dtype=np.float64)
        span = self.high - self.low
        if self.periodic:
            x = self.low + np.mod(x - self.low, span)
        k = np.floor((x - self.low) * (self.bins / span)).astype(np.int64)
        return np.clip(k, 0, self.bins - 1)


@dataclass(frozen=True)
class FeatureSpec:
    """What each element of a feature (and hence weight) vector means.

    Parameters
    ----------
    dims : tuple of Dimension
        The state dimensions, in order (for "tiles", ``bins`` is the number of tiles per
        dimension of one tiling).
    n_env : int
        Number of environment-feature bits F_e (placed first; not used by "tabular").
    kind : {"onehot", "tabular", "tiles"}
        See the module docstring.
    n_tilings : int
        Number of offset tilings ("tiles" only; 1 otherwise).
    hash_size : int
        "tiles" only: 0 for no hashing, else the number of state features the tile
        indices are hashed into.
    n_gate : int
        Gating-pattern indicators appended after the state block (0, or
        :data:`evobot_sim.robot.features.N_GATE_PATTERNS` for the robot; not for "tabular").
    """

    dims: tuple[Dimension, ...]
    n_env: int = 0
    kind: str = "onehot"
    n_tilings: int = 1
    hash_size: int = 0
    n_gate: int = 0
    _offsets: tuple[int, ...] = field(init=False, repr=False, compare=False)
    _tiles: tuple = field(init=False, repr=False, compare=False)
    _bins: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "dims", tuple(self.dims))
        if self.kind not in _KINDS:
            raise ValueError(f"feature kind must be one of {_KINDS}, got {self.kind!r}")
        if not self.dims:
            raise ValueError("a FeatureSpec needs at least one dimension")
        if int(self.n_env) != self.n_env or self.n_env < 0:
            raise ValueError(f"n_env must be a non-negative integer, got {self.n_env}")
        if self.kind != "tiles" and (self.n_tilings != 1 or self.hash_size != 0):
            raise ValueError(f"n_tilings and hash_size apply to kind 'tiles' only, not {self.kind!r}")
        if int(self.n_tilings) != self.n_tilings or self.n_tilings < 1:
            raise ValueError(f"n_tilings must be a positive integer, got {self.n_tilings}")
        if int(self.hash_size) != self.hash_size or self.hash_size < 0:
            raise ValueError(f"hash_size must be a non-negative integer, got {self.hash_size}")
        if int(self.n_gate) != self.n_gate or self.n_gate < 0 or (self.n_gate and self.kind == "tabular"):
            raise ValueError(f"n_gate must be a non-negative integer (0 for 'tabular'), got {self.n_gate}")
        tiles = ()
        if self.kind == "onehot":
            offs, o = [], self.n_env
            for d in self.dims:
                offs.append(o)
                o += d.bins
        else:
            offs = [0]
        if self.kind == "tiles":
            tiles = self._tile_geometry()
        object.__setattr__(self, "_offsets", tuple(offs))
        object.__setattr__(self, "_tiles", tiles)
        # per dimension (low, span, bins/span, bins-1, periodic) for state_indices' bins,
        # the numbers it would otherwise recompute at every call
        object.__setattr__(self, "_bins", tuple((d.low, d.high - d.low, d.bins / (d.high - d.low), d.bins - 1,
                                                 d.periodic) for d in self.dims))

    def _tile_geometry(self) -> tuple:
        """Per dimension (low, span, bins/span, periodic, bins, tiles per tiling), the offsets
        ``o[i][j] = ((i·(2j+1)) mod n) / n`` (S&B §9.5.4) and the cells per tiling."""
        n = int(self.n_tilings)
        per_dim = tuple((float(d.low), float(d.high - d.low), d.bins / (d.high - d.low), bool(d.periodic),
                         int(d.bins), int(d.bins) if d.periodic else int(d.bins) + 1) for d in self.dims)
        shift = tuple(tuple(((i * (2 * j + 1)) % n) / n for j in range(len(self.dims))) for i in range(n))
        cells = int(np.prod([t[5] for t in per_dim]))
        if n * cells >= 2**31:
            raise ValueError(f"{n} tilings of {cells} tiles are too many to index (use fewer tiles)")
        return per_dim, shift, cells

    # ------------------------------------------------------------------ sizes
    @property
    def tiles_per_tiling(self) -> int:
        """Cells of one tiling ("tiles" only)."""
        return self._tiles[2]

    @property
    def n_state(self) -> int:
        """Length of the state block F_a."""
        if self.kind == "onehot":
            return int(sum(d.bins for d in self.dims))
        if self.kind == "tiles":
            return int(self.hash_size) if self.hash_size else int(self.n_tilings) * self._tiles[2]
        return int(np.prod([d.bins for d in self.dims]))

    @property
    def n_features(self) -> int:
        """Total length of a feature vector."""
        return self.n_state + (0 if self.kind == "tabular" else self.n_env) + int(self.n_gate)

    @property
    def gate_offset(self) -> int:
        """Index of the first gate feature (the gate block ends the vector)."""
        return self.n_features - int(self.n_gate)

    # ------------------------------------------------------------------ encoding
    def active_indices(self, states: np.ndarray) -> np.ndarray:
        """Indices of the set state bits: shape (B, n_dims) for "onehot", (B, 1) for "tabular",
        (B, n_tilings) for "tiles" (env-bit offset included, as for "onehot").

        ``states`` has shape (n_dims,) or (B, n_dims).
        """
        S = np.atleast_2d(np.asarray(states, dtype=np.float64))
        if S.shape[1] != len(self.dims):
            raise ValueError(f"expected states with {len(self.dims)} columns, got shape {S.shape}")
        if self.kind == "tiles":
            return self._tile_indices(S)
        ks = [d.bin_of(S[:, j]) for j, d in enumerate(self.dims)]
        if self.kind == "onehot":
            return np.stack([k + off for k, off in zip(ks, self._offsets)], axis=1)
        cell = np.zeros(S.shape[0], dtype=np.int64)
        for k, d in zip(ks, self.dims):
            cell = cell * d.bins + k
        return cell[:, None]

    def _tile_indices(self, S: np.ndarray) -> np.ndarray:
        per_dim, shift, cells = self._tiles
        shift = np.asarray(shift)  # (n, D)
        cell = np.zeros((S.shape[0], self.n_tilings), dtype=np.int64)
        for j, (low, span, scale, periodic, bins, size) in enumerate(per_dim):
            x = S[:, j]
            if periodic:
                x = low + np.mod(x - low, span)
            k = np.floor((x - low)[:, None] * scale + shift[None, :, j]).astype(np.int64)
            k = np.mod(k, bins) if periodic else np.clip(k, 0, bins)
            cell = cell * size + k
        flat = np.arange(self.n_tilings, dtype=np.int64)[None, :] * cells + cell
        if self.hash_size:
            flat = (flat * _HASH_MULT) % 2**32 % self.hash_size
        return flat + self.n_env

    def state_indices(self, state: Sequence[float]) -> list[int]:
        """:meth:`active_indices` of one state as a list, in scalar Python (~10x faster per call).

        The same arithmetic in the same order as the vectorised encoders (Python's float
        ``%`` and ``math.floor`` agree with numpy's ``mod`` and ``floor`` bit for bit); the
        environments use this at every step.  ``tests/test_tile_coding.py`` checks equality.
        """
        if self.kind == "tiles":
            per_dim, shift, cells = self._tiles
            us = []
            for (low, span, scale, periodic, _, _), x in zip(per_dim, state):
                if periodic:
                    x = low + (x - low) % span
                us.append((x - low) * scale)
            out = []
            for i, sh in enumerate(shift):
                cell = 0
                for (_, _, _, periodic, bins, size), u, o in zip(per_dim, us, sh):
                    k = math.floor(u + o)
                    k = k % bins if periodic else min(max(k, 0), bins)
                    cell = cell * size + k
                flat = i * cells + cell
                if self.hash_size:
                    flat = (flat * _HASH_MULT) % 2**32 % self.hash_size
                out.append(flat + self.n_env)
            return out
        ks = []
        floor = math.floor
        for (low, span, scale, top, periodic), x in zip(self._bins, state):
            if periodic:
                x = low + (x - low) % span
            ks.append(min(max(floor((x - low) * scale), 0), top))
        if self.kind == "onehot":
            return [k + off for k, off in zip(ks, self._offsets)]
        cell = 0
        for k, d in zip(ks, self.dims):
            cell = cell * d.bins + k
        return [cell]

    def encode_batch(self, states: np.ndarray, env: np.ndarray | None = None, out: np.ndarray | None = None,
                     gate: np.ndarray | None = None) -> np.ndarray:
        """Binary feature matrix (B, n_features), float64.

        ``env`` is (B, n_env) of 0/1 values (ignored for "tabular").  ``out`` may be a
        preallocated array to fill in place.  ``gate`` (B,) the gating-pattern index of
        each state (the robot's: :func:`evobot_sim.robot.features.gate_pattern`), required when ``n_gate > 0``.
        """
        idx = self.active_indices(states)
        B = idx.shape[0]
        if out is None:
            out = np.zeros((B, self.n_features), dtype=np.float64)
        else:
            out.fill(0.0)
        out[np.arange(B)[:, None], idx] = 1.0
        if self.kind != "tabular" and self.n_env:
            if env is None:
                raise ValueError(f"this spec has {self.n_env} environment bits: pass env")
            E = np.atleast_2d(np.asarray(env, dtype=np.float64))
            if E.shape != (B, self.n_env):
                raise ValueError(f"env must have shape ({B}, {self.n_env}), got {E.shape}")
            out[:, : self.n_env] = E
        if self.n_gate:
            if gate is None:
                raise ValueError(f"this spec has {self.n_gate} gate features: pass gate")
            g = np.atleast_1d(np.asarray(gate, dtype=np.int64))
            if g.shape != (B,) or ((g < 0) | (g >= self.n_gate)).any():
                raise ValueError(f"gate must be {B} pattern indices in [0, {self.n_gate}), got {g.tolist()}")
            out[np.arange(B), self.gate_offset + g] = 1.0
        return out

    def encode(self, state: np.ndarray, env: np.ndarray | None = None, gate: int | None = None) -> np.ndarray:
        """Feature vector (n_features,) of one state (``gate``: its gating-pattern index, if ``n_gate``)."""
        E = None if env is None else np.asarray(env, dtype=np.float64)[None, :]
        G = None if gate is None else np.array([gate])
        return self.encode_batch(np.asarray(state, dtype=np.float64)[None, :], E, gate=G)[0]

    # ------------------------------------------------------------------ identity
    def to_dict(self) -> dict:
        d = {
            "format": FEATURE_FORMAT_VERSION,
            "kind": self.kind,
            "n_env": int(self.n_env),
            "dims": [{**asdict(d), "low": float(d.low), "high": float(d.high), "bins": int(d.bins)} for d in self.dims],
        }
        if self.kind == "tiles":  # only here: the onehot/tabular fingerprints stay what they were
            d.update({"n_tilings": int(self.n_tilings), "hash_size": int(self.hash_size),
                      "offsets": "asymmetric (1, 3, 5, ...) / n_tilings, Sutton & Barto 9.5.4"})
        if self.n_gate:  # likewise: specs without a gate block keep their fingerprints
            d["n_gate"] = int(self.n_gate)
            d["gate"] = "one-hot of the (L, C, R) close pattern, index 4L + 2C + R, after the state block"
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "FeatureSpec":
        if d.get("format") != FEATURE_FORMAT_VERSION:
            raise ValueError(f"unknown feature-spec format {d.get('format')!r}")
        return cls(dims=tuple(Dimension(**x) for x in d["dims"]), n_env=int(d["n_env"]), kind=d["kind"],
                   n_tilings=int(d.get("n_tilings", 1)), hash_size=int(d.get("hash_size", 0)),
                   n_gate=int(d.get("n_gate", 0)))

    @property
    def fingerprint(self) -> str:
        """Stable 16-hex-digit hash of the canonical JSON form of this spec."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    # ------------------------------------------------------------------ the paper's specs
    @classmethod
    def paper_2d(cls, size: float = 30.0, bins: int = 100, n_env: int = 4, kind: str = "onehot") -> "FeatureSpec":
        """2D navigation: x and y in [0, size) with ``bins`` bins each, plus 4 stimulus bits (204)."""
        return cls((Dimension("x", 0.0, size, bins), Dimension("y", 0.0, size, bins)), n_env=n_env, kind=kind)


def nonzero_features(phi) -> tuple[np.ndarray, ...]:
    """``np.nonzero(phi)`` of a feature array: the same index arrays in the same order, faster.

    A linear value function reads only the active (non-zero) features of φ(s).  numpy's
    ``nonzero`` tests every element of a float array through the dtype's truth function;
    here ``phi != 0`` (the same truth: ±0 is zero, NaN is not) makes a boolean mask first,
    whose flat indices are found by a tight loop and split into (row, column) by one
    ``divmod`` — several times faster on vectors of thousands of features (the robot's
    tiles), the same on short ones.  ``tests/test_nonzero_features.py`` checks it against
    ``np.nonzero`` (dtypes, signed zeros, NaN, infinities, empty arrays).
    """
    phi = np.asarray(phi)
    flat = np.flatnonzero(phi != 0)
    if phi.ndim == 1:
        return (flat,)
    if phi.ndim == 2 and phi.shape[1]:
        return tuple(np.divmod(flat, phi.shape[1]))
    return np.unravel_index(flat, phi.shape) if phi.ndim else np.nonzero(phi)
