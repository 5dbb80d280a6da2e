"""What the robot study's report says of its successor-feature arms (:mod:`.robot_sfql`).

``sfql.csv``: every SF arm minus every other arm in return, goals, penalised steps and the
**jump-start** — the sum of the target's rewards over the first :data:`JUMPSTART_S` = 60 s
(180 control steps) of its run, from the fresh world's first step, across re-placements at
the goal (the robot has no episodes of fixed length) — with 95 % Welch intervals, and the ψ
fit's time against the exploration's wall time; and ``sfql_robot.png`` with its CSVs
(:func:`sfql_figure`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evobot_sim import plots
from evobot_sim.results import Plot, Table
from evobot_sim.studies.robot_config import SFQL
from evobot_sim.studies.transfer_verdicts import difference, transfer_measure

__all__ = ["JUMPSTART_S", "jumpstart", "sfql_figure", "sfql_verdicts"]

JUMPSTART_S = 60.0


def jumpstart(run: dict, k: int, control_hz: float) -> float:
    """The target's return over the first :data:`JUMPSTART_S` seconds of the run (module docstring)."""
    return float(np.nansum(np.asarray(run["rewards"][k])[:int(round(JUMPSTART_S * control_hz))]))


def sfql_verdicts(out: Path, targets, runs: dict, explored: dict, run_s: float, control_hz: float
                  ) -> tuple[dict, list]:
    """Every SF arm − every other arm of ``runs`` (its runs, by arm; return, goals, penalised, jump-start; 95 %
    Welch) and the ψ fit's times from ``explored``; the files in ``out``: ``sfql.csv`` and the figure over runs of
    ``run_s`` seconds."""
    rows, diffs = [], {}
    for base in [a for a in SFQL if runs.get(a)]:
        diffs[base] = {}
        for k, t in enumerate(targets):
            diffs[base][t] = {}
            for other in [a for a in runs if a != base and runs.get(a)]:
                e = diffs[base][t][other] = {}
                for m in ("return", "goals", "penalised", "jumpstart"):
                    x, y = (np.array([jumpstart(r, k, control_hz) if m == "jumpstart" else transfer_measure(r, m, k)
                                      for r in runs[a]], float) for a in (base, other))
                    e[m] = difference(x, y)
                    rows.append([base, other, t, m, e[m]["diff"], e[m]["ci95"], e[m]["verdict"]])
    table = Table(out / "sfql.csv", ["base", "other", "target", "measure", "diff_base_minus_other", "ci95", "verdict"],
                  rows)
    gpi = {a: {t: round(float(np.mean([r["advice_share"][k] for r in runs[a]])), 4) for k, t in enumerate(targets)}
           for a in SFQL if runs.get(a)}
    figure = sfql_figure(out, targets, {a: r for a, r in runs.items() if r}, diffs, run_s, control_hz)
    return {"differences": diffs, "jumpstart_s": JUMPSTART_S, "gpi_source_share": gpi,
            "psi_fit_s": round(float(explored.get("sf_seconds", float("nan"))), 2),
            "psi_fit_iterations": int(explored.get("sf_iterations", 0)),
            "psi_fit_converged": bool(explored.get("sf_converged", False)),
            "exploration_wall_s": round(float(explored.get("explore_wall_s", float("nan"))), 2)}, [table, figure]


def sfql_figure(out: Path, targets, runs: dict, diffs: dict, run_s: float, control_hz: float) -> Plot:
    """``sfql_robot.png`` / ``sfql_cumulative.csv`` / ``sfql_differences.csv``: what SFQL does over a run, and its gaps.

    Left column per target: the mean cumulative reward over the run (every arm; the dashed line
    is the jump-start window's end).  Right: every SF arm minus SOM advice, ε-greedy and greedy
    in return, jump-start and the return's two parts (+110 × Δgoals, −90 × Δpenalised), 95 % Welch.
    """
    targets, n = list(targets), int(round(run_s * control_hz))  # a run's control steps (RobotStudyConfig.steps)
    t_s = np.arange(1, n + 1) / control_hz
    fig, axes = plots.plt.subplots(2, len(targets), figsize=(3.8 * len(targets), 7.6), squeeze=False)
    fig.subplots_adjust(hspace=0.45)
    cum_rows, diff_rows = [], []
    for k, t in enumerate(targets):
        ax = axes[0, k]
        for arm, res in runs.items():
            if not res:
                continue
            cum = np.nancumsum(np.array([r["rewards"][k] for r in res], float), axis=1).mean(axis=0)
            ax.plot(t_s, cum, label=arm, color=plots.COLOURS.get(arm), lw=1.2)
            cum_rows += [[t, arm, float(ts), float(v)] for ts, v in zip(t_s[2::3], cum[2::3])]
        ax.axvline(JUMPSTART_S, color="grey", ls="--", lw=0.8)
        ax.set_title(f"{t}: mean cumulative reward", fontsize=9)
        ax.set_xlabel("time (s)")
        ax = axes[1, k]
        bars = [(base, other) for base in diffs for other in ("som_advice", "epsilon_greedy", "greedy")
                if other in diffs[base].get(t, {})]
        x = np.arange(len(bars))
        for i, (m, colour) in enumerate((("return", "k"), ("jumpstart", "#2ca02c"))):
            d = [diffs[b][t][o][m]["diff"] for b, o in bars]
            ci = [diffs[b][t][o][m]["ci95"] for b, o in bars]
            ax.errorbar(x + (i - 0.5) * 0.25, d, yerr=ci, fmt="o", color=colour, capsize=3, ms=4,
                        label="return" if m == "return" else f"jump-start ({JUMPSTART_S:.0f} s)")
        ax.bar(x, [-90.0 * diffs[b][t][o]["penalised"]["diff"] for b, o in bars], 0.5, color="#1f77b4", alpha=0.4,
               label="from penalised steps (−90 × Δ)")
        ax.bar(x, [110.0 * diffs[b][t][o]["goals"]["diff"] for b, o in bars], 0.5, color="#ff7f0e", alpha=0.6,
               label="from goals (+110 × Δ)")
        ax.axhline(0, color="grey", lw=0.7)
        ax.set_xticks(x, [f"{b.replace('_oracle_w', ' true w')} − {o.replace('_', ' ')}" for b, o in bars],
                      rotation=45, ha="right", fontsize=7)
        ax.set_title(f"{t}: SF arm − other arm (95 % Welch)", fontsize=9)
        for b, o in bars:
            e = diffs[b][t][o]
            diff_rows.append([t, b, o] + [v for m in ("return", "jumpstart", "goals", "penalised")
                                         for v in (e[m]["diff"], e[m]["ci95"])])
    axes[0, 0].set_ylabel("cumulative reward")
    axes[1, 0].set_ylabel("difference over a run")
    axes[0, -1].legend(fontsize=7)
    axes[1, -1].legend(fontsize=6)
    return Plot(fig, out / "sfql_robot.png",
                (Table(out / "sfql_cumulative.csv", ["target", "arm", "time_s", "mean_cumulative_reward"], cum_rows),
                 Table(out / "sfql_differences.csv", ["target", "base", "other", "return_diff", "return_ci95",
                                                      "jumpstart_diff", "jumpstart_ci95", "goals_diff", "goals_ci95",
                                                      "penalised_diff", "penalised_ci95"], diff_rows)))
