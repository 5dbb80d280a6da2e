"""Figure 4 with SFQL at the small scale: SFQL − SOM advice (AUC, 95 % Welch) per task and ε, and the three AUCs,
from ``sweep.json`` of ``evobot-sim paper2d sweep --runs 10 --episodes 100 --max-steps 2000 --sfql --engine numba``.
Usage: ``sweep_table.py sweep.json`` (markdown on stdout)."""
import json, sys
d = json.load(open(sys.argv[1]))
eps = [str(e) for e in d["epsilons"]]
for name, key in (("sfql", "auc_som_minus_sfql"), ("sfql_oracle_w", "auc_som_minus_sfql_oracle_w")):
    print(f"\n**{name} − SOM advice** (AUC; below: {name} / SOM advice / ε-greedy)\n")
    print("| task | " + " | ".join(f"ε = {e}" for e in eps) + " |\n|---|" + "---|" * len(eps))
    for t, row in d[key].items():
        cells = []
        for e in eps:
            r, g = row[e], d["auc_som_minus_egreedy"][t][e]
            x = f"{-r['diff']:+.0f} ± {r['diff_ci95']:.0f}"
            cells.append((f"**{x}**" if abs(r["diff"]) > r["diff_ci95"] else x)
                         + f" ({r['auc_b']:.0f} / {r['auc_a']:.0f} / {g['auc_b']:.0f})")
        print(f"| {t} | " + " | ".join(cells) + " |")
