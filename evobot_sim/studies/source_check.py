"""Source-policy check: do the stored source policies beat random ones?

Transfer by SOM advice (Algorithm 2 of Karimpanal & Bouffanais) can only help a target
task if the source tasks' value functions, learned in the exploration phase (Sec. 4.2:
1 h of random driving, linear Q(λ) off-policy), encode a useful policy.  This check
runs each source task's **frozen greedy** policy — ``a = argmax_a Q(s, a)`` with
``Q = W · φ`` (Sec. 3, linear function approximation), φ the env's ``info["features"]``,
ties broken at random by a seeded generator (:func:`agents.exploration.strategies.greedy_actions`),
no learning — in ``EvoBotEnv(arena, task=<its goal>, terminate_on_goal=True)`` from
``n_starts`` random starts (``reset(seed=...)``) for ``horizon_s`` simulated seconds,
and the same from the same starts with random weights, uniform in [0, 1) like the
learner's initialisation (a fresh vector per start: the population of untrained
policies).  The paper's own 2D evaluation is alike ("greedily exploit the value function
weights starting from 100 randomly chosen points ... for 100 steps", Sec. 4.1).

``mask_unsafe=True`` (a diagnostic, not the paper's policy) takes, for both policies, the
greedy action among those the gating leaves (``info["safe_mask"]``).  A frozen greedy
policy whose preferred action is gated is held; held, its state changes only by the
estimate's noise, so it tends to pick the same gated action again and stay held.  The
masked variant separates "knows the way to the goal" from "learned to leave the close
states".

Per task and policy: goal-reach rate (with its 95 % Wilson interval), mean return over
the episode (+100 goal / −100 close or held / −10, the env's reward), mean steps to the
goal over the episodes that reached it, the share of steps spent "close" (or held) and
the share of steps held by the gating.  The verdict ``stored_beats_random`` is true when
the 95 % **paired bootstrap** percentile interval of the reach-rate difference (stored −
random, resampling the starts, which both policies share) lies above 0.  If no stored policy beats random weights, transfer
cannot be evaluated in that setting (:func:`verdict`).

Everything random is seeded from ``seed``: start ``i`` uses ``reset(seed=s_i)`` for both
policies, the random weights and tie-breaking have their own streams, so results are
identical with 1 or 2 workers (one job per task × policy, :func:`.runner.run_jobs`).
``env_kwargs`` (``physics``, ``localization_profile``, ``control_hz``,
``representation``, ...) go to :class:`evobot_sim.envs.evobot.EvoBotEnv` unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.exploration.strategies import greedy_actions
from arena.layout_types import Layout

from evobot_sim.errors import InputError
from evobot_sim.results import Json, Plot, Table, write_files
from evobot_sim.robot.world import resolve_layout
from evobot_sim.runner import Job, run_jobs

__all__ = [
    "SourceCheckConfig",
    "lines",
    "source_policy_check", "plan_source_check", "SourceCheckPlan",
    "verdict",
    "weights_from_file",
    "wilson",
    "source_report_files", "write_source_report",
]

POLICIES = ("stored", "random")


@dataclass(frozen=True)
class SourceCheckConfig:
    """Every number the check depends on (printed into its JSON)."""

    arena: str = "evobot"
    n_starts: int = 20
    horizon_s: float = 60.0
    seed: int = 0
    n_boot: int = 2000  # paired bootstrap resamples of the starts
    mask_unsafe: bool = False  # diagnostic: greedy among the gating's safe actions only
    env_kwargs: dict = field(default_factory=dict)


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion ``k / n``."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def _start_seeds(seed: int, n: int) -> list[int]:
    return [int(s) for s in np.random.default_rng([seed, 11]).integers(2**31, size=n)]


def _policy_job(task: str, task_index: int, policy: str, weights: list | None, arena, n_starts: int,
                horizon_steps: int, seed: int, env_kwargs: dict, mask_unsafe: bool = False) -> dict:
    """``n_starts`` episodes of one frozen greedy policy on one task (no learning)."""
    from evobot_sim.envs.evobot import EvoBotEnv  # filterpy/scipy: in the job that drives (evobot_sim.commands)

    env = EvoBotEnv(arena=arena, task=task, tasks=(), terminate_on_goal=True,
                    max_episode_steps=horizon_steps, **env_kwargs)
    A = env.action_space.n
    out = {k: np.zeros(n_starts) for k in ("return", "steps", "close_share", "held_share")}
    out["reached"] = np.zeros(n_starts, bool)
    out["start"] = np.zeros((n_starts, 3))
    try:
        for i, s in enumerate(_start_seeds(seed, n_starts)):
            _, info = env.reset(seed=s)
            F = info["features"].size
            if policy == "stored":
                w = np.asarray(weights, float)
                if w.size != A * F:
                    raise InputError(f"source task {task!r}: weight vector has {w.size} entries, the env's "
                                     f"{A} actions x {F} features need {A * F} (another feature representation?)")
            else:
                w = np.random.default_rng([seed, 12, task_index, i]).random(A * F)  # the learner's init
            W = w.reshape(A, F)
            ties = np.random.default_rng([seed, 13, task_index, i, POLICIES.index(policy)])
            out["start"][i] = info["pose"]
            ret, n_close, n_held, t = 0.0, 0, 0, 0
            for t in range(1, horizon_steps + 1):
                q = W @ info["features"]
                if mask_unsafe:
                    q = np.where(info["safe_mask"], q, -np.inf)  # never empty (gating table)
                a = int(greedy_actions(q[None], ties)[0])
                _, r, term, trunc, info = env.step(a)
                ret += r
                n_close += info["close"] or info["held"]
                n_held += info["held"]
                if term or trunc:
                    break
            out["return"][i], out["steps"][i] = ret, t
            out["reached"][i] = bool(term)
            out["close_share"][i] = n_close / t
            out["held_share"][i] = n_held / t
    finally:
        env.close()
    return out


def _bootstrap_diff(a: np.ndarray, b: np.ndarray, n_boot: int, rng: np.random.Generator) -> tuple[float, float]:
    """95 % percentile interval of ``mean(a - b)``, resampling the paired rows."""
    d = np.asarray(a, float) - np.asarray(b, float)
    idx = rng.integers(0, len(d), size=(n_boot, len(d)))
    lo, hi = np.percentile(d[idx].mean(axis=1), [2.5, 97.5])
    return float(lo), float(hi)


def _summary(res: dict) -> dict:
    k, n = int(res["reached"].sum()), len(res["reached"])
    lo, hi = wilson(k, n)
    reached_steps = res["steps"][res["reached"]]
    return {"reach_rate": round(k / n, 4), "reach_ci95_wilson": [round(lo, 4), round(hi, 4)], "reached": k,
            "starts": n, "mean_return": round(float(res["return"].mean()), 2),
            "mean_steps_to_goal": round(float(reached_steps.mean()), 2) if k else None,
            "close_share": round(float(res["close_share"].mean()), 4),
            "held_share": round(float(res["held_share"].mean()), 4)}


def plan_source_check(weights, names, arena="evobot", n_starts: int = 20, horizon_s: float = 60.0,
                      seed: int = 0, env_kwargs: dict | None = None, n_boot: int = 2000,
                      mask_unsafe: bool = False, layout: Layout | None = None) -> "SourceCheckPlan":
    """Check the inputs of a source-policy check and make its jobs (one per task × policy); nothing runs.

    :meth:`SourceCheckPlan.result` turns the jobs' results into :func:`source_policy_check`'s
    dict, so a study can run these jobs in the same pool as its target runs.

    Parameters
    ----------
    weights : array_like, shape (T, A·F) or (T, A, F)
        The source tasks' learned weights W (not the SOM nodes); never modified.
    names : sequence of str
        The source tasks' goal names in ``arena`` (e.g. ``"S1"``), one per row of ``weights``.
    arena : str or Layout
    n_starts : int
        Random starts per task (shared by both policies).
    horizon_s : float
        Episode length cap (simulated seconds; steps at the env's control rate).
    seed : int
    env_kwargs : dict, optional
        Passed to :class:`~evobot_sim.envs.evobot.EvoBotEnv` (``physics``,
        ``localization_profile``, ``control_hz``, ``representation``, ...).
    n_boot : int
        Bootstrap resamples for the reach-rate difference.
    mask_unsafe : bool
        Diagnostic: both policies pick the greedy action among the safe ones (module docstring).
    layout : Layout, optional
        ``arena`` already resolved (:func:`evobot_sim.robot.world.resolve_layout`), e.g. by a study.

    Returns
    -------
    SourceCheckPlan
    """
    env_kwargs = dict(env_kwargs or {})
    W = np.asarray(weights, dtype=float)
    names = [str(n) for n in names]
    if W.ndim == 3:
        W = W.reshape(W.shape[0], -1)
    if W.ndim != 2 or len(W) != len(names) or len(W) == 0:
        raise InputError(f"weights must be (T, A*F) or (T, A, F) with one name per task; got shape "
                         f"{np.shape(weights)} and {len(names)} names")
    if not np.isfinite(W).all():
        raise InputError("weights contain NaN or inf")
    if int(n_starts) != n_starts or n_starts < 1 or not horizon_s > 0:
        raise InputError(f"n_starts must be a positive integer and horizon_s positive, got {n_starts}, {horizon_s}")
    L = layout if layout is not None else resolve_layout(arena)
    goals = [g.name for g in L.goals]
    for n in names:
        if n not in goals:
            raise InputError(f"{L.source}: source task {n!r} is no goal of the arena (goals: {', '.join(goals)})")
    hz = float(env_kwargs.get("control_hz", 3.0))
    steps = max(1, round(horizon_s * hz))
    cfg = SourceCheckConfig(arena=str(arena) if isinstance(arena, (str, Path)) else L.source, n_starts=int(n_starts),
                            horizon_s=float(horizon_s), seed=int(seed), n_boot=int(n_boot), env_kwargs=env_kwargs,
                            mask_unsafe=bool(mask_unsafe))
    jobs = [Job(_policy_job, {"task": n, "task_index": k, "policy": pol,
                              "weights": W[k].tolist() if pol == "stored" else None, "arena": arena,
                              "n_starts": int(n_starts), "horizon_steps": steps, "seed": int(seed),
                              "env_kwargs": env_kwargs, "mask_unsafe": bool(mask_unsafe)}, f"{n}:{pol}")
            for k, n in enumerate(names) for pol in POLICIES]
    return SourceCheckPlan(cfg, names, steps, jobs)


@dataclass
class SourceCheckPlan:
    """A source-policy check's inputs and jobs (:func:`plan_source_check`); :meth:`result` summarises them."""

    cfg: SourceCheckConfig
    names: list
    steps: int
    jobs: list

    def result(self, results: list[dict]) -> dict:
        """The check's dict from the jobs' results (in job order); see :func:`source_policy_check`."""
        names, seed, n_boot = self.names, self.cfg.seed, self.cfg.n_boot
        by = {(j.kwargs["task"], j.kwargs["policy"]): r for j, r in zip(self.jobs, results)}
        tasks, episodes = {}, []
        for k, n in enumerate(names):
            s, r = by[(n, "stored")], by[(n, "random")]
            boot = np.random.default_rng([seed, 14, k])
            d_lo, d_hi = _bootstrap_diff(s["reached"], r["reached"], n_boot, boot)
            g_lo, g_hi = _bootstrap_diff(s["return"], r["return"], n_boot, boot)
            tasks[n] = {"stored": _summary(s), "random": _summary(r),
                        "reach_diff": round(float(s["reached"].mean() - r["reached"].mean()), 4),
                        "reach_diff_ci95_paired_bootstrap": [round(d_lo, 4), round(d_hi, 4)],
                        "return_diff": round(float(s["return"].mean() - r["return"].mean()), 2),
                        "return_diff_ci95_paired_bootstrap": [round(g_lo, 2), round(g_hi, 2)],
                        "stored_beats_random": bool(d_lo > 0)}
            for pol, res in (("stored", s), ("random", r)):
                for i in range(len(res["reached"])):
                    episodes.append([n, pol, i, *res["start"][i].tolist(), bool(res["reached"][i]),
                                     int(res["steps"][i]), float(res["return"][i]), float(res["close_share"][i]),
                                     float(res["held_share"][i])])
        beating = [n for n in names if tasks[n]["stored_beats_random"]]
        out = {"check": "source_policy", "config": dataclasses.asdict(self.cfg), "horizon_steps": self.steps,
               "tasks": tasks,
               "beating": beating, "transfer_evaluable": bool(beating), "episodes": episodes}
        out["verdict"] = verdict(out)
        return out


def source_policy_check(weights, names, arena="evobot", n_starts: int = 20, horizon_s: float = 60.0,
                        seed: int = 0, env_kwargs: dict | None = None, workers: int = 1,
                        progress: bool = False, n_boot: int = 2000, mask_unsafe: bool = False,
                        folder=None, backend: str = "process") -> dict:
    """Frozen greedy source policies vs random weights, per source task (module docstring).

    :func:`plan_source_check`'s parameters, and: ``workers`` processes (results do not
    depend on it), ``progress``, ``folder`` (cache the jobs' results in ``folder/jobs``,
    resume) and ``backend`` (:data:`evobot_sim.runner.BACKENDS`).

    Returns
    -------
    dict
        ``config``, ``tasks`` {name: {"stored": ..., "random": ..., "reach_diff",
        "reach_diff_ci95_paired_bootstrap", "return_diff", "return_diff_ci95_paired_bootstrap",
        "stored_beats_random"}}, ``beating`` (names), ``transfer_evaluable``, ``verdict``,
        ``episodes`` (rows for a CSV).
    """
    plan = plan_source_check(weights, names, arena=arena, n_starts=n_starts, horizon_s=horizon_s, seed=seed,
                             env_kwargs=env_kwargs, n_boot=n_boot, mask_unsafe=mask_unsafe)
    return plan.result(run_jobs(plan.jobs, folder, workers=workers, progress=progress, desc="source check",
                                backend=backend))


def verdict(result: dict) -> str:
    """One sentence for the report: may transfer be evaluated with these source policies?"""
    names, beating = list(result["tasks"]), result["beating"]
    if not beating:
        return ("no stored source policy beats random weights (reach rate, 95% paired bootstrap): "
                "transfer cannot be evaluated in this setting")
    if len(beating) == len(names):
        return "the stored policies beat random weights on every source task (" + ", ".join(names) + ")"
    return (f"the stored policies beat random weights only on {', '.join(beating)} of {', '.join(names)}: "
            "transfer can be evaluated only for targets that could use those")


def lines(result: dict) -> list[str]:
    """Printable lines: one per source task, then the verdict."""
    c = result["config"]
    how = "greedy among safe actions" if c.get("mask_unsafe") else "frozen greedy"
    out = [f"source-policy check: {c['n_starts']} starts x {c['horizon_s']:g} s, {how} vs random weights"]
    for n, t in result["tasks"].items():
        s, r = t["stored"], t["random"]
        lo, hi = t["reach_diff_ci95_paired_bootstrap"]
        out.append(f"  {n}: reach stored {s['reach_rate']:.2f} vs random {r['reach_rate']:.2f} "
                   f"(diff {t['reach_diff']:+.2f}, 95% CI [{lo:+.2f}, {hi:+.2f}]); mean return "
                   f"{s['mean_return']:.0f} vs {r['mean_return']:.0f}; "
                   f"{'beats random' if t['stored_beats_random'] else 'does not beat random'}")
    out.append(f"  verdict: {result['verdict']}")
    return out


# ---------------------------------------------------------------------------- inputs
def weights_from_file(path) -> tuple[np.ndarray, list[str], str | None]:
    """``weights`` (T, D) or (T, A, F) and ``names`` (T,) from an ``.npz``; its ``arena`` entry if any."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    try:
        with np.load(p, allow_pickle=False) as z:
            files = set(z.files)
            if not {"weights", "names"} <= files:
                raise InputError(f"{p}: needs arrays 'weights' and 'names' (has: {', '.join(sorted(files)) or 'none'})")
            W, names = np.asarray(z["weights"], float), [str(n) for n in np.atleast_1d(z["names"])]
            arena = str(z["arena"]) if "arena" in files else None
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 -- any unreadable file is one line of input error
        raise InputError(f"{p}: not a readable .npz file: {' '.join(str(exc).split())}") from None
    if W.ndim not in (2, 3) or len(W) != len(names):
        raise InputError(f"{p}: 'weights' must be (T, A*F) or (T, A, F) with one name per row, got "
                         f"{W.shape} and {len(names)} names")
    return W, names, arena


# ---------------------------------------------------------------------------- report
def write_source_report(result: dict, out) -> list[Path]:
    """:func:`source_report_files`, written; their paths."""
    return write_files(source_report_files(result, out))


def source_report_files(result: dict, out) -> list:
    """``source_check.png`` (reach rates, Wilson 95 %), ``source_check.csv`` (what it plots),
    ``source_check_episodes.csv`` and ``source_check.json``, to write (:func:`evobot_sim.results.write_files`)."""
    from evobot_sim import plots  # matplotlib: when the figure is drawn (evobot_sim.commands)

    out = Path(out)
    names = list(result["tasks"])
    fig, ax = plots.plt.subplots(figsize=(1.2 + 1.3 * len(names), 3.2))
    rows = []
    for i, pol in enumerate(POLICIES):
        rate = np.array([result["tasks"][n][pol]["reach_rate"] for n in names])
        ci = np.array([result["tasks"][n][pol]["reach_ci95_wilson"] for n in names]).reshape(-1, 2)
        ax.bar(np.arange(len(names)) + 0.4 * i, rate, 0.4, yerr=[rate - ci[:, 0], ci[:, 1] - rate], capsize=3,
               label=f"{pol} weights", color=("tab:blue", "tab:gray")[i])
        for n in names:
            t = result["tasks"][n][pol]
            rows.append([n, pol, t["reach_rate"], *t["reach_ci95_wilson"], t["mean_return"], t["mean_steps_to_goal"],
                         t["starts"]])
    ax.set_xticks(np.arange(len(names)) + 0.2, names)
    ax.set_ylim(0, 1.05), ax.set_ylabel("goal-reach rate (95% Wilson)")
    c = result["config"]
    how = "greedy among safe actions" if c.get("mask_unsafe") else "frozen greedy source policies"
    ax.set_title(f"{how}, {c['n_starts']} starts x {c['horizon_s']:g} s", fontsize=8)
    ax.legend(fontsize=7)
    header = ["task", "policy", "reach_rate", "wilson_lo", "wilson_hi", "mean_return", "mean_steps_to_goal", "starts"]
    episodes = ["task", "policy", "start", "x0", "y0", "yaw0", "reached", "steps", "return", "close_share",
                "held_share"]
    return [Plot(fig, out / "source_check.png", (Table(out / "source_check.csv", header, rows),
                                                 Table(out / "source_check_episodes.csv", episodes, result["episodes"]))),
            Json(out / "source_check.json", {k: v for k, v in result.items() if k != "episodes"})]
