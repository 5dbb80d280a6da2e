"""The robot transfer study of Section 4.2, readable in one sitting.

1. **Exploration.** The EvoBot drives with random actions (ε = 1) for ``explore_s``
   simulated seconds at 3 Hz (paper: 1 h).  The adaptive clustering of Section 3.3 runs on
   the 3 environment bits and discovers the source tasks (S1–S3) by itself; the value
   function of every discovered task is learned in parallel, off-policy, from that one
   stream (linear Q(λ) on the features of the EKF estimate: the paper's 803 by default).  A discovered pattern's
   reward is the paper's: +100 where its stimuli are present, −100 close to an obstacle
   (or held by the gating), −10 otherwise.
2. **Knowledge base.** The learned weights are stored with Algorithm 1 and saved
   (``knowledge_base.npz``).  ``kb_in`` reuses a saved knowledge base (continual learning
   across studies): the new source tasks are added to it.
3. **Targets.** T1, T2, T3 are learned one after another, each from scratch, with SOM
   advice and with ε-greedy exploration (ε = 0.7), ``runs`` runs of ``run_s`` simulated
   seconds each — plus the greedy control (ε = 0: with weights initialised uniform in
   [0, 1) the initial estimates are optimistic, so a greedy learner explores on its own).
   Reaching the goal gives +100 and the robot is re-placed at a random free
   pose (the same rule for both strategies); the run goes on until its time is up.  The
   measure is the paper's: the sum of rewards over the run.  Both readings of Algorithm 2's
   last line are run side by side: ``som_advice`` keeps the source knowledge base fixed;
   ``som_advice_kb_update`` adds each learned target to its run's knowledge base, so later
   targets can use earlier ones.  Optional controls (not in the default list):
   ``epsilon_greedy_zero`` and ``som_advice_zero`` learn from zero-initialised weights
   (``QLambdaConfig(init="zeros")``), so no optimism of the uniform [0, 1) start helps them.
   (An all-zero target has cosine 0 to every node, so until ``som_advice_zero``'s weights
   move, the winner is node 0 — with ``winner="episode"`` for its whole first episode.)

Representation (``RobotStudyConfig.representation``, issue 8): the state features every
learner uses — "bins" (default, the paper's 803), "tiles" (conjunctive tile coding, 7,747)
or "tabular" (2,592 cells); see :mod:`evobot_sim.envs.evobot`.  The agent code is the same;
the knowledge base stores whatever weight vector the representation gives, and its file's
feature fingerprint says which (``kb_in`` is checked against it).

Every run builds its own PyBullet world (a fresh :class:`~evobot_sim.envs.evobot.EvoBotEnv`
per exploration and per target of a run, closed afterwards), so nothing carries from one
run to the next in a worker and results do not depend on how jobs fall on workers.

Jobs (exploration; then one per strategy × run) run on the cached process pool.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.clustering import AdaptiveClustering
from agents.episodes import learn
from agents.features import ROBOT_REPRESENTATIONS, FeatureSpec
from agents.exploration import EpsilonGreedy, SOMAdvice
from agents.gsom import GSOMConfig
from agents.knowledge_base import KnowledgeBase
from agents.qlearning import QLambdaConfig, make_learner

from evobot_sim.robot.drive import N_ACTIONS
from evobot_sim.runner import Job, run_jobs

__all__ = ["RobotStudyConfig", "run_robot_study"]

# som_advice_kb_update: SOM advice whose knowledge base also receives each target it learned
# (Algorithm 2's last line), so T2 and T3 can use T1 (and T2); greedy: ε = 0 (issue 6);
# *_zero: zero-initialised weights.  Append only: the rng seeds use STRATEGIES.index.
STRATEGIES = ("epsilon_greedy", "som_advice", "som_advice_kb_update", "greedy",
              "epsilon_greedy_zero", "som_advice_zero")
DEFAULT_STRATEGIES = STRATEGIES[:4]
ADVISED = ("som_advice", "som_advice_kb_update", "som_advice_zero")
ZERO_INIT = ("epsilon_greedy_zero", "som_advice_zero")


@dataclass(frozen=True)
class RobotStudyConfig:
    """Everything the robot study depends on; defaults are the paper's scale."""

    arena: str = "evobot"
    seed: int = 0
    explore_s: float = 3600.0  # paper: 1 h of random exploration
    targets: tuple[str, ...] = ("T1", "T2", "T3")
    runs: int = 10
    run_s: float = 300.0  # paper: 300 s per run
    epsilon: float = 0.7  # paper, both strategies
    strategies: tuple[str, ...] = DEFAULT_STRATEGIES
    winner: str = "episode"
    physics: str = "default"  # "fast": 10 solver iterations (bounded drift, tests/test_world.py)
    localization: str = "tracked"  # fitted profiles (issue 7): "tracked" (position fixes) or "evobot" (drifts)
    control_hz: float = 3.0
    representation: str = "bins"  # "bins" (paper), "tiles" or "tabular" (issue 8)
    # issue 8's checks, run after the exploration: frozen greedy source policies vs random
    # weights (source_check.py) and the share of poses that count as "close" (arena_check.py)
    source_starts: int = 20
    source_horizon_s: float = 60.0
    arena_poses: int = 5000
    # engine "dense": the one "auto" picks for the 803 bins anyway (same numbers); for the larger tile and
    # tabular vectors Watkins' cuts after most exploratory steps make the deferred engine flush every weight
    # of the task anyway, 2-3x slower than dense here (evobot-sim bench env --representation ...)
    qlambda: QLambdaConfig = field(default_factory=lambda: QLambdaConfig(cut_traces=True, engine="dense"))
    gsom: GSOMConfig = field(default_factory=GSOMConfig)

    def __post_init__(self) -> None:
        if self.representation not in ROBOT_REPRESENTATIONS:
            raise ValueError(f"representation must be one of {ROBOT_REPRESENTATIONS}, got {self.representation!r}")
        bad = [s for s in self.strategies if s not in STRATEGIES]
        if bad:
            raise ValueError(f"unknown strategies {bad} (known: {', '.join(STRATEGIES)})")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "RobotStudyConfig":
        d = dict(d)
        d["qlambda"], d["gsom"] = QLambdaConfig(**d["qlambda"]), GSOMConfig(**d["gsom"])
        d["targets"], d["strategies"] = tuple(d["targets"]), tuple(d["strategies"])
        return cls(**d)

    def steps(self, seconds: float) -> int:
        return int(round(seconds * self.control_hz))


def _env(c: RobotStudyConfig, task: str | None, steps: int):
    from evobot_sim.envs.evobot import EvoBotEnv

    return EvoBotEnv(arena=c.arena, task=task, tasks=(), max_episode_steps=steps + 1, terminate_on_goal=task is not None,
                     physics=c.physics, control_hz=c.control_hz, localization_profile=c.localization,
                     representation=c.representation)


def _pattern_rewards(bits: np.ndarray, bad: bool, patterns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rewards (T,) and goal flags of every discovered pattern at the state reached."""
    reached = (bits[None, :] >= patterns).all(axis=1) if len(patterns) else np.zeros(0, bool)
    return np.where(reached, 100.0, -100.0 if bad else -10.0), reached


def _explore_job(cfg: dict) -> dict:
    """Step 1: random driving, online clustering, all discovered tasks learned in parallel."""
    c = RobotStudyConfig.from_dict(cfg)
    n = c.steps(c.explore_s)
    env = _env(c, None, n)
    rng = np.random.default_rng([c.seed, 1])
    _, info = env.reset(seed=int(rng.integers(2**31)))
    clusters = AdaptiveClustering(len(info["env_bits"]))
    clusters.observe(info["env_bits"])
    F, A = env.feature_spec.n_features, env.action_space.n
    learner = make_learner(1, 0, A, F, c.qlambda, rng)
    patterns = np.zeros((0, len(info["env_bits"])))
    seen_at = []  # (x, y, task index) where a task's pattern was present, for the map
    phi = info["features"][None]
    for _ in range(n):
        a = rng.integers(0, A, size=1)
        _, _, _, _, info = env.step(int(a[0]))
        _, is_new = clusters.observe(info["env_bits"])
        if is_new:
            tasks = clusters.tasks()
            if len(tasks) > len(patterns):  # a new non-background pattern: a new task to learn
                patterns = np.array([t.pattern for t in tasks], dtype=float)
                learner.add_tasks(len(patterns) - learner.T)
        phi_next = info["features"][None]
        if learner.T:
            r, reached = _pattern_rewards(info["env_bits"], info["close"] or info["held"], patterns)
            learner.update(phi, a, r[None], phi_next, reached[None])
            for k in np.flatnonzero(reached):
                seen_at.append((*info["pose"][:2], k))
        phi = phi_next
    env.close()
    learner.check_finite()
    W = learner.W[0].reshape(learner.T, A * F)  # (0, A·F) when no task was discovered
    return {"weights": W, "patterns": patterns, "seen_at": np.array(seen_at).reshape(-1, 3),
            "n_clusters": clusters.n_clusters, "steps": n}


class _RobotTask:
    """One EvoBot env as the task environment of :func:`agents.episodes.learn` (one agent, one task)."""

    n_agents, n_actions = 1, 5

    def __init__(self, env, seed: int):
        self.env, self._seed, self._info = env, seed, None
        self.rewards: list[float] = []  # every step's reward, in order (the budget windows of issue 8)

    def reset(self, rng, mask):
        _, self._info = self.env.reset(seed=self._seed)
        self._seed = None  # later re-placements continue the env's own seeded stream

    def features(self):
        return self._info["features"][None]

    def step(self, actions):
        _, r, term, _, self._info = self.env.step(int(actions[0]))
        self.rewards.append(r)
        return np.array([[r]]), np.array([[term]])


def _target_job(cfg: dict, strategy: str, run: int, kb_path: str, kb_sha: str) -> dict:
    """Step 3 for one strategy and run: T1..T3 in order, each from scratch."""
    c = RobotStudyConfig.from_dict(cfg)
    kb = KnowledgeBase.load(kb_path)  # kb_sha (in the job key) pins its content
    n = c.steps(c.run_s)
    rng = np.random.default_rng([c.seed, 3, STRATEGIES.index(strategy), run])
    out = {"return": np.zeros(len(c.targets)), "goals": np.zeros(len(c.targets), np.int64),
           "advice_share": np.zeros(len(c.targets)), "winner_cos": np.full(len(c.targets), np.nan),
           "advice_differs_share": np.full(len(c.targets), np.nan), "steps": np.zeros(len(c.targets), np.int64),
           "curve": np.full((len(c.targets), n), np.nan), "rewards": np.full((len(c.targets), n), np.nan),
           "kb_nodes": np.zeros(len(c.targets), np.int64)}
    qcfg = dataclasses.replace(c.qlambda, init="zeros") if strategy in ZERO_INIT else c.qlambda
    for k, target in enumerate(c.targets):
        env = _env(c, target, n)  # a fresh PyBullet world for every target of every run
        learner = make_learner(1, 1, env.action_space.n, env.feature_spec.n_features, qcfg, rng)
        if strategy in ADVISED:
            explore = SOMAdvice(kb, c.epsilon, winner=c.winner)
        else:
            explore = EpsilonGreedy(0.0 if strategy == "greedy" else c.epsilon)
        task = _RobotTask(env, int(rng.integers(2**31)))
        log = learn(task, learner, 0, explore, n, rng, max_steps=n, step_budget=n)
        out["rewards"][k, :len(task.rewards)] = task.rewards
        env.close()
        used = log.steps[0] > 0
        out["return"][k] = log.returns[0, used].sum()
        out["goals"][k] = int(log.reached[0, used].sum())
        out["advice_share"][k] = log.advice[0].sum() / max(1, log.steps[0].sum())
        out["steps"][k] = int(log.steps[0].sum())
        if strategy in ADVISED:
            out["winner_cos"][k] = np.nanmean(log.winner_cos[0, used])
            # advised steps whose action differs from the agent's own greedy one (issue 6)
            out["advice_differs_share"][k] = log.advice_differs[0].sum() / max(1, log.advice[0].sum())
        ends = np.cumsum(log.steps[0, used])  # cumulative return at each episode end, as a step curve
        cum = np.cumsum(log.returns[0, used])
        out["curve"][k] = np.interp(np.arange(1, n + 1), ends, cum, left=np.nan)
        out["kb_nodes"][k] = kb.n_nodes
        if strategy == "som_advice_kb_update":
            kb.add_task(learner.weights(0)[0])
        if k == 0 and run == 0:
            out["weights_T1_run0"] = learner.weights(0)[0]
    return out


def _load_kb_in(path, representation: str, size: float, n_env: int) -> KnowledgeBase:
    """A saved knowledge base that fits the study: its fingerprint, action count and feature count."""
    from agents.knowledge_base import KnowledgeBaseError

    known = {FeatureSpec.robot(r, size=size, n_env=n_env).fingerprint: r for r in ROBOT_REPRESENTATIONS}
    spec = FeatureSpec.robot(representation, size=size, n_env=n_env)
    want = spec.fingerprint
    kb = KnowledgeBase.load(path)
    if kb.fingerprint != want:
        held = f"{known[kb.fingerprint]!r} features" if kb.fingerprint in known else "unknown features"
        raise KnowledgeBaseError(f"{path}: feature fingerprint {kb.fingerprint!r} ({held}) does not match the "
                                 f"study's representation {representation!r} ({want!r})")
    if (kb.n_actions, kb.n_features) != (N_ACTIONS, spec.n_features):
        raise KnowledgeBaseError(f"{path}: holds {kb.n_actions} actions x {kb.n_features} features, the study's "
                                 f"{representation!r} representation needs {N_ACTIONS} x {spec.n_features}")
    return kb


def check_goals(layout, names, what: str = "target") -> None:
    """Refuse (naming the layout) a study whose ``names`` are not all goals of ``layout``."""
    from evobot_sim.errors import InputError

    goals = [g.name for g in layout.goals]
    missing = [n for n in names if n not in goals]
    if missing:
        raise InputError(f"{layout.source}: has no goal {missing[0]!r} (the study's {what}s: {', '.join(names)}; "
                         f"the layout's goals: {', '.join(goals) or 'none'})")


def run_robot_study(cfg: RobotStudyConfig, out_dir: str | Path, workers: int = 2, progress: bool = True,
                    kb_in: str | Path | None = None, backend: str = "process") -> dict:
    """Run the study; write the report into ``out_dir``; return the JSON summary."""
    from evobot_sim.studies import report as report_robot

    t0 = time.perf_counter()
    out = Path(out_dir)
    from evobot_sim.robot.world import resolve_layout

    layout = resolve_layout(cfg.arena)  # a bad arena file fails here, before any work
    check_goals(layout, cfg.targets)
    stim = [s.name for s in layout.stimuli]
    spec = FeatureSpec.robot(cfg.representation, size=layout.width, n_env=len(stim))  # = the env's feature_spec
    fingerprint = spec.fingerprint
    base = _load_kb_in(kb_in, cfg.representation, layout.width, len(stim)) if kb_in is not None else None  # ... and a bad KB file
    out.mkdir(parents=True, exist_ok=True)  # only once every input is known to be good
    (explored,) = run_jobs([Job(_explore_job, {"cfg": cfg.to_dict()}, "explore")], out, workers=1,
                           progress=progress, desc="exploration")
    patterns = explored["patterns"]
    names = source_names(layout, patterns)
    W = explored["weights"]
    A, F = 5, spec.n_features  # = W.shape[1] // 5
    kb = base if base is not None else KnowledgeBase(A, F, fingerprint, cfg.gsom, seed=cfg.seed)
    t_kb = time.perf_counter()
    if len(W) and kb.is_empty:
        kb.build(W)  # Algorithm 1 on the source tasks' weights
    else:
        for w in W:  # continual learning: new source tasks join a saved knowledge base
            kb.add_task(w)
    t_kb = time.perf_counter() - t_kb
    kb_path = out / "knowledge_base.npz"
    kb.save(kb_path)
    _save_source_weights(out / "source_weights.npz", W, names, patterns, cfg, fingerprint)
    checks = _checks(cfg, out, layout, W, names, workers, progress)
    kb_sha = hashlib.sha256(kb_path.read_bytes()).hexdigest()[:16]  # jobs are keyed by the KB they use
    jobs = [Job(_target_job, {"cfg": cfg.to_dict(), "strategy": s, "run": r, "kb_path": str(kb_path), "kb_sha": kb_sha},
                f"{s}:{r}") for s in cfg.strategies for r in range(cfg.runs)] if len(W) else []
    results = run_jobs(jobs, out, workers=workers, progress=progress, desc="target runs", backend=backend)
    summary = report_robot.write_report(cfg, out, layout, names, explored, kb, jobs, results)
    summary.update({"representation": cfg.representation, "n_features": spec.n_features,
                    "feature_fingerprint": fingerprint, "wall_time_s": round(time.perf_counter() - t0, 2), "kb_build_s": round(t_kb, 2),
                    "workers": workers, "backend": backend, "kb_in": None if kb_in is None else str(kb_in)})
    summary.update(checks)
    report_robot.write_summary(out, summary)
    return summary


def _save_source_weights(path: Path, W, names, patterns, cfg: RobotStudyConfig, fingerprint: str) -> None:
    """The source tasks' learned weights (not the SOM nodes), for ``evobot-sim source-check --weights``."""
    import io

    from agents.atomic_io import atomic_write_bytes

    buf = io.BytesIO()
    np.savez(buf, weights=np.asarray(W), names=np.array(names, dtype=str), patterns=np.asarray(patterns),
             arena=np.array(cfg.arena), representation=np.array(cfg.representation), fingerprint=np.array(fingerprint))
    atomic_write_bytes(path, buf.getvalue())


def source_names(layout, patterns) -> list[str]:
    """A discovered pattern's name: the stimuli it holds, joined by "+" (e.g. "S1", "S1+S2")."""
    stim = [s.name for s in layout.stimuli]
    return ["+".join(s for s, b in zip(stim, p) if b > 0.5) for p in patterns]


def arena_summary(chk) -> dict:
    """An :class:`~evobot_sim.studies.arena_check.ArenaCheck` for a summary.json: its numbers and printable line, no maps."""
    out = {k: v for k, v in chk.to_dict().items() if k not in ("grid_close", "grid_count")}
    out["line"] = chk.line()
    return out


def check_sources(cfg: RobotStudyConfig, layout, W, names, workers: int, progress: bool, folder) -> dict | None:
    """The source-policy check of the discovered tasks that are goals of the layout (None if there is none)."""
    from evobot_sim.studies.source_check import source_policy_check

    goals = {g.name for g in layout.goals}
    keep = [k for k, n in enumerate(names) if n in goals]  # a combined pattern ("S1+S2") is no goal
    if not keep:
        return None
    return source_policy_check(W[keep], [names[k] for k in keep], arena=cfg.arena, n_starts=cfg.source_starts,
                               horizon_s=cfg.source_horizon_s, seed=cfg.seed,
                               env_kwargs=dict(physics=cfg.physics, control_hz=cfg.control_hz,
                                               localization_profile=cfg.localization,
                                               representation=cfg.representation),
                               workers=workers, progress=progress, folder=folder)


def _checks(cfg: RobotStudyConfig, out: Path, layout, W, names, workers: int, progress: bool) -> dict:
    """Issue 8's arena check and source-policy check, written into the report folder; their summary entries."""
    from evobot_sim.studies.arena_check import close_share, write_arena_report
    from evobot_sim.studies.source_check import write_source_report

    chk = close_share(layout, n_poses=cfg.arena_poses, seed=cfg.seed)
    write_arena_report([chk], out)
    src = check_sources(cfg, layout, W, names, workers, progress, out)
    if src is None:
        return {"arena_check": arena_summary(chk),
                "source_check": {"verdict": "no source task to check", "transfer_evaluable": False}}
    write_source_report(src, out)
    return {"arena_check": arena_summary(chk), "source_check": {k: v for k, v in src.items() if k != "episodes"}}
