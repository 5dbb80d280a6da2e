"""Issue 18 at the paper's scale, figure 5's library setting: issue 18's metrics for task 5 from the cached jobs of
``evobot-sim paper2d ppr --full --sfql --out OUT`` (run with the same code: the cache keys hold its version).
Usage: ``library_table.py OUT STATS.json`` (markdown tables on stdout; only the strategies whose job results
are in OUT/jobs)."""
import json, sys
from evobot_sim.cli import build_parser
from evobot_sim.commands.paper2d import _study
from pathlib import Path
from evobot_sim.paper2d.ppr import PPR_SF_STRATEGIES, PPRConfig, sources_jobs, target_jobs
from evobot_sim.paper2d.sfql_report import COMPARED, METRICS, _q_before, _table, per_run
from evobot_sim.runner import _load, job_key

out = sys.argv[1]
args = build_parser().parse_args(["paper2d", "ppr", "--full", "--sfql", "--out", out])
p = PPRConfig(study=_study(args), source_episodes=1000, strategies=PPR_SF_STRATEGIES)
cached = lambda job: _load(Path(out) / "jobs" / f"{job_key(job)}.npz")  # None if absent: nothing is computed here
src, sf = (cached(j) for j in sources_jobs(p))
res = {}
for s, job in zip(p.strategies, target_jobs(p, src, sf)):  # the jobs of ppr.ppr_results, read from the cache
    if (r := cached(job)) is not None:
        res[s] = r
print("strategies found:", list(res), file=sys.stderr)
runs = {s: per_run(m, _q_before(p.study, p.target)) for s, m in res.items()}
stats, _ = _table(runs)
summary = {"config": p.to_dict(), "metrics": list(METRICS), "stats": stats,
           "sf_sources_weights_max_abs_diff_to_ppr_library": float(abs(src["weights"] - sf["weights"]).max()),
           "sf_sources_episode_steps_identical_to_ppr_sources": bool((src["steps"] == sf["steps"]).all()),
           "gpi_source_share": {s: float(m["gpi_source_share"].mean()) for s, m in res.items() if "gpi_source_share" in m}}
json.dump(summary, open(sys.argv[2], "w"), indent=1, default=float)
H = "| {} | before learning | after episode 1 | AUC | online return | steps / episode | capped share |\n|---|---|---|---|---|---|---|"
f = lambda m, h, sign=False: (f"{m:+,.4g}" if sign else f"{m:,.4g}") + f" ± {h:,.3g}"
print(H.format("strategy"))
for s in res:
    print(f"| {s} | " + " | ".join(f(stats[s][m]["mean"], stats[s][m]["ci95"]) for m in METRICS) + " |")
for sf_name in COMPARED:
    print(f"\n**{sf_name} minus …**\n\n" + H.format("other"))
    for o in res:
        r = stats[o].get(f"{sf_name}_minus_this")
        if r is None:
            continue
        cells = [f(r[m]["diff"], r[m]["ci95"], True) for m in METRICS]
        print(f"| {o} | " + " | ".join(f"**{c}**" if abs(r[m]["diff"]) > r[m]["ci95"] else c
                                        for c, m in zip(cells, METRICS)) + " |")
print("\nSF sources' Q - PPR's library: max |dW|", summary["sf_sources_weights_max_abs_diff_to_ppr_library"],
      "| same episode steps:", summary["sf_sources_episode_steps_identical_to_ppr_sources"],
      "| GPI source share:", summary["gpi_source_share"])
