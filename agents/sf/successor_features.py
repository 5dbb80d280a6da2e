"""Successor features and generalised policy improvement (SFQL; Barreto et al., NIPS 2017).

The strongest known transfer method for tasks that differ only in their reward, the peer
of SOM advice.  Physics-free: an agent is features in, actions 0..A−1 out.

The paper's equations, with this module's names
-----------------------------------------------
Reward features (Eq. 2)
    r(s, a, s′) = φ(s, a, s′) · w.  :class:`agents.sf.reward_features.RewardFeatures` builds φ
    (d components) for tasks given as stimulus *patterns* with the bench's goal test ("every
    stimulus bit of the task present" — not linear in the raw bits, so one indicator per
    pattern), and its ``weights`` the exact w of each task.
Successor features (Eq. 3–4)
    ψ^π(s, a) = E^π[Σ_{i≥0} γ^i φ_{t+i+1} | S_t = s, A_t = a], so Q^π_w(s, a) = ψ^π(s, a) · w.
    Linear: ψ_j(s, a) = Θ_j[a]ᵀ φ_state(s) (the same state features as the Q-learners,
    crossed with the action), Θ of shape (B, J, A, F, d) for B agents and J policies.
    Learned by TD on the vector cumulant φ (:func:`td_update`):
    δ = φ_{t+1} + γ (1 − terminal) ψ_j(s′, a′_j) − ψ_j(s, a), Θ_j[a] += α δ ⊗ φ_state(s),
    with a′_j = π_j(s′).  (λ > 0 adds Watkins eligibility traces, one per policy.)
GPI (Theorem 1, Eq. 5)
    π(s) ∈ argmax_a max_j ψ_j(s, a) · w_target (:func:`gpi`): the max runs over the sources
    *and* the target's own ψ.
SFQL (Algorithm 3 of the paper's supplement)
    per target transition: fit w to r ≈ φ · w (:class:`RewardModel`); update the target's ψ
    with a′ = the GPI action at s′; ``variant="sfql"`` also updates the source c that the
    GPI chose at s (c = argmax_j max_b ψ_j(s, b)·w) with a′ = argmax_b ψ_c(s′, b)·w_c — "SFQL
    proper"; ``variant="gpi"`` keeps the sources frozen (GPI over fixed sources + own ψ).
    :class:`SFQLAgent` holds the two together.  ``w_rule``: "lstsq" (ridge least squares
    on all target transitions so far), "sgd" (the paper's w ← w + α_w (r − φ·w) φ) or
    "oracle" (w given: zero-shot transfer).

Termination under another task's goal (the known weak point, documented choice)
-------------------------------------------------------------------------------
Goals are terminal *for the task whose goal it is*.  Each policy j carries the index of the
reward feature that ends its episodes (``terminal_feature``, the indicator of its own goal
pattern): ψ_j bootstraps through every other task's goal and stops only at its own.  So
ψ_j is exactly π_j's SF in the MDP where π_j was learned, stored once whatever target
comes later, and ψ_j·w_j is π_j's own Q.  The price: for a target t ≠ j, ψ_j·w_t evaluates
π_j as if t's goal did not end the episode (it counts the first +100 at t's goal
correctly, then continues to j's goal).  The alternative — ending ψ_j at *every* task's
goal — makes ψ_j·w_j wrong for its own task (a passage through another goal would be
valued as the end of all costs) and corrupts the sources' own policies under SFQL's
refinement.  The target's own ψ ends at the target's goal, so the error only affects
behaviour where a source wins the GPI max, and vanishes as the target's ψ is learned.
When SFQL refines a source c on a target transition, c keeps its own termination: at the
target's goal it bootstraps from ψ_c(s′, π_c(s′)), at c's goal it stops.

Files: :mod:`agents.sf.sf_file` saves and loads a :class:`SuccessorFeatures`
set as a versioned ``.npz`` (format :data:`SF_FORMAT_VERSION`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass

import numpy as np

from agents.features import nonzero_features
from agents.qlearning.dense import DivergenceError

__all__ = ["SFConfig", "SuccessorFeatures", "RewardModel", "SFQLAgent", "gpi", "active_rows",
           "td_update", "SF_FORMAT_VERSION", "W_RULES", "VARIANTS"]

SF_FORMAT_VERSION = 1
W_RULES = ("lstsq", "sgd", "oracle")
VARIANTS = ("sfql", "gpi")


@dataclass(frozen=True)
class SFConfig:
    """Hyperparameters of the SF learner; α, γ, λ default to the paper's Q(λ) values (Section 4.1).

    ``lam`` applies to the target's ψ (Watkins traces, cut after non-greedy actions when
    ``cut_traces``); source refinement is one-step (Barreto's SFQL).  ``step_cap``: α_eff =
    min(α, 1/‖φ_state‖²), as :class:`agents.qlearning.qlambda.QLambdaConfig`.  ``target_init``:
    "copy_last" starts the target's ψ as a copy of the most recent source (the paper's
    ψ̃_t ← ψ̃_{t−1}), "zeros" from 0.  ``ridge`` regularises "lstsq"; ``alpha_w`` is the "sgd" rate.
    """

    alpha: float = 0.3
    gamma: float = 0.9
    lam: float = 0.0
    cut_traces: bool = True
    step_cap: bool = True
    variant: str = "sfql"
    w_rule: str = "lstsq"
    alpha_w: float = 0.1
    ridge: float = 1e-3
    target_init: str = "copy_last"
    max_abs_value: float = 1e6

    def __post_init__(self) -> None:
        for name in ("alpha", "gamma", "lam", "alpha_w"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.w_rule not in W_RULES:
            raise ValueError(f"w_rule must be one of {W_RULES}, got {self.w_rule!r}")
        if self.target_init not in ("copy_last", "zeros"):
            raise ValueError(f"target_init must be 'copy_last' or 'zeros', got {self.target_init!r}")
        if not self.ridge > 0:
            raise ValueError(f"ridge must be > 0, got {self.ridge}")

    def to_dict(self) -> dict:
        return asdict(self)


def active_rows(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The non-zero entries of each row of ``phi`` (B, F): indices (B, k) and values (B, k), zero-padded."""
    phi = np.asarray(phi)
    rows, cols = nonzero_features(phi)
    counts = np.bincount(rows, minlength=len(phi))
    k = max(1, int(counts.max()) if len(counts) else 1)
    pos = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
    idx, val = np.zeros((len(phi), k), np.int64), np.zeros((len(phi), k))
    idx[rows, pos], val[rows, pos] = cols, phi[rows, cols]
    return idx, val


def _psi_at(theta: np.ndarray, idx: np.ndarray, val: np.ndarray) -> np.ndarray:
    """ψ (B, J, A, d) = Σ_f φ_f Θ[b, j, :, f, :] from the active features only."""
    B = len(idx)
    g = theta[np.arange(B)[:, None], :, :, idx]  # (B, k, J, A, d)
    return np.einsum("bk,bkjad->bjad", val, g)


def gpi(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Generalised policy improvement (Theorem 1): Q (B, A) = max_j q[:, j] and the maximising policy c (B, A)."""
    c = q.argmax(axis=1)
    return np.take_along_axis(q, c[:, None], axis=1)[:, 0], c


def td_update(theta, phi, actions, cumulant, phi_next, next_actions, terminal, cfg: SFConfig, policies=None,
              traces=None, cut=None, active=None, rows=None) -> None:
    """One TD step of the successor features of policies ``policies`` (B, P) (Eq. 4, vector cumulant).

    ``theta`` (B, J, A, F, d) is updated in place for policy ``policies[b, p]`` of agent b
    (default: every policy).  ``next_actions`` (B, P) is a′ = π_j(s′), ``terminal`` (B, P)
    whether s′ ends policy j's episodes, ``cumulant`` (B, d) φ(s, a, s′).  ``traces`` (B, P, A,
    F) enables λ = ``cfg.lam`` (replacing traces; ``cut`` (B, P) zeroes them first: Watkins).
    ``active`` (B,) bool: only those agents learn.  ``rows``: :func:`active_rows` of
    (``phi``, ``phi_next``) if the caller has them.
    """
    B, J = theta.shape[:2]
    b = np.arange(B)[:, None]
    pol = np.broadcast_to(np.arange(J), (B, J)) if policies is None else np.asarray(policies)
    (idx, val), (idn, van) = rows if rows is not None else (active_rows(phi), active_rows(phi_next))
    a = np.asarray(actions)[:, None]
    psi_sa = _value(theta, pol, a, idx, val)
    psi_next = _value(theta, pol, np.asarray(next_actions), idn, van)
    delta = cumulant[:, None, :] + cfg.gamma * (~np.asarray(terminal, bool))[..., None] * psi_next - psi_sa
    alpha = np.full(B, cfg.alpha)
    if cfg.step_cap:
        alpha = np.minimum(cfg.alpha, 1.0 / np.maximum((val * val).sum(axis=1), 1e-12))
    if active is not None:
        alpha = np.where(active, alpha, 0.0)
    if traces is None or cfg.lam == 0.0:  # one-step: only the taken action's active features move
        for k in range(idx.shape[1]):
            upd = (alpha * val[:, k])[:, None, None] * delta  # (B, P, d)
            theta[b, pol, a, idx[:, k:k + 1]] += upd
        if traces is not None:
            traces[...] = 0.0
    else:
        if cut is not None:
            traces *= ~np.asarray(cut, bool)[:, :, None, None]
        P = pol.shape[1]
        rb, rk = np.nonzero(val)  # the real entries only: a padding entry (index 0, value 0) must not write e[a, 0]
        traces[rb[:, None], np.arange(P)[None, :], a[rb, :1], idx[rb, rk][:, None]] = val[rb, rk][:, None]
        for p in range(P):  # a view of the target column when every agent updates the same policy
            same = (pol[:, p] == pol[0, p]).all()
            view = theta[:, pol[0, p]] if same else theta[np.arange(B), pol[:, p]]
            view += (alpha[:, None, None, None] * traces[:, p, :, :, None]) * delta[:, p, None, None, :]
            if not same:
                theta[np.arange(B), pol[:, p]] = view
        keep = cfg.gamma * cfg.lam * (~np.asarray(terminal, bool))
        if active is not None:
            keep = np.where(active[:, None], keep, 1.0)
        traces *= keep[:, :, None, None]
    worst = float(np.abs(delta).max()) if delta.size else 0.0
    if not worst <= cfg.max_abs_value:
        raise DivergenceError(f"successor features diverged: max |δ| = {worst!r} > {cfg.max_abs_value:g}")


def _value(theta: np.ndarray, pol: np.ndarray, a: np.ndarray, idx: np.ndarray, val: np.ndarray) -> np.ndarray:
    """ψ_p(s, a_p) (B, P, d) of policies ``pol`` (B, P) at actions ``a`` (B, P) or (B, 1), from active features."""
    B, P = pol.shape
    a = np.broadcast_to(a, (B, P))
    g = theta[np.arange(B)[:, None, None], pol[:, :, None], a[:, :, None], idx[:, None, :]]  # (B, P, k, d)
    return np.einsum("bk,bpkd->bpd", val, g)


class RewardModel:
    """w_target per agent, fitted online to r = φ · w (SFQL's reward regression).

    ``rule``: "lstsq" (ridge least squares over every transition so far: exact once the
    observed φ span the task's features; unobserved features stay 0), "sgd" (the paper's
    w ← w + α_w (r − φ·w) φ) or "oracle" (``w0`` given and never changed).
    """

    def __init__(self, n_agents: int, d: int, rule: str = "lstsq", ridge: float = 1e-3, alpha_w: float = 0.1,
                 w0=None):
        if rule not in W_RULES:
            raise ValueError(f"w_rule must be one of {W_RULES}, got {rule!r}")
        if rule == "oracle" and w0 is None:
            raise ValueError("w_rule 'oracle' needs the task's w")
        self.rule, self.alpha_w = rule, float(alpha_w)
        self.w = np.zeros((n_agents, d)) if w0 is None else np.array(np.broadcast_to(w0, (n_agents, d)), float)
        self.G = np.broadcast_to(ridge * np.eye(d), (n_agents, d, d)).copy()
        self.h = np.zeros((n_agents, d))

    def update(self, phi_r: np.ndarray, r: np.ndarray, active: np.ndarray | None = None) -> None:
        m = np.ones(len(r), bool) if active is None else np.asarray(active, bool)
        if self.rule == "oracle" or not m.any():
            return
        x, y = phi_r[m], np.asarray(r, float)[m]
        if self.rule == "sgd":
            self.w[m] += self.alpha_w * (y - np.einsum("bd,bd->b", x, self.w[m]))[:, None] * x
            return
        self.G[m] += x[:, :, None] * x[:, None, :]
        self.h[m] += x * y[:, None]
        self.w[m] = np.linalg.solve(self.G[m], self.h[m][:, :, None])[:, :, 0]


@dataclass
class SuccessorFeatures:
    """A stored set of J policies' successor features (one agent), the unit saved to disk.

    ``theta`` (J, A, F, d): ψ_j(s, a) = theta[j, a]ᵀ φ_state(s); ``w`` (J, d) the reward
    weights of the task each policy was learned on (π_j is greedy w.r.t. ψ_j·w_j);
    ``terminal_feature`` (J,) the reward-feature index whose firing ends policy j's episodes
    (−1: none); ``names`` (J,) task names; ``feature_names`` (d,) :attr:`agents.sf.reward_features.RewardFeatures.names`;
    ``fingerprint`` the state features' :attr:`agents.features.FeatureSpec.fingerprint`.
    """

    theta: np.ndarray
    w: np.ndarray
    terminal_feature: np.ndarray
    names: list
    feature_names: list
    fingerprint: str = ""
    gamma: float = 0.9

    @property
    def n_policies(self) -> int:
        return len(self.theta)

    def problem(self) -> str | None:
        """Why these arrays are not a usable set, or None."""
        t, w, tf = self.theta, self.w, self.terminal_feature
        if t.dtype != np.float64 or t.ndim != 4:
            return f"theta must be float64 (J, A, F, d), got dtype {t.dtype} shape {t.shape}"
        J, A, F, d = t.shape
        if A < 1 or F < 1 or d < 1:
            return f"theta has an empty axis: shape {t.shape}"
        if w.dtype != np.float64 or w.shape != (J, d):
            return f"w must be float64 ({J}, {d}), got dtype {w.dtype} shape {w.shape}"
        if tf.dtype.kind not in "iu" or tf.shape != (J,) or ((tf < -1) | (tf >= d)).any():
            return f"terminal_feature must be {J} integers in [-1, {d}), got dtype {tf.dtype} shape {tf.shape}"
        if len(self.names) != J or len(self.feature_names) != d:
            return f"need {J} policy names and {d} feature names, got {len(self.names)} and {len(self.feature_names)}"
        if not (np.isfinite(t).all() and np.isfinite(w).all()):
            return "theta or w contain non-finite values"
        if not 0.0 <= self.gamma <= 1.0:
            return f"gamma must lie in [0, 1], got {self.gamma}"
        return None


class SFQLAgent:
    """B independent SFQL agents on one target task, with their sources (Algorithm 3, batched).

    Parameters
    ----------
    sources : list of SuccessorFeatures, or None
        One set per agent (or one set for all); all with the same J_s, A, F, d.  None or
        empty: no sources (SF Q-learning from scratch).
    n_agents, n_actions, n_features, d : int
    target_terminal : int
        The reward-feature index of the target's goal (saved with the learned set).
    cfg : SFConfig
    w0 : (d,) or (B, d), optional
        The target's true w, for ``cfg.w_rule == "oracle"``.

    ``theta`` (B, J, A, F, d) holds the sources (0..J−2) and the target's own ψ (J−1).
    """

    def __init__(self, sources, n_agents: int, n_actions: int, n_features: int, d: int, target_terminal: int,
                 cfg: SFConfig = SFConfig(), w0=None):
        self.cfg, self.B, self.A, self.F, self.d = cfg, int(n_agents), int(n_actions), int(n_features), int(d)
        src = [] if sources is None else (list(sources) if isinstance(sources, (list, tuple)) else [sources])
        if len(src) == 1 and self.B > 1:
            src = src * self.B
        if src and len(src) != self.B:
            raise ValueError(f"need one source set per agent ({self.B}) or one for all, got {len(src)}")
        Js = src[0].n_policies if src else 0
        for s in src:
            if s.theta.shape != (Js, self.A, self.F, self.d):
                raise ValueError(f"source set has theta {s.theta.shape}; expected {(Js, self.A, self.F, self.d)}")
        self.J = Js + 1
        self.theta = np.zeros((self.B, self.J, self.A, self.F, self.d))
        self.w_src = np.zeros((self.B, Js, self.d))
        self.term_src = np.full((self.B, Js), -1, np.int64)
        for b, s in enumerate(src):
            self.theta[b, :Js] = s.theta
            self.w_src[b], self.term_src[b] = s.w, s.terminal_feature
            if cfg.target_init == "copy_last" and Js:
                self.theta[b, -1] = s.theta[-1]
        self.source_names = list(src[0].names) if src else []
        self.target_terminal = int(target_terminal)
        self.reward = RewardModel(self.B, self.d, cfg.w_rule, cfg.ridge, cfg.alpha_w, w0)
        self.traces = np.zeros((self.B, 1, self.A, self.F)) if cfg.lam > 0 else None
        self._one_step = dataclasses.replace(cfg, lam=0.0)  # source refinement: one-step (Algorithm 3)
        self._row_cache: list = []
        self.source_updates = np.zeros(self.B, np.int64)  # SFQL-proper refinements of a source, per agent
        self.gpi_source_steps = np.zeros(self.B, np.int64)  # steps at which a source won the GPI max at s

    @property
    def w(self) -> np.ndarray:
        return self.reward.w

    def _rows(self, phi: np.ndarray):
        """:func:`active_rows` of ``phi``, remembered for the last two feature matrices seen (s and s′)."""
        for i, (p, copy, rows) in enumerate(self._row_cache):
            if p is phi and np.array_equal(copy, phi):
                return rows
        rows = active_rows(phi)
        self._row_cache = [(phi, np.array(phi), rows), *self._row_cache[:1]]
        return rows

    def q_all(self, phi: np.ndarray) -> np.ndarray:
        """Q_j(s, a) = ψ_j(s, a) · w_target for every policy: (B, J, A)."""
        return np.einsum("bjad,bd->bja", _psi_at(self.theta, *self._rows(np.asarray(phi))), self.w)

    def q(self, phi: np.ndarray) -> np.ndarray:
        """The GPI action values max_j ψ_j(s, a)·w (B, A) (Theorem 1).

        The per-policy values are remembered for the :meth:`update` of the same ``phi``
        (the acting-time values: c and the trace cut of Algorithm 3 are decided there).
        """
        q = self.q_all(phi)
        self._acting = (phi, np.array(phi), q)
        return q.max(axis=1)

    def effective_weights(self, rows=None) -> np.ndarray:
        """W_j = Θ_j · w_target (n, J, A, F): Q_j(s, a) = W_j[a] · φ_state(s), linear like the Q-learners'."""
        rows = slice(None) if rows is None else rows
        return np.einsum("bjafd,bd->bjaf", self.theta[rows], self.w[rows])

    def reset_traces(self, mask=None) -> None:
        if self.traces is not None:
            self.traces[slice(None) if mask is None else np.asarray(mask, bool)] = 0.0

    def update(self, phi, actions, cumulant, reward, phi_next, done, active=None) -> None:
        """One SFQL step on a target transition (w first, then the target's ψ, then — "sfql" — the chosen source)."""
        cfg, B, J = self.cfg, self.B, self.J
        a = np.asarray(actions)
        done = np.asarray(done, bool).reshape(B)
        acting = getattr(self, "_acting", None)
        if acting is not None and acting[0] is phi and np.array_equal(acting[1], phi):
            q_s = acting[2]  # the values the action was chosen on
        else:
            q_s = self.q_all(phi)
        self._acting = None
        self.reward.update(cumulant, reward, active)
        q_n = self.q_all(phi_next)  # (B, J, A) with the new w
        a_next = q_n.max(axis=1).argmax(axis=1)  # the GPI action at s′ (Algorithm 3)
        cut = (a != q_s.max(axis=1).argmax(axis=1))[:, None] if cfg.cut_traces else None
        rows = (self._rows(phi), self._rows(phi_next))
        td_update(self.theta, phi, a, cumulant, phi_next, a_next[:, None], done[:, None], cfg,
                  policies=np.full((B, 1), J - 1), traces=self.traces, cut=cut, active=active, rows=rows)
        if J == 1:
            return
        c = q_s.max(axis=2).argmax(axis=1)  # the policy that wins the GPI max at s
        src = c < J - 1
        if active is not None:
            src &= np.asarray(active, bool)
        self.gpi_source_steps += src
        if cfg.variant != "sfql" or not src.any():
            return
        cc = np.where(src, c, 0)
        w_c = self.w_src[np.arange(B), cc]  # (B, d): π_c is greedy w.r.t. ψ_c · w_c
        q_c = np.einsum("bad,bd->ba", _psi_at(self.theta, *rows[1])[np.arange(B), cc], w_c)
        term_f = self.term_src[np.arange(B), cc]
        term_c = np.where(term_f >= 0, np.asarray(cumulant)[np.arange(B), np.maximum(term_f, 0)] > 0.5, False)
        td_update(self.theta, phi, a, cumulant, phi_next, q_c.argmax(axis=1)[:, None], term_c[:, None], self._one_step,
                  policies=cc[:, None], active=src, rows=rows)
        self.source_updates += src

    def check_finite(self) -> None:
        if not (np.isfinite(self.theta).all() and np.isfinite(self.w).all()):
            raise DivergenceError("successor features or w became non-finite")

    def learned_set(self, b: int, target_name: str, feature_names, fingerprint: str = "") -> SuccessorFeatures:
        """Agent b's sources (refined, for "sfql") plus its target, as a set for the next task or for a file."""
        return SuccessorFeatures(self.theta[b].copy(), np.concatenate([self.w_src[b], self.w[b][None]]),
                                 np.append(self.term_src[b], self.target_terminal), [*self.source_names, target_name],
                                 list(feature_names), fingerprint, self.cfg.gamma)
