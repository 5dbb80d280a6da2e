"""Issue 6: GSOM growth as the paper prints it ("mean") and as the authors ran it ("zero").

Algorithm 1, line 15 (Section 3.1) starts the error entries of newly spawned nodes at
the *mean of the old error vector*; the authors' ``GSOM_add_new.m`` starts them at zero
(:class:`agents.gsom.GSOMConfig` ``new_error``).  Everything else equal — same task
vectors, same knowledge-base seed, so the two rules are a paired control — this study
measures what the rule changes:

1. **Task vectors.**  For every seed and representation (linear one-hot, 4 + 100 + 100
   = 204 features; tabular, 30 × 30 cells, as the 2D study) the paper's 5 tasks
   (task1 … task5, the layout's ``[tasks]`` table order) are learned *in parallel,
   off-policy* by linear Q(λ) from one random-behaviour stream (ε = 1) of ``steps``
   steps restarted at a random position every ``restart_every`` steps — the mechanism of
   Section 3.3 that ``storage`` uses for figure 6.
2. **Online storage** (Algorithm 2, last line; Section 3.1's recycled update): the 5
   vectors are added one by one to a fresh :class:`KnowledgeBase` (Algorithm 1 on
   {nodes} ∪ {w_T}), under each rule, with a node cap ``max_nodes`` (growth blocked
   beyond it, each blocked Eq. 3 trigger counted as a cap hit).  After every addition:
   node count, cap hits, growths, and the best-node cosine (Eq. 1) of every stored task
   against its *original* learned vector (task 1's is the forgetting curve).
3. **Batch control**: Algorithm 1 once on all task vectors (``KnowledgeBase.build``),
   the paper's non-recycled reading; here the growth check sees many inputs at once.
4. **Long sequence**: ``long_tasks`` goal-disc tasks of figure 6 (learned by
   ``storage``'s own job) added one by one under each rule, for ``long_seeds`` seeds:
   does either rule grow without bound, and how often is the cap hit?

Why the online rules barely differ (Section 3.1.1, Eq. 3): with the recycled update the
N nodes are inputs that win themselves (1 − c ≈ 0), so one pass raises E by at most
≈ 2 (one new task, 1 − c ≤ 2) and growth needs ΔE/N > G_T, impossible once N ≥ 7 at
G_T = 0.3 unless the map is disrupted; the rules differ only in the *next* check after a
growth (new entries add (N' − N)·ē to E), so maps are identical unless that check
crosses G_T.  The ``nodes_identical`` counts of the summary say how often they were.

5. **Retentive growth** (issue 17, optional): with ``growth_rule`` ``"vigilance"`` or
   ``"repair"`` (:mod:`agents.gsom_retentive`) steps 2 and 4 are run again, online, with that
   rule under every new-error rule; its rows are labelled ``"<rule> <growth_rule>:<rho>"``
   (table key ``<rep>/online/<rule>/<growth_rule>:<rho>``, long sequence ``<rule>/<growth_rule>:<rho>``)
   and drawn dotted in panels (b)–(d).  The default ``"paper"`` adds nothing: the paper's rows
   and files are as without the option.

Outputs: ``gsom_rules.png``, ``gsom_rules.csv`` (exactly the plotted points),
``gsom_rules_table.csv`` (the results table) and ``gsom_rules.json`` (seed, config,
tables, versions, wall time).  Jobs go through :func:`runner.run_jobs` (cached, 1 or 2
workers give identical results).
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.atomic_io import atomic_write_json
from agents.gsom import GSOMConfig
from agents.gsom_retentive import GrowthRule
from agents.knowledge_base import KnowledgeBase
from agents.qlearning import ParallelQLambda, QLambdaConfig

from evobot_sim import plots
from evobot_sim.errors import InputError
from evobot_sim.paper2d.world import KinematicWorld2D
from evobot_sim.paper2d.nav import GoalNav
from evobot_sim.paper2d.study import Paper2DConfig
from evobot_sim.results import mean_ci95, write_csv, write_figure
from evobot_sim.runner import Job, _load, job_key, run_jobs
from evobot_sim.paper2d.storage import ScalingConfig, learn_from_random_stream
from evobot_sim.paper2d.storage import _learn_job as _learn_discs_job

__all__ = ["PAPER_SIDE", "GSOMRulesConfig", "fig_gsom_rules", "learn_paper_tasks", "store_batch", "store_online"]

RULES = ("mean", "zero")
REPRESENTATIONS = ("onehot", "tabular")
PAPER_SIDE = {"onehot": 8, "tabular": 5}  # Fig. 1 of the paper: 8x8 linear FA, 5x5 tabular
_LABEL = {"onehot": "linear", "tabular": "tabular"}
_LEARN_FIELDS = ("layout", "bins_onehot", "bins_tabular", "steps", "restart_every", "qlambda")
_STORE_FIELDS = ("max_nodes", "batch", "gsom")


@dataclass(frozen=True)
class GSOMRulesConfig:
    """Every hyperparameter of the study (Q(λ) and GSOM as in the 2D study).

    ``seeds`` seeds ``seed, seed+1, …``; the long sequence uses the first ``long_seeds``.
    ``gsom`` is the base Algorithm 1 config; ``new_error`` and ``max_nodes`` are set per rule.
    """

    layout: str = "paper2d"
    seed: int = 0
    seeds: int = 10
    rules: tuple[str, ...] = RULES
    representations: tuple[str, ...] = REPRESENTATIONS
    bins_onehot: int = 100  # 4 + 100 + 100 = 204 features
    bins_tabular: int = 30  # 900 cells (the authors' grid; docs/results_paper2d.md)
    steps: int = 20_000
    restart_every: int = 200
    max_nodes: int = 100  # 10 x 10 (> the paper's 8 x 8); 20 x 20 would cost ~60x more per recycled add
    batch: bool = True
    long_seeds: int = 3
    long_tasks: int = 60
    long_steps: int = 10_000
    goal_radius: float = 3.0
    qlambda: QLambdaConfig = field(default_factory=lambda: QLambdaConfig(cut_traces=True))
    gsom: GSOMConfig = field(default_factory=GSOMConfig)
    # issue 17: a growth rule (agents.gsom_retentive) stored online beside the paper's, under
    # every new-error rule ("paper" = none: the paper's rows and numbers are the same either way)
    growth_rule: str = "paper"
    rho: float = 0.95

    def __post_init__(self) -> None:
        try:
            GrowthRule(self.growth_rule, self.rho)
        except ValueError as exc:
            raise InputError(f"gsom-rules: {exc}") from None
        if not set(self.rules) <= set(RULES) or not self.rules:
            raise InputError(f"rules must be among {RULES}, got {self.rules}")
        if not set(self.representations) <= set(REPRESENTATIONS) or not self.representations:
            raise InputError(f"representations must be among {REPRESENTATIONS}, got {self.representations}")
        ints = {"seeds": 1, "steps": 1, "restart_every": 1, "long_seeds": 0, "long_tasks": 1, "long_steps": 1,
                "bins_onehot": 1, "bins_tabular": 1, "seed": 0}
        for name, low in ints.items():
            v = getattr(self, name)
            if not isinstance(v, int) or v < low:
                raise InputError(f"gsom-rules: {name} must be an integer >= {low}, got {v!r}")
        if self.max_nodes < self.gsom.initial_nodes:
            raise InputError(f"gsom-rules: max_nodes {self.max_nodes} is below the initial {self.gsom.initial_nodes} nodes")

    @property
    def variants(self) -> tuple[str, ...]:
        """Growth rules compared: ``"paper"``, then ``"<growth_rule>:<rho>"`` if a retentive rule is set."""
        return ("paper",) + (() if self.growth_rule == "paper" else (f"{self.growth_rule}:{self.rho}",))

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seed, self.seed + self.seeds))

    def gsom_for(self, rule: str) -> GSOMConfig:
        return dataclasses.replace(self.gsom, new_error=rule, max_nodes=self.max_nodes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> GSOMRulesConfig:
        """From :meth:`to_dict` or a subset of it (missing fields take their defaults)."""
        d = dict(d)
        if "qlambda" in d:
            d["qlambda"] = QLambdaConfig(**d["qlambda"])
        if "gsom" in d:
            d["gsom"] = GSOMConfig(**d["gsom"])
        for k in ("rules", "representations"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)

    def job_dict(self, kind: str) -> dict:
        """Only the fields a job of ``kind`` ("learn" or "store") reads: runs of other sizes share its cache."""
        keep = _LEARN_FIELDS if kind == "learn" else _STORE_FIELDS
        return {k: v for k, v in self.to_dict().items() if k in keep}


# ---------------------------------------------------------------------- step 1: task vectors
def learn_paper_tasks(cfg: GSOMRulesConfig, seed: int, representation: str) -> tuple[np.ndarray, list[str]]:
    """The 5 paper tasks learned in parallel off-policy from one random stream: ((K, A·F) weights, names)."""
    world = KinematicWorld2D(cfg.layout)
    bins = cfg.bins_onehot if representation == "onehot" else cfg.bins_tabular
    spec = Paper2DConfig(layout=cfg.layout, bins=bins, features=representation).spec(world)
    names = list(world.layout.task_names)
    env = GoalNav(world, spec, world.layout.task_patterns(), 1, per_agent=False)
    learner = ParallelQLambda(1, len(names), world.n_actions, spec.n_features, cfg.qlambda,
                              np.random.default_rng([seed, 81]))
    stream = np.random.default_rng([seed, 82])
    learn_from_random_stream(env, learner, stream, cfg.steps, cfg.restart_every)
    return np.stack([learner.weights(k)[0].ravel() for k in range(len(names))]), names


def _learn_job(cfg: dict, seed: int, representation: str) -> dict:
    W, names = learn_paper_tasks(GSOMRulesConfig.from_dict(cfg), seed, representation)
    return {"weights": W, "names": names}


# ---------------------------------------------------------------------- step 2-4: storage
def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, dtype=np.float64).tobytes()).hexdigest()[:16]


def store_online(W: np.ndarray, n_actions: int, gsom: GSOMConfig, seed: int,
                 full_matrix: bool = True, rule: GrowthRule | None = None) -> tuple[dict, KnowledgeBase]:
    """Add the rows of ``W`` one by one (Algorithm 2's last line); per-addition records and the final KB.

    ``rule``: the knowledge base's growth rule (default the paper's; issue 17).

    Records (one entry per addition k): ``n_nodes``, ``cap_hits`` (Eq. 3 triggers blocked by
    the cap), ``growths``, ``total_error`` (Σe after the training), ``task1_cos`` (best-node
    cosine of W[0]), ``mean_best_cos`` / ``min_best_cos`` over the stored W[:k+1] and, with
    ``full_matrix``, ``best_cos`` (K, K): row k, column j ≤ k = task j's best-node cosine
    after addition k (NaN for tasks not yet stored).
    """
    K = len(W)
    kb = KnowledgeBase(n_actions, W.shape[1] // n_actions, config=gsom, seed=seed, rule=rule)
    rec = {k: np.zeros(K, np.int64) for k in ("n_nodes", "cap_hits", "growths")}
    rec.update({k: np.zeros(K) for k in ("total_error", "task1_cos", "mean_best_cos", "min_best_cos")})
    if full_matrix:
        rec["best_cos"] = np.full((K, K), np.nan)
    for k in range(K):
        log = kb.add_task(W[k])
        best = kb.quantisation_report(W[:k + 1]).best_cosine  # against the original task vectors
        rec["n_nodes"][k], rec["cap_hits"][k], rec["growths"][k] = kb.n_nodes, log.cap_blocked.sum(), log.grew.sum()
        rec["total_error"][k] = kb.errors.sum()
        rec["task1_cos"][k], rec["mean_best_cos"][k], rec["min_best_cos"][k] = best[0], best.mean(), best.min()
        if full_matrix:
            rec["best_cos"][k, :k + 1] = best
    return rec, kb


def store_batch(W: np.ndarray, n_actions: int, gsom: GSOMConfig, seed: int) -> tuple[dict, KnowledgeBase]:
    """Algorithm 1 once on all rows of ``W`` (``KnowledgeBase.build``): final size, cap hits, best cosines."""
    kb = KnowledgeBase(n_actions, W.shape[1] // n_actions, config=gsom, seed=seed)
    log = kb.build(W)
    return {"n_nodes": kb.n_nodes, "cap_hits": int(log.cap_blocked.sum()), "growths": int(log.grew.sum()),
            "best_cos": kb.quantisation_report(W).best_cosine}, kb


def _store_job(cfg: dict, seed: int, rule: str, weights_file: str, full_matrix: bool, growth: str = "paper") -> dict:
    """Online (and batch) storage of one seed's task vectors under one rule.

    ``growth`` ``"<rule>:<rho>"`` (issue 17): online only, with that growth rule (the batch
    control is the paper's single Algorithm 1 training, run once per seed by the ``"paper"`` job).
    """
    c = GSOMRulesConfig.from_dict(cfg)
    W = _load(Path(weights_file))["weights"]
    A = KinematicWorld2D.n_actions
    g = None if growth == "paper" else GrowthRule(growth.split(":")[0], float(growth.split(":")[1]))
    rec, kb = store_online(W, A, c.gsom_for(rule), seed, full_matrix, g)
    out = {f"online_{k}": v for k, v in rec.items()}
    out["online_nodes_digest"], out["online_errors_digest"] = _digest(kb.nodes), _digest(kb.errors)
    if g is not None:
        out["online_worst_ever"] = np.nanmin(kb.retention.matrix)  # lowest best cosine of any task after any add
        return out
    if c.batch:
        b, kb = store_batch(W, A, c.gsom_for(rule), seed)
        out.update({f"batch_{k}": (np.asarray(v) if k == "best_cos" else int(v)) for k, v in b.items()})
        out["batch_nodes_digest"] = _digest(kb.nodes)
    return out


# ---------------------------------------------------------------------- summary
def _stats(x) -> dict:
    x = np.asarray(x, float)
    m, h = mean_ci95(x)
    return {"mean": round(m, 4), "ci95": None if not np.isfinite(h) else round(h, 4),
            "min": round(float(x.min()), 4), "max": round(float(x.max()), 4)}


def _row_summary(res: list[dict], proto: str, names: list[str], cap: int) -> dict:
    nodes = [r[f"{proto}_n_nodes"][-1] if proto == "online" else r[f"{proto}_n_nodes"] for r in res]
    best = np.array([r[f"{proto}_best_cos"][-1] if proto == "online" else r[f"{proto}_best_cos"] for r in res])
    hits = [int(np.sum(r[f"{proto}_cap_hits"])) for r in res]
    d = {"seeds": len(res), "final_nodes": _stats(nodes), "final_nodes_per_seed": [int(n) for n in nodes],
         "seeds_at_cap": int(sum(n >= cap for n in nodes)), "cap_hits_total": int(sum(hits)),
         "seeds_with_cap_hits": int(sum(h > 0 for h in hits)),
         "best_cos_mean": dict(zip(names, np.round(best.mean(axis=0), 4).tolist())),
         "best_cos_min": dict(zip(names, np.round(best.min(axis=0), 4).tolist())),
         "task1_cos_final": _stats(best[:, 0])}
    if proto == "online":
        t1 = np.array([r["online_task1_cos"] for r in res])
        d["task1_cos_after_each_addition_mean"] = np.round(t1.mean(axis=0), 4).tolist()
        d["nodes_after_each_addition_mean"] = np.round(np.mean([r["online_n_nodes"] for r in res], axis=0), 2).tolist()
        m = np.mean([r["online_best_cos"] for r in res], axis=0)  # (addition, task), NaN = not stored yet
        d["best_cos_after_each_addition_mean"] = [[None if np.isnan(v) else round(float(v), 4) for v in row] for row in m]
    return d


def _long_summary(runs: list[dict], cfg: GSOMRulesConfig, batch: bool | None = None) -> dict:
    """The long goal-disc sequence under one rule: does the map keep growing, is the cap hit?"""
    n = np.array([r["online_n_nodes"] for r in runs])
    g = [r["online_growths"] for r in runs]
    d = {"seeds": len(n), "tasks": cfg.long_tasks, "final_nodes_per_seed": n[:, -1].tolist(),
         "max_nodes_seen": int(n.max()), "seeds_at_cap": int((n[:, -1] >= cfg.max_nodes).sum()),
         "cap_hits_total": int(sum(r["online_cap_hits"].sum() for r in runs)),
         "additions_with_growth": int(sum((x > 0).sum() for x in g)),
         "last_growth_at_task": [int(np.flatnonzero(x)[-1] + 1) if x.any() else 0 for x in g]}
    for q in ("task1_cos", "mean_best_cos", "min_best_cos"):
        d[f"{q}_final_per_seed"] = [round(float(r[f"online_{q}"][-1]), 4) for r in runs]
    if cfg.batch if batch is None else batch:
        d["batch_final_nodes_per_seed"] = [int(r["batch_n_nodes"]) for r in runs]
        d["batch_cap_hits_total"] = int(sum(r["batch_cap_hits"] for r in runs))
        d["batch_mean_best_cos_per_seed"] = [round(float(np.mean(r["batch_best_cos"])), 4) for r in runs]
    return d


def _identical(a: list[dict], b: list[dict], key: str) -> int:
    return int(sum(x[key] == y[key] for x, y in zip(a, b)))


# ---------------------------------------------------------------------- the figure
def _plot(cfg, res, long_res, names, var_res=None, var_long=None):
    fig, ax = plots.plt.subplots(2, 2, figsize=(10, 7.2))
    (a1, a2), (a3, a4) = ax
    rows, colours = [], {"mean": "tab:red", "zero": "tab:blue"}
    ticks = []
    for i, (rep, rule) in enumerate((r, u) for r in cfg.representations for u in cfg.rules):
        ticks.append(f"{_LABEL[rep]}\n{rule}")
        for j, proto in enumerate(("online", "batch") if cfg.batch else ("online",)):
            for s, r in zip(cfg.seed_list, res[rep][rule]):
                n = int(r[f"{proto}_n_nodes"][-1] if proto == "online" else r[f"{proto}_n_nodes"])
                rows.append(["a", "final_nodes", rep, rule, proto, s, len(names), n, ""])
            ys = [row[7] for row in rows if row[:5] == ["a", "final_nodes", rep, rule, proto]]
            xs = i + (j - 0.5) * 0.35 + np.linspace(-0.08, 0.08, len(ys))
            a1.scatter(xs, ys, s=14, color=colours[rule], marker="o" if proto == "online" else "^",
                       facecolors=colours[rule] if proto == "online" else "none",
                       label=f"{proto}" if i == 0 else None)
    for rep, side in PAPER_SIDE.items():
        if rep in cfg.representations:
            k = cfg.representations.index(rep) * len(cfg.rules)
            a1.hlines(side * side, k - 0.45, k + len(cfg.rules) - 0.55, colors="k", linestyles=":")
            a1.text(k - 0.45, side * side * 1.08, f"paper {side}x{side}", fontsize=7)
    a1.axhline(cfg.max_nodes, color="gray", ls="--", lw=0.8)
    a1.text(-0.45, cfg.max_nodes * 0.8, f"cap {cfg.max_nodes}", fontsize=7, color="gray")
    a1.set(xticks=range(len(ticks)), yscale="log", ylabel="SOM nodes after the 5 tasks",
           title=f"(a) final map size, {cfg.seeds} seeds (o online, ^ batch)")
    a1.set_xticklabels(ticks, fontsize=8)
    a1.legend(fontsize=7, loc="center right")
    K = len(names)
    x = np.arange(1, K + 1)
    for rep in cfg.representations:
        for rule in cfg.rules:
            t1 = np.array([r["online_task1_cos"] for r in res[rep][rule]])
            mc = [mean_ci95(t1[:, k]) for k in range(K)]
            m, h = np.array([v[0] for v in mc]), np.nan_to_num(np.array([v[1] for v in mc]))
            a2.errorbar(x + (0.05 if rule == "zero" else -0.05), m, yerr=h, color=colours[rule], capsize=2,
                        ls="-" if rep == "onehot" else "--", marker="o", ms=3, label=f"{_LABEL[rep]}, {rule}")
            rows += [["b", "task1_cos", rep, rule, "online", "mean", int(k + 1), float(m[k]),
                      round(float(h[k]), 6)] for k in range(K)]
    for (rep, rule, v), runs in (var_res or {}).items():  # issue 17: the retentive growth rule, online
        t1 = np.array([r["online_task1_cos"] for r in runs])
        mc = [mean_ci95(t1[:, k]) for k in range(K)]
        m, h = np.array([q[0] for q in mc]), np.nan_to_num(np.array([q[1] for q in mc]))
        a2.errorbar(x + (0.1 if rule == "zero" else -0.1), m, yerr=h, color=colours[rule], capsize=2, ls=":",
                    marker="s", ms=3, label=f"{_LABEL[rep]}, {rule}, {v}")
        rows += [["b", "task1_cos", rep, f"{rule} {v}", "online", "mean", int(k + 1), float(m[k]),
                  round(float(h[k]), 6)] for k in range(K)]
    a2.set(xlabel="tasks stored (task1 … task5 added one by one)", ylabel="best-node cosine of task 1",
           title="(b) how well the recycled map keeps task 1 (mean ± 95% CI)")
    a2.legend(fontsize=7)
    for rule in cfg.rules:
        for s, r in zip(cfg.seed_list, long_res.get(rule, [])):
            n = r["online_n_nodes"]
            a3.plot(np.arange(1, len(n) + 1), n, color=colours[rule], lw=1, alpha=0.8,
                    label=rule if s == cfg.seed else None)
            rows += [["c", "nodes", "onehot", rule, "online", s, int(k + 1), int(v), ""] for k, v in enumerate(n)]
        if long_res.get(rule):
            for q, ls in (("task1_cos", "-"), ("mean_best_cos", "--")):
                y = np.mean([r[f"online_{q}"] for r in long_res[rule]], axis=0)
                a4.plot(np.arange(1, len(y) + 1), y, color=colours[rule], ls=ls, label=f"{rule}: {q}")
                rows += [["d", q, "onehot", rule, "online", "mean", int(k + 1), float(v), ""]
                         for k, v in enumerate(y)]
    for (rule, v), runs in (var_long or {}).items():
        for s, r in zip(cfg.seed_list, runs):
            n = r["online_n_nodes"]
            a3.plot(np.arange(1, len(n) + 1), n, color=colours[rule], lw=1, ls=":", label=f"{rule}, {v}" if s == cfg.seed else None)
            rows += [["c", "nodes", "onehot", f"{rule} {v}", "online", s, int(k + 1), int(q), ""] for k, q in enumerate(n)]
        for q, ls in (("task1_cos", "-."), ("min_best_cos", ":")):
            y = np.mean([r[f"online_{q}"] for r in runs], axis=0)
            a4.plot(np.arange(1, len(y) + 1), y, color=colours[rule], ls=ls, label=f"{rule}, {v}: {q}")
            rows += [["d", q, "onehot", f"{rule} {v}", "online", "mean", int(k + 1), float(w), ""] for k, w in enumerate(y)]
    a3.axhline(cfg.max_nodes, color="gray", ls="--", lw=0.8)
    a3.set(xlabel="goal-disc tasks stored", ylabel="SOM nodes", yscale="log",
           title=f"(c) long sequence, {cfg.long_seeds} seeds, cap {cfg.max_nodes}")
    a4.set(xlabel="goal-disc tasks stored", ylabel="best-node cosine",
           title="(d) long sequence: task 1 and mean of stored tasks")
    for a in (a3, a4):
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7)
    for a in ax.flat:
        a.title.set_fontsize(9)
    fig.tight_layout()
    return fig, rows


def fig_gsom_rules(cfg: GSOMRulesConfig, out_dir: str | Path, workers: int = 2, progress: bool = True,
                   backend: str = "process") -> dict:
    """Run the study and write ``gsom_rules.{png,csv,json}`` and ``gsom_rules_table.csv``; return the summary."""
    t0 = time.perf_counter()
    out = Path(out_dir)
    cd = cfg.to_dict()
    long_seeds = cfg.seed_list[:cfg.long_seeds]
    disc = [ScalingConfig(layout=cfg.layout, seed=s, n_tasks=cfg.long_tasks, goal_radius=cfg.goal_radius,
                          steps=cfg.long_steps, restart_every=cfg.restart_every, bins=cfg.bins_onehot, learn_jobs=1,
                          qlambda=cfg.qlambda, gsom=cfg.gsom) for s in long_seeds]
    learn = [Job(_learn_discs_job, {"cfg": d.to_dict(), "tasks": [0, cfg.long_tasks]}, f"discs seed {d.seed}")
             for d in disc]
    learn += [Job(_learn_job, {"cfg": cfg.job_dict("learn"), "seed": s, "representation": rep}, f"learn {rep} seed {s}")
              for rep in cfg.representations for s in cfg.seed_list]
    learned = run_jobs(learn, out, workers, progress, "gsom-rules: learn tasks", backend)
    files = [str((out / "jobs" / f"{job_key(j)}.npz").resolve()) for j in learn]
    names = [str(n) for n in learned[len(long_seeds)]["names"]]
    # long sequences first (the longest jobs), then every (representation, seed, rule)
    sd = cfg.job_dict("store")
    store = [Job(_store_job, {"cfg": sd, "seed": s, "rule": u, "weights_file": f, "full_matrix": False},
                 f"long {u} seed {s}") for s, f in zip(long_seeds, files) for u in cfg.rules]
    keys = [("long", None, s, u) for s in long_seeds for u in cfg.rules]
    i = len(long_seeds)
    for rep in cfg.representations:
        for s in cfg.seed_list:
            store += [Job(_store_job, {"cfg": sd, "seed": s, "rule": u, "weights_file": files[i], "full_matrix": True},
                          f"{rep} {u} seed {s}") for u in cfg.rules]
            keys += [("paper", rep, s, u) for u in cfg.rules]
            i += 1
    # issue 17: every (long / paper-task) storage again with each retentive growth rule, online only
    vkeys = []
    for v in cfg.variants[1:]:
        store += [Job(_store_job, {"cfg": sd, "seed": s, "rule": u, "weights_file": f, "full_matrix": False,
                                   "growth": v}, f"long {u} {v} seed {s}") for s, f in zip(long_seeds, files) for u in cfg.rules]
        vkeys += [("long", None, s, u, v) for s in long_seeds for u in cfg.rules]
        i = len(long_seeds)
        for rep in cfg.representations:
            for s in cfg.seed_list:
                store += [Job(_store_job, {"cfg": sd, "seed": s, "rule": u, "weights_file": files[i], "full_matrix": True,
                                           "growth": v}, f"{rep} {u} {v} seed {s}") for u in cfg.rules]
                vkeys += [("paper", rep, s, u, v) for u in cfg.rules]
                i += 1
    done = run_jobs(store, out, workers, progress, "gsom-rules: knowledge bases", backend)
    done, vdone = done[:len(keys)], done[len(keys):]
    var_res, var_long = {}, {}
    for (kind, rep, s, u, v), r in zip(vkeys, vdone):
        (var_long.setdefault((u, v), []) if kind == "long" else var_res.setdefault((rep, u, v), [])).append(r)
    res = {rep: {u: [] for u in cfg.rules} for rep in cfg.representations}
    long_res = {u: [] for u in cfg.rules}
    for (kind, rep, s, u), r in zip(keys, done):
        (long_res[u] if kind == "long" else res[rep][u]).append(r)

    table, tab_rows = {}, []
    protos = ("online", "batch") if cfg.batch else ("online",)
    for rep in cfg.representations:
        for proto in protos:
            for u in cfg.rules:
                d = _row_summary(res[rep][u], proto, names, cfg.max_nodes)
                d["paper_nodes"] = PAPER_SIDE[rep] ** 2
                table[f"{rep}/{proto}/{u}"] = d
                f = d["final_nodes"]
                tab_rows.append([rep, proto, u, d["seeds"], f["mean"], f["ci95"], f["min"], f["max"], d["paper_nodes"],
                                 d["seeds_at_cap"], d["cap_hits_total"], d["seeds_with_cap_hits"],
                                 *[d["best_cos_mean"][n] for n in names], *[d["best_cos_min"][n] for n in names],
                                 d["task1_cos_final"]["mean"], d["task1_cos_final"]["min"]])
    for (rep, u, v), runs in var_res.items():
        d = _row_summary(runs, "online", names, cfg.max_nodes)
        d["paper_nodes"] = PAPER_SIDE[rep] ** 2
        d["worst_best_cos_ever_per_seed"] = [round(float(r["online_worst_ever"]), 4) for r in runs]
        table[f"{rep}/online/{u}/{v}"] = d
        f = d["final_nodes"]
        tab_rows.append([rep, "online", f"{u} {v}", d["seeds"], f["mean"], f["ci95"], f["min"], f["max"], d["paper_nodes"],
                         d["seeds_at_cap"], d["cap_hits_total"], d["seeds_with_cap_hits"],
                         *[d["best_cos_mean"][n] for n in names], *[d["best_cos_min"][n] for n in names],
                         d["task1_cos_final"]["mean"], d["task1_cos_final"]["min"]])
    same = {}
    if set(cfg.rules) == set(RULES):
        for rep in cfg.representations:
            m, z = res[rep]["mean"], res[rep]["zero"]
            same[rep] = {"online_nodes_identical": _identical(m, z, "online_nodes_digest"),
                         "online_errors_identical": _identical(m, z, "online_errors_digest"), "seeds": len(m)}
            if cfg.batch:
                same[rep]["batch_nodes_identical"] = _identical(m, z, "batch_nodes_digest")
        if long_seeds:
            same["long"] = {"online_nodes_identical": _identical(long_res["mean"], long_res["zero"], "online_nodes_digest"),
                            "seeds": len(long_seeds)}
    long_table = {u: _long_summary(long_res[u], cfg) for u in cfg.rules if long_res[u]}
    for (u, v), runs in var_long.items():
        long_table[f"{u}/{v}"] = {**_long_summary(runs, cfg, batch=False),
                                  "worst_best_cos_ever_per_seed": [round(float(r["online_worst_ever"]), 4) for r in runs]}

    header = (["representation", "protocol", "rule", "seeds", "final_nodes_mean", "final_nodes_ci95", "final_nodes_min",
               "final_nodes_max", "paper_nodes", "seeds_at_cap", "cap_hits_total", "seeds_with_cap_hits"]
              + [f"best_cos_mean_{n}" for n in names] + [f"best_cos_min_{n}" for n in names]
              + ["task1_cos_final_mean", "task1_cos_final_min"])
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "gsom_rules_table.csv", header, tab_rows)
    fig, rows = _plot(cfg, res, long_res, names, var_res, var_long)
    summary = {"seed": cfg.seed, "seeds": cfg.seed_list, "config": cd, "tasks": names, "table": table,
               "rules_identical": same, "long_sequence": long_table,
               "wall_time_s": round(time.perf_counter() - t0, 2), "workers": workers, "backend": backend}
    summary = write_figure(out, "gsom_rules", fig, ["panel", "quantity", "representation", "rule", "protocol", "seed",
                                                    "x", "y", "ci95"], rows, summary)
    summary["files"].append("gsom_rules_table.csv")
    atomic_write_json(out / "gsom_rules.json", summary)
    return summary
