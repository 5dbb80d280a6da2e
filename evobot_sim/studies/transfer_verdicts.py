"""Does stored knowledge of a goal help a new task on the robot?  The robot study's verdicts.

For every target, SOM advice (and the TD-selected advice, where it ran) against every
other arm of the study — ε-greedy, greedy, the unrelated-knowledge control and each
fixed source — in return, goals reached and penalised steps per run (:data:`MEASURES`): the difference of the means with
its 95 % Welch interval (runs are independent).  "SOM advice transfers goal knowledge"
needs it to beat the unrelated-knowledge control, not only ε-greedy: a knowledge base of
goals nowhere near the target can still teach the robot to keep away from walls.

The selection signal: at every advised step the winner node and its cosine to the
target's weights (Algorithm 2, line 3) are recorded.  Reported per advised arm: the
winner cosine over time (``winner_cosine.csv`` / ``.png``) and the share of advised
steps whose winner is "the nearest source" — the node's most similar source task
(cosine to the sources' learned weights) is the source whose goal lies nearest the
target's goal — against the share of nodes that map to it (what a blind pick gets).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from evobot_sim import plots
from evobot_sim.robot.reward import CLOSE_PENALTY
from evobot_sim.results import Plot, Table, mean_ci95, welch_ci95

__all__ = ["BASES", "MEASURES", "difference", "transfer_measure", "transfer_verdicts"]

BASES = ("som_advice", "som_advice_td", "sfql", "sfql_oracle_w", "gpi_advice", "sfql_frozen")  # sfql*, gpi_advice: successor features
#: per run and target: the return, the goals reached, and the penalised steps (−100: close to an obstacle or held
#: by the gating).  Every run has the same number of steps, so a return difference is exactly
#: 110 · Δgoals − 90 · Δpenalised: it says whether an arm gained by reaching goals or by keeping off the walls.
MEASURES = ("return", "goals", "penalised")
_BIN_S = 30.0


def transfer_measure(run: dict, measure: str, k: int) -> float:
    """One of :data:`MEASURES` of a run's target ``k``."""
    if measure == "penalised":
        r = np.asarray(run["rewards"][k])
        return float((r == CLOSE_PENALTY).sum())
    return float(run[measure][k])


def difference(a: np.ndarray, b: np.ndarray) -> dict:
    """mean(a) − mean(b) of two arms' per-run values, its 95 % Welch half-width and the verdict."""
    d = float(np.mean(a) - np.mean(b)) if len(a) and len(b) else float("nan")
    hw = welch_ci95(a, b)
    above = bool(np.isfinite(hw) and d - hw > 0)
    below = bool(np.isfinite(hw) and d + hw < 0)
    return {"diff": round(d, 2), "ci95": round(hw, 2), "verdict": "higher" if above else "lower" if below else "n.s."}


def _nearest_source(layout, target: str, names) -> str | None:
    goals = {g.name: g.center for g in layout.goals}
    have = [n for n in names if n in goals]
    if target not in goals or not have:
        return None
    return min(have, key=lambda n: math.dist(goals[n], goals[target]))


def transfer_verdicts(out: Path, targets, runs: dict, layout, names, node_source, run_s: float,
                      control_hz: float) -> tuple[dict, list]:
    """Differences of every base arm against every other, the selection signal; the files in ``out`` that show
    them (transfer.csv, winner_cosine.*, return_split.*).

    ``runs``: every arm's runs; ``node_source``: each knowledge-base node's most similar source (index into
    ``names``); ``run_s`` at ``control_hz``: a run's length.
    """
    targets = list(targets)
    rows, verdicts = [], {}
    for base in [b for b in BASES if runs.get(b)]:
        verdicts[base] = {}
        for k, t in enumerate(targets):
            v = verdicts[base][t] = {}
            for other in runs:
                if other == base or not runs.get(other):
                    continue
                entry = {}
                for measure in MEASURES:
                    a = np.array([transfer_measure(r, measure, k) for r in runs[base]], float)
                    b = np.array([transfer_measure(r, measure, k) for r in runs[other]], float)
                    entry[measure] = difference(a, b)
                    rows.append([base, other, t, measure, entry[measure]["diff"], entry[measure]["ci95"],
                                 entry[measure]["verdict"]])
                v[other] = entry
    table = Table(out / "transfer.csv", ["base", "other", "target", "measure", "diff_base_minus_other", "ci95",
                                         "verdict"], rows)
    signal, signal_plot = _selection_signal(out, targets, runs, layout, names, node_source, run_s, control_hz)
    answers = _answers(verdicts, targets)
    return ({"differences": verdicts, "selection": signal, "answers": answers},
            [table, signal_plot, *_plot_split(out, verdicts, answers)])


def _plot_split(out: Path, verdicts: dict, answers: dict) -> list[Plot]:
    """``return_split.png`` / ``.csv``: SOM advice minus every other arm, the return difference and its two parts
    (none without such a difference)."""
    per_t = answers.get("som_advice", {})
    targets = [t for t in per_t if per_t[t]["gain_over"]]
    if not targets:
        return []
    rows = []
    fig, axes = plots.plt.subplots(1, len(targets), figsize=(3.7 * len(targets), 3.6), sharey=True, squeeze=False)
    for ax, t in zip(axes[0], targets):
        g, d = per_t[t]["gain_over"], verdicts["som_advice"][t]
        others = list(g)
        x = np.arange(len(others))
        ax.bar(x, [g[o]["from_penalties"] for o in others], color="#1f77b4", label="from penalised steps (−90 × Δ)")
        ax.bar(x, [g[o]["from_goals"] for o in others], color="#ff7f0e", alpha=0.8, label="from goals (+110 × Δ)")
        ax.errorbar(x, [g[o]["return"] for o in others], yerr=[d[o]["return"]["ci95"] for o in others], fmt="k.",
                    capsize=3, label="return difference, 95 % Welch CI")
        ax.axhline(0, color="grey", lw=0.7)
        ax.set_xticks(x, [o.replace("fixed_source:", "fixed ").replace("_", " ") for o in others], rotation=60,
                      fontsize=7, ha="right")
        ax.set_title(f"SOM advice − other arm, {t}", fontsize=9)
        rows += [[t, o, g[o]["return"], d[o]["return"]["ci95"], g[o]["from_goals"], d[o]["goals"]["diff"],
                  d[o]["goals"]["ci95"], g[o]["from_penalties"], d[o]["penalised"]["diff"], d[o]["penalised"]["ci95"]]
                 for o in others]
    axes[0, 0].set_ylabel("return over a run")
    axes[0, -1].legend(fontsize=7)
    return [Plot(fig, out / "return_split.png",
                 (Table(out / "return_split.csv", ["target", "other", "return_diff", "return_ci95", "from_goals",
                                                   "goals_diff", "goals_ci95", "from_penalties", "penalised_diff",
                                                   "penalised_ci95"], rows),))]


def _answers(verdicts: dict, targets) -> dict:
    """Per base arm and target: does it beat ε-greedy, greedy, the unrelated control, every fixed source?"""
    out = {}
    for base, per_t in verdicts.items():
        out[base] = {}
        for t in targets:
            v = per_t.get(t, {})

            def beats(other: str):
                e = v.get(other)
                return None if e is None else e["return"]["verdict"] == "higher" or e["goals"]["verdict"] == "higher"

            fixed = [o for o in v if o.startswith("fixed_source:")]
            out[base][t] = {"beats_epsilon_greedy": beats("epsilon_greedy"), "beats_greedy": beats("greedy"),
                            "beats_unrelated_kb": beats("unrelated_kb"),
                            "beats_every_fixed_source": (all(beats(o) for o in fixed) if fixed else None),
                            "gain_over": {o: _split(e) for o, e in v.items() if "penalised" in e}}
    return out


def _split(e: dict) -> dict:
    """A return difference as its two exact parts (:data:`MEASURES`): +110 per goal, −90 per penalised step."""
    return {"return": e["return"]["diff"], "from_goals": round(110.0 * e["goals"]["diff"], 1),
            "from_penalties": round(-90.0 * e["penalised"]["diff"], 1)}


def _selection_signal(out: Path, targets, runs: dict, layout, names, node_source, run_s: float,
                      control_hz: float) -> tuple[dict, Plot]:
    n = int(round(run_s * control_hz))  # a run's control steps (RobotStudyConfig.steps)
    bins = max(1, int(round(run_s / _BIN_S)))
    edges = np.linspace(0, n, bins + 1).astype(int)
    rows, summary = [], {}
    fig, axes = plots.plt.subplots(1, len(targets), figsize=(3.3 * len(targets), 3), squeeze=False, sharey=True)
    for arm, res in runs.items():
        if not res or "trace_cos" not in res[0]:
            continue
        summary[arm] = {}
        for k, t in enumerate(targets):
            cos = np.array([r["trace_cos"][k] for r in res])  # (runs, n), NaN where not advised
            win = np.array([r["trace_winner"][k] for r in res])
            means = []
            for b in range(bins):
                seg = cos[:, edges[b]:edges[b + 1]]
                m = float(np.nanmean(seg)) if np.isfinite(seg).any() else float("nan")
                means.append(m)
                rows.append([arm, t, (edges[b] + edges[b + 1]) / 2 / control_hz, m, int(np.isfinite(seg).sum())])
            axes[0, k].plot((edges[:-1] + edges[1:]) / 2 / control_hz, means, marker="o", ms=3, label=arm,
                            color=plots.COLOURS.get(arm))
            entry = {"mean_winner_cosine": _r(np.nanmean(cos)) if np.isfinite(cos).any() else None,
                     "first_bin": _r(means[0]), "last_bin": _r(means[-1])}
            near = _nearest_source(layout, t, names)
            if arm in BASES and near is not None and len(node_source):
                adv = win[win >= 0]
                hit = node_source[adv] == names.index(near) if len(adv) else np.zeros(0, bool)
                per_run = [float((node_source[w[w >= 0]] == names.index(near)).mean()) for w in win if (w >= 0).any()]
                m, hw = mean_ci95(np.array(per_run)) if per_run else (float("nan"), float("nan"))
                entry.update({"nearest_source": near, "winner_is_nearest_share": _r(hit.mean()) if len(hit) else None,
                              "winner_is_nearest_ci95": _r(hw),
                              "chance_share": _r(float((node_source == names.index(near)).mean()))})
            summary[arm][t] = entry
    for k, t in enumerate(targets):
        axes[0, k].set_title(t, fontsize=9)
        axes[0, k].set_xlabel("time (s)")
    axes[0, 0].set_ylabel("winner cosine c(w_T, w_s*)")
    if summary:
        axes[0, -1].legend(fontsize=7)
    return summary, Plot(fig, out / "winner_cosine.png",
                         (Table(out / "winner_cosine.csv", ["arm", "target", "time_s", "mean_winner_cosine",
                                                            "advised_steps"], rows),))


def _r(x, digits: int = 4):
    x = float(x)
    return round(x, digits) if math.isfinite(x) else None
