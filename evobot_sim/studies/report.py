"""Write the robot study's report: CSVs of exactly what is plotted, PNGs, an mp4, summary.json."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from agents.io.atomic import atomic_write_bytes
from agents.similarity import cosine_to_rows

from evobot_sim import plots
from evobot_sim.render_panel import SomPanel
from evobot_sim.results import mean_ci95, versions, write_csv, write_plot
from evobot_sim.results import write_summary as _write_summary
from evobot_sim.studies.controlled_starts import starts_table
from evobot_sim.studies.evaluation import EVAL_MEASURES, eval_measure
from evobot_sim.studies.reach_distance import reach_by_distance
from evobot_sim.studies.power import power_table, visibility
from evobot_sim.studies.robot_config import SFQL
from evobot_sim.studies.transfer_verdicts import transfer_verdicts

PAPER = ("Paper (Fig. of robot results): all average returns are negative; SOM-based exploration "
         "accumulates a higher average return than ε-greedy on T1, T2 and T3 (ε = 0.7, 10 runs of 300 s).")


def _arena(ax, layout) -> None:
    ax.add_patch(plots.plt.Rectangle((0, 0), layout.width, layout.height, fill=False, lw=2))
    for b in layout.obstacles:
        ax.add_patch(plots.plt.Rectangle(np.asarray(b.center) - np.asarray(b.size) / 2, *b.size, color="0.6"))
    for g in layout.goals:
        ax.add_patch(plots.plt.Circle(g.center, g.radius, fill=False, ls="--", color="k"))
        ax.annotate(g.name, g.center, ha="center", va="center", fontsize=8)
    ax.set_xlim(0, layout.width), ax.set_ylim(0, layout.height), ax.set_aspect("equal")


def _get(res: dict, key: str, k: int) -> float:
    """``res[key][k]`` as a float, NaN where a (cached, older) result lacks the key."""
    return float(res[key][k]) if key in res else float("nan")


def _mean_or_none(values: list[float], digits: int = 4) -> float | None:
    """The mean of the finite values (rounded), None if there are none (e.g. no advised step)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return round(float(v.mean()), digits) if len(v) else None


def arm_of(kwargs: dict, names) -> str:
    """A target run's arm: its strategy, or ``fixed_source:<source>`` for the fixed-source control."""
    src = kwargs.get("source", -1)
    return kwargs["strategy"] if src < 0 else f"fixed_source:{names[src]}"


def write_report(cfg, out: Path, layout, names, explored, kb, jobs, results) -> dict:
    targets = list(cfg.targets)
    strategies = list(dict.fromkeys(arm_of(j.kwargs, names) for j in jobs))  # the arms that ran

    # 1. where the clusters (tasks) were found
    seen = explored["seen_at"]
    fig, ax = plots.plt.subplots(figsize=(4.5, 4.5))
    _arena(ax, layout)
    for k, name in enumerate(names):
        pts = seen[seen[:, 2] == k]
        ax.scatter(pts[:, 0], pts[:, 1], s=4, label=f"{name} ({len(pts)})")
    if names:  # no task discovered: no legend to draw
        ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"tasks discovered in {cfg.explore_s:.0f} s of random driving", fontsize=9)
    write_plot(fig, out / "clusters.png", (out / "clusters.csv", ["x", "y", "task"],
                                          [[x, y, names[int(k)]] for x, y, k in seen]))

    # 2. the knowledge base, coloured by most similar source task
    W = explored["weights"]
    map_summary = None
    if len(W):
        sims = cosine_to_rows(W, kb.nodes)  # (N, K)
        fig, ax = plots.plt.subplots(figsize=(4.5, 4))
        plots.som_map(ax, sims, kb.side, names)
        ax.set_title(f"knowledge base: {kb.side}x{kb.side} nodes, {len(W)} source tasks", fontsize=9)
        write_plot(fig, out / "som_map.png",
                   (out / "som_map.csv", ["node", "best_task", "cosine"] + [f"cos_{n}" for n in names],
                    [[i, names[int(sims[i].argmax())], sims[i].max(), *sims[i]] for i in range(len(sims))]))
        map_summary = {"side": kb.side, "nodes": kb.n_nodes,
                       "best_node_cosine_per_task": dict(zip(names, sims.max(axis=0).round(4).tolist()))}

    # 3. every run; bar chart of the average return per target and strategy; learning curves
    rows, table = [], {t: {} for t in targets}
    by = {(arm_of(j.kwargs, names), j.kwargs["run"]): r for j, r in zip(jobs, results)}
    for s in strategies:
        runs = [by[(s, r)] for r in range(cfg.runs) if (s, r) in by]
        for r, res in enumerate(runs):
            for k, t in enumerate(targets):
                rows.append([s, r, t, res["return"][k], int(res["goals"][k]), res["advice_share"][k], res["winner_cos"][k],
                             _get(res, "advice_differs_share", k), int(res["steps"][k]) if "steps" in res else ""])
        for k, t in enumerate(targets):
            ret = np.array([res["return"][k] for res in runs])
            mu, hw = mean_ci95(ret)
            table[t][s] = {"mean_return": round(mu, 1), "ci95": round(hw, 1), "runs": len(ret),
                           "goals_per_run": round(float(np.mean([res["goals"][k] for res in runs])), 2) if runs else None,
                           "advice_share": round(float(np.mean([res["advice_share"][k] for res in runs])), 4) if runs else None,
                           # over advised steps: the advice differed from the agent's own greedy action
                           "advice_differs_share": _mean_or_none([_get(res, "advice_differs_share", k) for res in runs]),
                           "steps_per_run": _mean_or_none([_get(res, "steps", k) for res in runs], 1),
                           # som_advice_kb_update: knowledge-base nodes when the target starts, and the
                           # worst stored task's best cosine after the target joined the knowledge base
                           "kb_nodes": _mean_or_none([_get(res, "kb_nodes", k) for res in runs], 2),
                           "kb_min_cos_after_add": _mean_or_none([_get(res, "kb_min_cos", k) for res in runs])}
    write_csv(out / "runs.csv", ["strategy", "run", "target", "return", "goals_reached", "advice_share", "mean_winner_cosine",
                            "advice_differs_share", "steps"], rows)

    fig, ax = plots.plt.subplots(figsize=(5, 3.2))
    width = 0.8 / max(1, len(strategies))
    bar_rows = []
    for i, s in enumerate(strategies):
        mu = [table[t].get(s, {}).get("mean_return", np.nan) for t in targets]
        hw = [table[t].get(s, {}).get("ci95", np.nan) for t in targets]
        ax.bar(np.arange(len(targets)) + i * width, mu, width, yerr=hw, capsize=3, label=s, color=plots.COLOURS.get(s))
        bar_rows += [[t, s, m, h] for t, m, h in zip(targets, mu, hw)]
    ax.set_xticks(np.arange(len(targets)) + width * (len(strategies) - 1) / 2, targets)
    ax.set_ylabel(f"return over {cfg.run_s:.0f} s (mean, 95% CI)")
    ax.legend(fontsize=8)
    ax.set_title("paper: all negative, SOM advice higher on every target", fontsize=8)
    write_plot(fig, out / "returns.png", (out / "returns.csv", ["target", "strategy", "mean_return", "ci95"], bar_rows))

    n = int(round(cfg.run_s * cfg.control_hz))
    t_s = np.arange(1, n + 1) / cfg.control_hz
    fig, axes = plots.plt.subplots(1, len(targets), figsize=(3.3 * len(targets), 3), squeeze=False, sharey=True)
    curve_rows = []
    for k, t in enumerate(targets):
        for s in strategies:
            cur = np.array([by[(s, r)]["curve"][k] for r in range(cfg.runs) if (s, r) in by])
            if len(cur):
                plots.curves(axes[0, k], t_s, cur, s, plots.COLOURS.get(s))
                with np.errstate(all="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # no episode ended yet: NaN
                    m = np.nanmean(cur, axis=0)
                curve_rows += [[t, s, ts, mv] for ts, mv in zip(t_s[::3], m[::3])]
        axes[0, k].set_title(t, fontsize=9), axes[0, k].set_xlabel("time (s)")
    axes[0, 0].set_ylabel("cumulative return")
    axes[0, -1].legend(fontsize=8)
    write_plot(fig, out / "curves.png",
               (out / "curves.csv", ["target", "strategy", "time_s", "mean_cumulative_return"], curve_rows))

    # 4. a short video and a few frames of a target run (greedy on run 0's learned T1 weights)
    som_run = by.get(("som_advice", 0))
    media = _video(cfg, out, som_run or by.get((strategies[0], 0)),
                   panel=(kb, W, names) if som_run is not None and len(W) and not kb.is_empty else None)
    seen_counts = {name: int((seen[:, 2] == k).sum()) for k, name in enumerate(names)}
    transfer = transfer_verdicts(cfg, out, layout, names, explored, kb, strategies, by)
    extra = {"power": power_table(cfg, out, strategies, by)}  # gains over eps-greedy beside their MDD
    extra["power_visibility"] = visibility(extra["power"])  # which measures see the positive controls' gains
    if cfg.protocol == "eval":
        extra["evaluation"] = _eval_table(cfg, out, strategies, by)
    if cfg.protocol == "starts":
        extra["controlled_starts"] = starts_table(cfg, out, strategies, by)
    extra["reach_distance"] = reach_by_distance(out, layout)  # the checks' reach share against the start's path length
    if any(s in SFQL for s in strategies):  # jump-start and the psi fit's time
        from evobot_sim.studies.robot_sfql import sfql_report

        extra["sfql"] = sfql_report(cfg, out, strategies, by, explored)
    return {**extra, "study": "robot", "config": cfg.to_dict(), "source_tasks": dict(zip(names, explored["patterns"].tolist())),
            "exploration_steps": int(explored["steps"]), "exploration_goal_steps": seen_counts,
            "source_learning_s": float(explored["fqi_seconds"]) if "fqi_seconds" in explored else None,
            "results": table, "paper": PAPER, "som_map": map_summary, "transfer": transfer,
            "media": media, "versions": versions(), "files": sorted(p.name for p in out.iterdir() if p.is_file())}


def _eval_table(cfg, out, arms, by) -> dict:
    """Per target and arm: the share of evaluation starts reached at each point and the measures' means (95 %
    CI); writes ``evaluation.csv`` (one row per arm, target and point)."""
    table, rows = {}, []
    for k, t in enumerate(cfg.targets):
        table[t] = {}
        for a in arms:
            res = [by[(a, r)] for r in range(cfg.runs) if (a, r) in by and "eval_reached" in by[(a, r)]]
            if not res:
                continue
            share = np.array([np.asarray(r["eval_reached"][k]).mean(axis=1) for r in res])  # (runs, P)
            at = np.asarray(res[0]["eval_at_s"])
            e = table[t][a] = {"at_s": at.tolist(), "reach_share": share.mean(axis=0).round(4).tolist()}
            for m in EVAL_MEASURES:
                mu, hw = mean_ci95(np.array([eval_measure(r, m, k, cfg.control_hz) for r in res]))
                e[m] = [round(mu, 3), round(hw, 3) if np.isfinite(hw) else None]
            rows += [[a, t, float(at[p]), float(share[:, p].mean()), len(res)] for p in range(len(at))]
    write_csv(out / "evaluation.csv", ["arm", "target", "time_s", "mean_reach_share", "runs"], rows)
    return table


def _video(cfg, out: Path, res, steps: int = 45, panel=None) -> list[str]:
    """A short greedy replay of run 0's learned T1 weights; ``panel`` = (knowledge base, source weights,
    names) for a SOM arm's run: its frames show the map and the winner node of those weights."""
    if res is None or "weights_T1_run0" not in res:
        return []
    from evobot_sim.envs.evobot import EvoBotEnv
    from evobot_sim.render import browser_video, encode_png

    W = np.asarray(res["weights_T1_run0"])
    env = EvoBotEnv(arena=cfg.arena, task=cfg.targets[0], tasks=(), physics=cfg.physics, render_mode="rgb_array",
                    localization_profile=cfg.localization, representation=cfg.representation)
    if panel is not None:
        kb_, W_src, names_ = panel
        env.som_panel = SomPanel.from_weights(kb_.nodes, kb_.side, W_src, names_, winner=kb_.winner(W.ravel())[0])
    _, info = env.reset(seed=cfg.seed)
    written = []
    with browser_video(out, "run", fps=cfg.control_hz, size=env.render_size) as mp4:
        for i in range(steps):
            frame = env.render()
            mp4.write(frame)
            if i % 15 == 0:
                atomic_write_bytes(out / f"frame_{i:03d}.png", encode_png(frame))
                written.append(f"frame_{i:03d}.png")
            _, _, term, trunc, info = env.step(int(np.argmax(W @ info["features"])))
            if term or trunc:
                break
    env.close()
    for other in {"run.mp4", "run.webm"} - {mp4.path.name}:  # an older run's video in the other container
        (out / other).unlink(missing_ok=True)
    return written + [mp4.path.name]


def write_summary(out: Path, summary: dict) -> None:
    _write_summary(out, summary)
