import json, sys
import numpy as np
s = json.load(open(sys.argv[1]))
def f(x, nd=3):
    m, h = x
    if m is None or (isinstance(m, float) and np.isnan(m)):
        return "–"
    return f"{m:.{nd}f}" + ("" if h is None or np.isnan(h) else f" ± {h:.{nd}f}")
print("| rule | seeds | final nodes | worst ever | final mean | k-means min, same K | fixed SOM min, same K | fixed SOM mean | ms per add |")
print("|---|---|---|---|---|---|---|---|---|")
for k, d in s.items():
    print(f"| {k} | {d['seeds']} | {f(d['final_nodes'],1)} | {f(d['worst_ever'])} | {f(d['final_mean'])} | {f(d['kmeans_min_same_K'])} | "
          f"{f(d['fixed_som_min_same_K'])} | {f(d['fixed_som_mean_same_K'])} | {d['ms_per_add'][0]:.0f} |")
print()
for k, d in s.items():
    print(k, "nodes", d["nodes_per_seed"], "worst", d["worst_ever_per_seed"])
