"""The four-room task sequence (Barreto et al. 2017, Section 5): every arm on the same tasks, budget and seeds.

One trial draws a sequence of ``tasks`` task weights w (w_k ~ U[−1, 1] per object class, +1 at
the goal: the paper's and the reference implementation's draw), from ``(seed, trial)``, so every
arm sees the same tasks.  Each task lasts ``transitions`` environment steps (episodes of at most
``episode_cap`` steps, cut at the budget); the measure is the reward collected per task (the sum
of r over its transitions, the reference's per-task return and the quantity of Barreto's Fig. 2).

Settings (:class:`FourRoomConfig`): the reference implementation's ``configs/gridworld.cfg``
(20 tasks × 20,000 transitions, γ = 0.95, ε = 0.15, episode cap 200, learning rate 0.5) at the
bench's default of 10 trials (the reference runs 20).  The learners are linear in
:class:`evobot_sim.fourroom.features.StateFeatures` (a deviation from the reference's table;
docs/deviations.md).

The steps run compiled (:mod:`evobot_sim.fourroom.fast_learn`: the numbers of
:func:`agents.episodes.learn`, ``engine="python"``, which the tabular features always use).

A job is one arm on a block of trials learned as one batch (B = trials in the block); its
generator is seeded by ``(seed, arm id, first trial)``, so results do not depend on how many
workers run the jobs (:mod:`evobot_sim.runner`).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, replace

import numpy as np

from agents.episodes import learn
from agents.qlearning import QLambdaConfig, make_learner
from agents.sf import SFConfig, SFQLAgent
from agents.sf.learner import SFLearner
from agents.som import GSOMConfig, KnowledgeBase
from agents.som.retentive import GrowthRule
from arena.grid_layout import load_grid
from evobot_sim.fourroom.arms import ARMS, KB_RULE, SF_ARMS, WinnerCounter, make_strategy
from evobot_sim.fourroom.fast_learn import compilable, learn_compiled
from evobot_sim.fourroom.features import StateFeatures, TabularStateFeatures, draw_tasks
from evobot_sim.fourroom.task_env import FourRoomTaskEnv
from evobot_sim.fourroom.world import FourRoomWorld
from evobot_sim.errors import InputError
from evobot_sim.runner import Job, report_progress, run_jobs

__all__ = ["FourRoomConfig", "SMALL", "FULL", "task_weights", "check_size", "run_arm", "run_study", "scaled",
           "golden_config"]


@dataclass(frozen=True)
class FourRoomConfig:
    """Every setting of the four-room study (defaults: the reference scale, 10 trials)."""

    layout: str = "fourroom"
    trials: int = 10
    tasks: int = 20
    transitions: int = 20_000  # per task (reference: n_samples)
    episode_cap: int = 200  # reference: T
    gamma: float = 0.95
    alpha: float = 0.5  # Q-learning and ψ learning rate (reference: learning_rate)
    epsilon: float = 0.15
    # SFQL's reward model: the reference's gradient rule w ← w + α_w (r − φ·w) φ from w ~ U[−w_init, w_init]
    # ("lstsq" starts every task at w = 0 and then never seeks the goal until it is hit by chance: see
    # docs/results_fourroom.md, "Why SFQL first lost")
    w_rule: str = "sgd"
    alpha_w: float = 0.5
    w_init: float = 0.01
    threshold: float = 0.8  # similarity-gated advice's cosine gate
    rho: float = 0.95  # the retentive growth rule's vigilance
    kb_iterations: int = 1000  # N_iter of the knowledge base's GSOM (Algorithm 1)
    features: str = "linear"  # "linear" (StateFeatures) or "tabular" (the reference's table, TabularStateFeatures)
    max_states: int = 60_000  # capacity of the tabular numbering
    # how the steps are computed, not a setting of the experiment: "compiled" (evobot_sim.fourroom.fast_learn,
    # the reference's numbers; the tabular features fall back to the reference) or "python" (agents.episodes.learn)
    engine: str = "compiled"
    trials_per_job: int = 10
    seed: int = 0
    arms: tuple = ARMS

    def __post_init__(self) -> None:
        for name in ("trials", "tasks", "transitions", "episode_cap", "kb_iterations", "trials_per_job"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)}")
        if self.engine not in ("compiled", "python"):
            raise ValueError(f"engine must be 'compiled' or 'python', got {self.engine!r}")
        if self.features not in ("linear", "tabular"):
            raise ValueError(f"features must be 'linear' or 'tabular', got {self.features!r}")
        unknown = [a for a in self.arms if a not in ARMS]
        if unknown:
            raise ValueError(f"unknown arm {unknown[0]!r} (one of {', '.join(ARMS)})")


SMALL = dict(trials=4, tasks=5, transitions=1_200, trials_per_job=4, kb_iterations=200)
FULL = dict(trials=10, tasks=20, transitions=20_000, trials_per_job=10)


def task_weights(cfg: FourRoomConfig, n_classes: int, trials) -> np.ndarray:
    """w (len(trials), tasks, K + 1) of the given trials: trial i's sequence from ``(seed, i)``."""
    return np.stack([draw_tasks(np.random.default_rng([cfg.seed, 1, int(i)]), cfg.tasks, n_classes) for i in trials])


def _q_config(cfg: FourRoomConfig) -> QLambdaConfig:
    # one-step Q-learning (λ = 0), zero initial weights (the reference: U[−0.01, 0.01]); the dense engine
    # for the linear features, the deferred (sparse) one for the large tabular F
    return QLambdaConfig(alpha=cfg.alpha, gamma=cfg.gamma, lam=0.0, init="zeros",
                         engine="dense" if cfg.features == "linear" else "deferred")


def _sf_config(cfg: FourRoomConfig, arm: str) -> SFConfig:
    return SFConfig(alpha=cfg.alpha, gamma=cfg.gamma, lam=0.0, variant="gpi" if arm == "gpi_frozen" else "sfql",
                    w_rule="oracle" if arm == "sfql_oracle_w" else cfg.w_rule, alpha_w=cfg.alpha_w)


def _owners(kb: KnowledgeBase, stored: np.ndarray) -> np.ndarray:
    """For each node, the stored task whose weights are most cosine-similar to it (the task it stands for)."""
    X = stored / np.maximum(np.linalg.norm(stored, axis=1, keepdims=True), 1e-300)
    N = kb.nodes / np.maximum(kb.node_norms[:, None], 1e-300)
    return (N @ X.T).argmax(axis=1)


def check_size(cfg: FourRoomConfig, arm: str, B: int, A: int, F: int, d: int) -> None:
    """A request whose learner cannot fit in memory is a bad request: :class:`InputError`, one line naming the sizes.

    SF arms hold Θ (B, J, A, F, d) for up to J = ``tasks`` policies (and the compiled loop a
    copy); Q-learning arms W, traces and a buffer of (B, A, F) each.
    """
    sf = arm in SF_ARMS
    need = B * A * F * 8 * ((cfg.tasks * d * 2) if sf else 3)
    have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > have / 2:
        what = f"{B} agents x {cfg.tasks} policies x {A} actions x {F} features x {d}" if sf else \
            f"{B} agents x {A} actions x {F} features"
        raise InputError(f"arm {arm!r} with features={cfg.features!r}: {F} state features need {need / 1e9:.1f} GB "
                         f"({what}), more than half of this machine's {have / 1e9:.1f} GB; lower max_states, "
                         f"tasks or trials_per_job")


def run_arm(cfg: dict, arm: str, trials: list[int]) -> dict:
    """One arm on ``trials`` (one batch): reward per task (B, tasks), advice statistics, and for SF arms ψ's growth."""
    cfg = FourRoomConfig(**{**cfg, "arms": tuple(cfg.get("arms", ARMS))})
    world = FourRoomWorld(load_grid(cfg.layout))
    feats = StateFeatures(world) if cfg.features == "linear" else TabularStateFeatures(world, cfg.max_states)
    B, T, F, d = len(trials), cfg.tasks, feats.n_features, world.d
    check_size(cfg, arm, B, world.n_actions, F, d)
    w_all = task_weights(cfg, world.n_classes, trials)  # (B, T, d)
    rng = np.random.default_rng([cfg.seed, 2, ARMS.index(arm), int(trials[0])])
    reward = np.zeros((B, T))
    episodes = np.zeros((B, T), np.int64)
    goals = np.zeros((B, T), np.int64)
    advised = np.zeros((B, T), np.int64)
    nearest_share = np.full((B, T), np.nan)  # advised steps whose winner stands for the most w-similar earlier task
    gpi_source = np.zeros((B, T))
    kbs = None
    if arm in KB_RULE:
        rule = GrowthRule(KB_RULE[arm], cfg.rho)
        gsom = GSOMConfig(n_iter=cfg.kb_iterations, engine="coef_compiled" if cfg.engine == "compiled" else "auto")
        kbs = [KnowledgeBase(world.n_actions, F, config=gsom,
                             seed=int(np.random.default_rng([cfg.seed, 3, int(i)]).integers(2**62)), rule=rule)
               for i in trials]
    stored: list[list[np.ndarray]] = [[] for _ in range(B)]
    sources, w_prev = None, None
    for t in range(T):
        env = FourRoomTaskEnv(world, w_all[:, t], B, feats)
        if arm in SF_ARMS:
            w_start = rng.uniform(-cfg.w_init, cfg.w_init, size=(B, d))  # the reference's fit_w initialisation
            if arm == "sfql_carry_w" and w_prev is not None:
                w_start = w_prev
            agent = SFQLAgent(sources, B, world.n_actions, F, d, target_terminal=d - 1, cfg=_sf_config(cfg, arm),
                              w0=w_all[:, t] if arm == "sfql_oracle_w" else (w_start if cfg.w_rule == "sgd" else None))
            learner = SFLearner(agent, env)
        else:
            learner = make_learner(B, 1, world.n_actions, F, _q_config(cfg), rng)
        strategy = make_strategy(arm, cfg.epsilon, kbs, stored, cfg.threshold, cfg.gamma)
        if cfg.engine == "compiled" and compilable(env, learner, strategy) is None:
            log = learn_compiled(env, learner, 0, strategy, cfg.transitions, rng, cfg.episode_cap, cfg.transitions)
        else:
            log = learn(env, learner, 0, strategy, n_episodes=cfg.transitions, rng=rng, max_steps=cfg.episode_cap,
                        step_budget=cfg.transitions)
        report_progress(1)
        reward[:, t] = log.returns.sum(axis=1)
        episodes[:, t] = (log.steps > 0).sum(axis=1)
        goals[:, t] = log.reached.sum(axis=1)
        advised[:, t] = log.advice.sum(axis=1)
        if isinstance(strategy, WinnerCounter) and t > 0:
            for b in range(B):
                own = _owners(kbs[b], np.stack(stored[b]).reshape(len(stored[b]), -1))
                sim = w_all[b, :t] @ w_all[b, t] / (np.linalg.norm(w_all[b, :t], axis=1) * np.linalg.norm(w_all[b, t]))
                c = strategy.counts[b, :len(own)]
                if c.sum():
                    nearest_share[b, t] = c[own == sim.argmax()].sum() / c.sum()
        if arm in SF_ARMS:
            agent.check_finite()
            w_prev = agent.w.copy()
            gpi_source[:, t] = agent.gpi_source_steps / cfg.transitions
            sources = [agent.learned_set(b, f"task{t}", [f"class{k}" for k in range(world.n_classes)] + ["goal"])
                       for b in range(B)]
        else:
            W = learner.weights(0)  # (B, A, F)
            for b in range(B):
                stored[b].append(W[b].copy())
                if kbs is not None:
                    kbs[b].add_task(W[b])
    out = dict(arm=arm, reward=reward, episodes=episodes, goals=goals, advised=advised, nearest_share=nearest_share,
               gpi_source_share=gpi_source, w=w_all, trials=np.asarray(trials))
    if kbs is not None:
        out["kb_nodes"] = np.array([len(kb.nodes) for kb in kbs])
    return out


#: relative cost of an arm's job: the paper's growth rule retrains a growing knowledge base after every task
_COST = {**{a: 3 for a, rule in KB_RULE.items() if rule == "paper"}, **{a: 2 for a in (*SF_ARMS, "som_advice_retentive")}}


def run_study(cfg: FourRoomConfig, folder=None, workers: int = 2, progress: bool = True) -> dict:
    """Every arm of ``cfg`` on every trial; returns {arm: merged result} with trials in order."""
    base = asdict(cfg)
    base["arms"] = list(cfg.arms)
    blocks = [list(range(s, min(s + cfg.trials_per_job, cfg.trials))) for s in range(0, cfg.trials, cfg.trials_per_job)]
    jobs, index = [], []
    # the longest jobs first (the runner's advice: two workers then finish together); the order changes no result
    for arm in sorted(cfg.arms, key=lambda a: -_COST.get(a, 1)):
        for blk in blocks:
            jobs.append(Job(run_arm, {"cfg": base, "arm": arm, "trials": blk}, units=cfg.tasks))
            index.append(arm)
    results = run_jobs(jobs, folder, workers=workers, progress=progress, desc="fourroom arms", unit="tasks")
    merged = {}
    for arm in cfg.arms:
        parts = [r for r, a in zip(results, index) if a == arm]
        merged[arm] = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if isinstance(parts[0][k], np.ndarray)}
    return merged


def scaled(full: bool, **overrides) -> FourRoomConfig:
    """The small default or the reference scale (``full``), with ``overrides``."""
    return replace(FourRoomConfig(**(FULL if full else SMALL)), **{k: v for k, v in overrides.items() if v is not None})


def golden_config() -> dict:
    """The tiny seeded run pinned in ``tests/golden/fourroom_rewards.csv`` (every arm, 2 trials x 3 tasks x 300 steps)."""
    cfg = FourRoomConfig(trials=2, tasks=3, transitions=300, trials_per_job=2, kb_iterations=50)
    return {**asdict(cfg), "arms": list(cfg.arms)}
