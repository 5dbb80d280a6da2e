"""Issue 18 at the paper's scale: issue 18's metrics for task 5 (and every task's AUC) in figure 2's sequence, from the cached jobs of
``evobot-sim paper2d returns --full --sfql --out OUT`` (run with the same code: the cache keys hold its version).
Usage: ``table.py OUT STATS.json TASKS_AUC.csv``."""
import json, sys
import numpy as np
from evobot_sim.cli import build_parser
from evobot_sim.commands.paper2d import _study
from evobot_sim.paper2d.study import run_sequences
from evobot_sim.paper2d.sfql_report import METRICS, _KEYS, _q_before, _table, per_run

out = sys.argv[1]
args = build_parser().parse_args(["paper2d", "returns", "--full", "--sfql", "--out", out])
cfg = _study(args)
_, names, merged = run_sequences(cfg, out, 1, False, "process")
k = names.index("task5")
before = _q_before(cfg, "task5")
res = {s: {n: merged[s][cfg.epsilon][n][k] for n in _KEYS if n in merged[s][cfg.epsilon]} for s in cfg.strategies}
runs = {s: per_run(m, before) for s, m in res.items()}
stats, rows = _table(runs)
json.dump({"config": cfg.to_dict(), "learning_order": names, "stats": stats}, open(sys.argv[2], "w"), indent=1, default=float)
for s, st in stats.items():
    print(s, {m: (st[m]["mean"], st[m]["ci95"]) for m in METRICS})
for sf in ("sfql", "sfql_oracle_w"):
    for s, st in stats.items():
        if f"{sf}_minus_this" in st:
            print(sf, "-", s, {m: (v["diff"], v["ci95"]) for m, v in st[f"{sf}_minus_this"].items()})
# every task of the sequence: AUC per strategy, SFQL − SOM advice (Welch)
from evobot_sim.results import mean_ci95, welch_ci95
import csv
rows = []
for kk, name in enumerate(names):
    auc = {s: np.nanmean(merged[s][cfg.epsilon]["evaluation"][kk], axis=1) for s in cfg.strategies}
    for s in cfg.strategies:
        m, h = mean_ci95(auc[s])
        rows.append([name, kk + 1, s, round(m, 1), round(h, 1),
                     round(float(auc[s].mean() - auc["som_advice"].mean()), 1) if s != "som_advice" else "",
                     round(welch_ci95(auc[s], auc["som_advice"]), 1) if s != "som_advice" else ""])
with open(sys.argv[3], "w", newline="") as fh:
    w = csv.writer(fh); w.writerow(["task", "position", "strategy", "auc_mean", "auc_ci95", "minus_som_advice", "ci95"])
    w.writerows(rows)
for r in rows:
    print(r)
