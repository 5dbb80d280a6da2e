"""The paper-scale controls table of docs/results_controls.md from a controls folder: ``table.py DIR`` (markdown on stdout)."""
import csv, json, sys
rows = list(csv.DictReader(open(sys.argv[1] + "/controls_table.csv")))
s = json.load(open(sys.argv[1] + "/controls.json"))
def f(m, h, sign=False):
    if m in ("", "nan") or m is None: return "—"
    m, h = float(m), float(h)
    x = (f"{m:+.0f}" if sign else f"{m:.0f}") + f" ± {h:.0f}"
    return f"**{x}**" if sign and abs(m) > h else x
print("| variant | AUC | AUC − SOM | online − SOM | equal steps − SOM | steps/ep (total) | cap | differs |")
print("|---|---|---|---|---|---|---|---|")
for r in rows:
    som = r["variant"] == "som_advice"
    d = r["advice_differs_share"]
    differs = "" if d in ("", "nan") else f"{100 * float(d):.0f}%"
    online = ("— (online " + f(r["online_mean"], r["online_ci95"]) + ")") if som else f(r["online_minus_som"], r["online_minus_som_ci95"], True)
    auc_d = "—" if som else f(r["auc_minus_som"], r["auc_minus_som_ci95"], True)
    eq = "—" if som else f(r["auc_equal_steps_minus_som"], r["auc_equal_steps_minus_som_ci95"], True)
    print(f"| {r['variant']} | {f(r['auc_mean'], r['auc_ci95'])} | {auc_d} | {online} | {eq} | "
          f"{float(r['steps_per_episode']):.0f} ({float(r['total_env_steps']) / 1e3:.0f}k) | "
          f"{100 * float(r['share_at_step_cap']):.1f}% | {differs} |")
print()
for k, v in s["pairs"].items():
    a, o = v["auc"], v["online_return"]
    print(f"| {k} | AUC {a['diff']:+.0f} ± {a['diff_ci95']:.0f} | online {o['diff']:+.0f} ± {o['diff_ci95']:.0f} |")
print("wall", s["wall_time_s"], "unrelated", json.dumps(s.get("unrelated_kb"))[:600])
