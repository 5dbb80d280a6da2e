"""Issue 18/15: the robot's gpi_advice arm — which source GPI advises with, per target; and its differences.

Usage: ``python docs/sfql_robot/gpi_advice.py STUDY_DIR docs/sfql_robot [EARLIER_DIR]`` on the folder of
``evobot-sim study --physics fast --representation tiles_gate --source-learner fqi
--strategies epsilon_greedy som_advice gpi_advice``.  Writes ``gpi_advice.png`` (share of the
advised steps won by each source, per target) with ``gpi_advice.csv`` (what it plots) and
``gpi_advice_differences.csv`` (gpi_advice minus each arm: return, goals, penalised steps,
jump-start; 95 % Welch, from the study's summary.json).  With EARLIER_DIR (an earlier study of
the same seed and configuration, whose SOM advice runs are checked to be identical, so its arms
ran on the same sources): ``gpi_advice_vs_earlier_arms.csv``, gpi_advice minus each of that
study's arms in return and goals (95 % Welch, from both runs.csv).
"""
import csv
import json
import sys
from pathlib import Path

import numpy as np

from evobot_sim import plots
from evobot_sim.runner import _load

study, dest = Path(sys.argv[1]), Path(sys.argv[2])
s = json.load(open(study / "summary.json"))
names = list(s["source_tasks"])
targets = s["config"]["targets"]
won = np.zeros((len(targets), len(names)))
for f in sorted((study / "jobs").glob("*.npz")):
    r = _load(f)
    if r is not None and "advised_by" in r:
        won += r["advised_by"]
share = won / won.sum(axis=1, keepdims=True)
with open(dest / "gpi_advice.csv", "w", newline="") as fh:
    w = csv.writer(fh)
    w.writerow(["target", "source", "advised_steps_won", "share"])
    for k, t in enumerate(targets):
        for j, n in enumerate(names):
            w.writerow([t, n, int(won[k, j]), round(float(share[k, j]), 4)])
with open(dest / "gpi_advice_differences.csv", "w", newline="") as fh:
    w = csv.writer(fh)
    w.writerow(["base", "other", "target", "measure", "diff_base_minus_other", "ci95", "verdict"])
    for t, d in s["sfql"]["differences"]["gpi_advice"].items():
        for other, e in d.items():
            for m, v in e.items():
                w.writerow(["gpi_advice", other, t, m, v["diff"], v["ci95"], v["verdict"]])
fig, ax = plots.plt.subplots(figsize=(5.5, 3.2))
x = np.arange(len(targets))
for j, n in enumerate(names):
    ax.bar(x + (j - 1) * 0.27, share[:, j], 0.27, label=n)
ax.set(xticks=x, xticklabels=targets, ylabel="share of advised steps won", ylim=(0, 1),
       title="GPI advice: which source advises (10 runs x 300 s per target)")
ax.title.set_fontsize(9)
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(dest / "gpi_advice.png", dpi=110)
print(np.round(share, 3).tolist())
if len(sys.argv) > 3:
    from evobot_sim.results import welch_ci95

    def runs(folder):
        d = {}
        for r in csv.DictReader(open(Path(folder) / "runs.csv")):
            d.setdefault((r["strategy"], r["target"]), []).append((int(r["run"]), float(r["return"]),
                                                                    float(r["goals_reached"])))
        return {k: np.array(sorted(v))[:, 1:] for k, v in d.items()}
    new, old = runs(study), runs(sys.argv[3])
    for t in targets:  # the same sources: SOM advice's runs must be identical
        assert np.array_equal(new[("som_advice", t)], old[("som_advice", t)]), t
    with open(dest / "gpi_advice_vs_earlier_arms.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["target", "other", "return_diff", "return_ci95", "goals_diff", "goals_ci95"])
        for t in targets:
            g = new[("gpi_advice", t)]
            for (o, tt), y in sorted(old.items()):
                if tt == t and o not in ("som_advice", "epsilon_greedy"):
                    w.writerow([t, o, round(float(g[:, 0].mean() - y[:, 0].mean())), round(welch_ci95(g[:, 0], y[:, 0])),
                                round(float(g[:, 1].mean() - y[:, 1].mean()), 2), round(welch_ci95(g[:, 1], y[:, 1]), 2)])
