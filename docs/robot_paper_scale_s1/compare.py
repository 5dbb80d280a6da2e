"""The paper-scale robot study on several exploration seeds (docs/results_robot.md): its tables, side by side.

Usage: python docs/robot_paper_scale_s1/compare.py [DIR ...]
(default: docs/robot_paper_scale, docs/robot_paper_scale_s1 and, if present, docs/robot_paper_scale_s2 —
seeds 0, 1, 2).  Prints markdown; writes compare.csv (every SOM-advice difference of every seed) into
docs/robot_paper_scale_s1.
"""
import csv
import json
import sys
from pathlib import Path

DEFAULT = [Path("docs/robot_paper_scale"), Path("docs/robot_paper_scale_s1"), Path("docs/robot_paper_scale_s2")]
dirs = [Path(d) for d in sys.argv[1:]] or [d for d in DEFAULT if (d / "summary.json").exists()]
LABEL = {"som_advice": "SOM advice", "epsilon_greedy": "ε-greedy", "greedy": "greedy (ε = 0)",
         "unrelated_kb": "unrelated knowledge base", "som_advice_td": "TD-selected advice", "sfql": "SFQL",
         "gpi_advice": "GPI advice"}
MEASURES = ("return", "goals", "penalised")


def label(a: str) -> str:
    return LABEL.get(a, a.replace("fixed_source:", "fixed source "))


def diffs(d: Path) -> dict:
    out = {}
    for r in csv.DictReader(open(d / "transfer.csv")):
        if r["base"] == "som_advice":
            out[(r["other"], r["target"], r["measure"])] = (float(r["diff_base_minus_other"]), float(r["ci95"]), r["verdict"])
    return out


def fmt(v, digits=0):
    if v is None:
        return "—"
    m, h, verdict = v
    t = f"{m:+,.{digits}f} ± {h:,.{digits}f}"
    return f"**{t}**" if verdict != "n.s." else t


summ = [json.loads((d / "summary.json").read_text()) for d in dirs]
seeds = [s["config"]["seed"] for s in summ]
D = [diffs(d) for d in dirs]
R = [s["results"] for s in summ]
targets = sorted({k[1] for dd in D for k in dd})
others = sorted({k[0] for dd in D for k in dd},
                key=lambda a: (a.startswith(("sfql", "gpi")), a.startswith("fixed"), a))
sl = " / ".join(map(str, seeds))
print("| arm | " + " | ".join(f"{t} return (seed {sl}) | {t} goals" for t in targets) + " |")
print("|---|" + "---|---|" * len(targets))
for a in ["som_advice"] + others:
    cells = []
    for t in targets:
        rs = [r.get(t, {}).get(a) for r in R]
        cells.append(" / ".join("—" if x is None else f"{x['mean_return']:,.0f} ± {x['ci95']:,.0f}" for x in rs))
        cells.append(" / ".join("—" if x is None else f"{x['goals_per_run']:.1f}" for x in rs))
    print(f"| {label(a)} | " + " | ".join(cells) + " |")
print()
print("| target | SOM advice minus | " + " | ".join(f"{m}, seed {s}" for m in MEASURES for s in seeds) + " |")
print("|---|---|" + "---|" * (len(MEASURES) * len(seeds)))
rows = []
for a in others:
    for t in targets:
        c = [[dd.get((a, t, m)) for m in MEASURES] for dd in D]
        cells = [fmt(c[i][j], 1 if m == "goals" else 0) for j, m in enumerate(MEASURES) for i in range(len(D))]
        print(f"| {t} | {label(a)} | " + " | ".join(cells) + " |")
        for seed, vals in zip(seeds, c):
            rows += [[seed, t, a, m, *v] for m, v in zip(MEASURES, vals) if v is not None]
with open(Path("docs/robot_paper_scale_s1") / "compare.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["seed", "target", "other", "measure", "som_advice_minus_other", "ci95", "verdict"])
    w.writerows(rows)
