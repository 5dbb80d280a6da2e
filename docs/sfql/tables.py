import json, sys
d = json.load(open(sys.argv[1]))
M = ["before", "after_first", "auc", "online", "steps_per_episode", "share_capped"]
H = "| {} | before learning | after episode 1 | AUC | online return | steps / episode | capped share |\n|---|---|---|---|---|---|---|"
def f(m, h, sign=False):
    return (f"{m:+.4g}" if sign else f"{m:.4g}") + f" ± {h:.3g}"
for st in ("library", "sequence"):
    S = d["settings"][st]
    print(f"=== {st}\n" + H.format("strategy"))
    for s in sorted(S):
        print(f"| {s} | " + " | ".join(f(S[s][m]["mean"], S[s][m]["ci95"]) for m in M) + " |")
    for sf in ("sfql", "sfql_oracle_w", "gpi_advice"):
        print(f"\n**{sf} minus …** (95% Welch CI; bold: the interval excludes 0)\n\n" + H.format("other"))
        for o in sorted(S):
            if o == sf or f"{sf}_minus_this" not in S[o]: continue
            r = S[o][f"{sf}_minus_this"]
            cells = []
            for m in M:
                x = f(r[m]["diff"], r[m]["ci95"], True)
                cells.append(f"**{x}**" if abs(r[m]["diff"]) > r[m]["ci95"] else x)
            print(f"| {o} | " + " | ".join(cells) + " |")
    print()
print("gpi share", d.get("gpi_source_share"))
