"""The robot study's report, one entry point (:func:`write_report`): every file of its folder after the runs.

The parts are each handed the values they read (the targets, every arm's runs, ...) rather
than the study's configuration, and each returns what it says and the files that show it
(figures with CSVs of exactly what they plot, tables, JSON, bytes; :mod:`evobot_sim.results`):
the checks' reports (arena, source policies, the positive controls'), where the tasks were
found, the knowledge base, returns, learning curves, the verdicts
(:mod:`.transfer_verdicts`), the power of the comparisons (:mod:`.power`), the "eval" and
"starts" protocols' tables (:mod:`.evaluation`, :mod:`.controlled_starts`), the SF arms'
(:mod:`.sfql_verdicts`), the checks' reach against distance (:mod:`.reach_distance`) and the
replay's video and frames (:mod:`.replay`).  The entry point writes those files at once,
then ``summary.json``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from agents.similarity import cosine_to_rows
from agents.som.retention import retention_summary

from evobot_sim import plots
from evobot_sim.results import Plot, Table, mean_ci95, versions, write_files, write_summary
from evobot_sim.studies.arena_check import arena_report_files
from evobot_sim.studies.controlled_starts import starts_table
from evobot_sim.studies.evaluation import EVAL_MEASURES, eval_measure
from evobot_sim.studies.planner_check import planner_report_files
from evobot_sim.studies.power import power_table, visibility
from evobot_sim.studies.reach_distance import reach_by_distance
from evobot_sim.studies.replay import replay_files
from evobot_sim.studies.robot_config import SFQL
from evobot_sim.studies.sfql_verdicts import sfql_verdicts
from evobot_sim.studies.source_check import source_report_files
from evobot_sim.studies.transfer_verdicts import transfer_verdicts

__all__ = ["PAPER", "arm_of", "check_files", "write_report"]

PAPER = ("Paper (Fig. of robot results): all average returns are negative; SOM-based exploration "
         "accumulates a higher average return than ε-greedy on T1, T2 and T3 (ε = 0.7, 10 runs of 300 s).")


def arm_of(kwargs: dict, names) -> str:
    """A target run's arm: its strategy, or ``fixed_source:<source>`` for the fixed-source control."""
    src = kwargs.get("source", -1)
    return kwargs["strategy"] if src < 0 else f"fixed_source:{names[src]}"


def write_report(cfg, out: Path, layout, names, explored, kb, jobs, results, arena, checked: dict, replay,
                 facts: dict) -> dict:
    """The study's report in ``out`` and its ``summary.json``; returns the summary.

    ``jobs`` / ``results``: the target runs; ``arena``: the arena check; ``checked``: every other check's result
    by summary key (:meth:`evobot_sim.studies.study_checks.StudyChecks.results`); ``replay``: the replay job's
    result (None: none ran); ``facts``: what the study says of its own run (wall time, workers, ...), put in the
    summary after the report's entries and before the checks'.
    """
    targets = list(cfg.targets)
    arms = list(dict.fromkeys(arm_of(j.kwargs, names) for j in jobs))  # the arms that ran
    by = {(arm_of(j.kwargs, names), j.kwargs["run"]): r for j, r in zip(jobs, results)}
    runs = {a: [by[(a, r)] for r in range(cfg.runs) if (a, r) in by] for a in arms}
    seen, W = explored["seen_at"], explored["weights"]
    checks, files = check_files(out, arena, checked)
    sims = cosine_to_rows(W, kb.nodes) if len(W) else np.zeros((0, 0))  # (N, K): every node to every source
    node_source = sims.argmax(axis=1) if len(W) else np.zeros(0, int)  # (N,) each node's most similar source
    map_summary, map_files = _som_map(out, names, sims, kb) if len(W) else (None, [])
    table, returns_files = _returns(out, targets, arms, runs, cfg.run_s)
    transfer, transfer_files = transfer_verdicts(out, targets, runs, layout, names, node_source, cfg.run_s,
                                                 cfg.control_hz)
    power, power_files = power_table(out, targets, runs, cfg.protocol, cfg.control_hz)  # gains over eps-greedy, MDD
    extra = {"power": power, "power_visibility": visibility(power)}  # can the measures see the positive controls?
    files += [_clusters(out, layout, names, seen, cfg.explore_s), *map_files, *returns_files,
              _curves(out, targets, arms, runs, cfg.steps(cfg.run_s), cfg.control_hz), *transfer_files, *power_files]
    if cfg.protocol == "eval":
        extra["evaluation"], eval_file = _eval_table(out, targets, runs, cfg.control_hz)
        files.append(eval_file)
    if cfg.protocol == "starts":
        extra["controlled_starts"], starts_file = starts_table(out, targets, runs)
        files.append(starts_file)
    if any(s in SFQL for s in arms):  # jump-start and the psi fit's time
        extra["sfql"], sfql_files = sfql_verdicts(out, targets, runs, explored, cfg.run_s, cfg.control_hz)
        files += sfql_files
    extra["reach_distance"], reach_files = reach_by_distance(checked, layout, out)  # reach against path length
    media, media_files = replay_files(out, replay)
    write_files([*files, *reach_files, *media_files])
    summary = {**extra, "study": "robot", "config": cfg.to_dict(),
               "source_tasks": dict(zip(names, explored["patterns"].tolist())),
               "exploration_steps": int(explored["steps"]),
               "exploration_goal_steps": {name: int((seen[:, 2] == k).sum()) for k, name in enumerate(names)},
               "source_learning_s": float(explored["fqi_seconds"]) if "fqi_seconds" in explored else None,
               "results": table, "paper": PAPER, "som_map": map_summary, "transfer": transfer,
               "media": media, "versions": versions(), "files": sorted(p.name for p in out.iterdir() if p.is_file()),
               **facts, "kb_retention": retention_summary(kb), "kb_nodes": int(kb.n_nodes), **checks}
    write_summary(out, summary)
    return summary


def check_files(out: Path, arena, checked: dict) -> tuple[dict, list]:
    """The arena check's and every check of ``checked``'s summary entries, and their files to write (the source
    check's into ``out``, each positive control's into its own folder)."""
    files = arena_report_files([arena], out)
    src = checked["source_check"]
    if src is not None:
        files += source_report_files(src, out)
    controls = {k: v for k, v in checked.items() if k != "source_check"}
    for name, res in controls.items():
        report = source_report_files if res.get("check") == "source_policy" else planner_report_files
        files += report(res, out / name)
    entries = {"arena_check": arena.summary(),
               "source_check": ({k: v for k, v in src.items() if k != "episodes"} if src is not None else
                                {"verdict": "no source task to check", "transfer_evaluable": False})}
    return {**entries, **{name: {k: v for k, v in res.items() if k != "episodes"} for name, res in controls.items()}}, files


def _arena(ax, layout) -> None:
    ax.add_patch(plots.plt.Rectangle((0, 0), layout.width, layout.height, fill=False, lw=2))
    for b in layout.obstacles:
        ax.add_patch(plots.plt.Rectangle(np.asarray(b.center) - np.asarray(b.size) / 2, *b.size, color="0.6"))
    for g in layout.goals:
        ax.add_patch(plots.plt.Circle(g.center, g.radius, fill=False, ls="--", color="k"))
        ax.annotate(g.name, g.center, ha="center", va="center", fontsize=8)
    ax.set_xlim(0, layout.width), ax.set_ylim(0, layout.height), ax.set_aspect("equal")


def _clusters(out: Path, layout, names, seen, explore_s: float) -> Plot:
    """``clusters.png`` / ``.csv``: where the exploration found each task (``seen``: x, y, task index)."""
    fig, ax = plots.plt.subplots(figsize=(4.5, 4.5))
    _arena(ax, layout)
    for k, name in enumerate(names):
        pts = seen[seen[:, 2] == k]
        ax.scatter(pts[:, 0], pts[:, 1], s=4, label=f"{name} ({len(pts)})")
    if names:  # no task discovered: no legend to draw
        ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"tasks discovered in {explore_s:.0f} s of random driving", fontsize=9)
    return Plot(fig, out / "clusters.png", (Table(out / "clusters.csv", ["x", "y", "task"],
                                                  [[x, y, names[int(k)]] for x, y, k in seen]),))


def _som_map(out: Path, names, sims, kb) -> tuple[dict, list]:
    """``som_map.png`` / ``.csv``: the knowledge base, each node coloured by its most similar source task."""
    fig, ax = plots.plt.subplots(figsize=(4.5, 4))
    plots.som_map(ax, sims, kb.side, names)
    ax.set_title(f"knowledge base: {kb.side}x{kb.side} nodes, {sims.shape[1]} source tasks", fontsize=9)
    plot = Plot(fig, out / "som_map.png",
                (Table(out / "som_map.csv", ["node", "best_task", "cosine"] + [f"cos_{n}" for n in names],
                       [[i, names[int(sims[i].argmax())], sims[i].max(), *sims[i]] for i in range(len(sims))]),))
    return {"side": kb.side, "nodes": kb.n_nodes,
            "best_node_cosine_per_task": dict(zip(names, sims.max(axis=0).round(4).tolist()))}, [plot]


def _get(res: dict, key: str, k: int) -> float:
    """``res[key][k]`` as a float, NaN where a (cached, older) result lacks the key."""
    return float(res[key][k]) if key in res else float("nan")


def _mean_or_none(values: list[float], digits: int = 4) -> float | None:
    """The mean of the finite values (rounded), None if there are none (e.g. no advised step)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return round(float(v.mean()), digits) if len(v) else None


def _returns(out: Path, targets, arms, runs: dict, run_s: float) -> tuple[dict, list]:
    """The results table by target and arm; ``runs.csv`` (every run) and ``returns.png`` / ``.csv`` (the mean
    return per target and arm, 95 % CI)."""
    rows, table = [], {t: {} for t in targets}
    for s in arms:
        for r, res in enumerate(runs[s]):
            for k, t in enumerate(targets):
                rows.append([s, r, t, res["return"][k], int(res["goals"][k]), res["advice_share"][k], res["winner_cos"][k],
                             _get(res, "advice_differs_share", k), int(res["steps"][k]) if "steps" in res else ""])
        for k, t in enumerate(targets):
            ret = np.array([res["return"][k] for res in runs[s]])
            mu, hw = mean_ci95(ret)
            table[t][s] = {"mean_return": round(mu, 1), "ci95": round(hw, 1), "runs": len(ret),
                           "goals_per_run": round(float(np.mean([res["goals"][k] for res in runs[s]])), 2)
                           if runs[s] else None,
                           "advice_share": round(float(np.mean([res["advice_share"][k] for res in runs[s]])), 4)
                           if runs[s] else None,
                           # over advised steps: the advice differed from the agent's own greedy action
                           "advice_differs_share": _mean_or_none([_get(res, "advice_differs_share", k)
                                                                  for res in runs[s]]),
                           "steps_per_run": _mean_or_none([_get(res, "steps", k) for res in runs[s]], 1),
                           # som_advice_kb_update: knowledge-base nodes when the target starts, and the
                           # worst stored task's best cosine after the target joined the knowledge base
                           "kb_nodes": _mean_or_none([_get(res, "kb_nodes", k) for res in runs[s]], 2),
                           "kb_min_cos_after_add": _mean_or_none([_get(res, "kb_min_cos", k) for res in runs[s]])}
    runs_csv = Table(out / "runs.csv", ["strategy", "run", "target", "return", "goals_reached", "advice_share",
                                        "mean_winner_cosine", "advice_differs_share", "steps"], rows)

    fig, ax = plots.plt.subplots(figsize=(5, 3.2))
    width = 0.8 / max(1, len(arms))
    bar_rows = []
    for i, s in enumerate(arms):
        mu = [table[t].get(s, {}).get("mean_return", np.nan) for t in targets]
        hw = [table[t].get(s, {}).get("ci95", np.nan) for t in targets]
        ax.bar(np.arange(len(targets)) + i * width, mu, width, yerr=hw, capsize=3, label=s, color=plots.COLOURS.get(s))
        bar_rows += [[t, s, m, h] for t, m, h in zip(targets, mu, hw)]
    ax.set_xticks(np.arange(len(targets)) + width * (len(arms) - 1) / 2, targets)
    ax.set_ylabel(f"return over {run_s:.0f} s (mean, 95% CI)")
    ax.legend(fontsize=8)
    ax.set_title("paper: all negative, SOM advice higher on every target", fontsize=8)
    return table, [runs_csv, Plot(fig, out / "returns.png",
                                  (Table(out / "returns.csv", ["target", "strategy", "mean_return", "ci95"], bar_rows),))]


def _curves(out: Path, targets, arms, runs: dict, n_steps: int, control_hz: float) -> Plot:
    """``curves.png`` / ``.csv``: the cumulative return over a run, mean ± std over runs, per target and arm."""
    t_s = np.arange(1, n_steps + 1) / control_hz
    fig, axes = plots.plt.subplots(1, len(targets), figsize=(3.3 * len(targets), 3), squeeze=False, sharey=True)
    curve_rows = []
    for k, t in enumerate(targets):
        for s in arms:
            cur = np.array([res["curve"][k] for res in runs[s]])
            if len(cur):
                plots.curves(axes[0, k], t_s, cur, s, plots.COLOURS.get(s))
                with np.errstate(all="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # no episode ended yet: NaN
                    m = np.nanmean(cur, axis=0)
                curve_rows += [[t, s, ts, mv] for ts, mv in zip(t_s[::3], m[::3])]
        axes[0, k].set_title(t, fontsize=9), axes[0, k].set_xlabel("time (s)")
    axes[0, 0].set_ylabel("cumulative return")
    axes[0, -1].legend(fontsize=8)
    return Plot(fig, out / "curves.png",
                (Table(out / "curves.csv", ["target", "strategy", "time_s", "mean_cumulative_return"], curve_rows),))


def _eval_table(out: Path, targets, runs: dict, control_hz: float) -> tuple[dict, Table]:
    """Per target and arm: the share of evaluation starts reached at each point and the measures' means (95 %
    CI); ``evaluation.csv`` (one row per arm, target and point)."""
    table, rows = {}, []
    for k, t in enumerate(targets):
        table[t] = {}
        for a, arm_runs in runs.items():
            res = [r for r in arm_runs if "eval_reached" in r]
            if not res:
                continue
            share = np.array([np.asarray(r["eval_reached"][k]).mean(axis=1) for r in res])  # (runs, P)
            at = np.asarray(res[0]["eval_at_s"])
            e = table[t][a] = {"at_s": at.tolist(), "reach_share": share.mean(axis=0).round(4).tolist()}
            for m in EVAL_MEASURES:
                mu, hw = mean_ci95(np.array([eval_measure(r, m, k, control_hz) for r in res]))
                e[m] = [round(mu, 3), round(hw, 3) if np.isfinite(hw) else None]
            rows += [[a, t, float(at[p]), float(share[:, p].mean()), len(res)] for p in range(len(at))]
    return table, Table(out / "evaluation.csv", ["arm", "target", "time_s", "mean_reach_share", "runs"], rows)
