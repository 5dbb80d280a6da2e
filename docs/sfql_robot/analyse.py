"""Rebuild {arm: [run results]} of a finished study from its jobs folder (matched to runs.csv), then the SFQL figure."""
import csv, glob, json, sys
from pathlib import Path
import numpy as np
from evobot_sim.runner import _load
from evobot_sim.studies.robot_config import RobotStudyConfig
from evobot_sim.results import write_files
from evobot_sim.studies import sfql_verdicts

study = Path(sys.argv[1]); figdir = Path(sys.argv[2]); figdir.mkdir(parents=True, exist_ok=True)
s = json.load(open(study / "summary.json"))
cfg = RobotStudyConfig.from_dict(s["config"])
T = list(cfg.targets)
rows = list(csv.DictReader(open(study / "runs.csv")))
key_of = {}
for r in rows:
    key_of.setdefault((r["strategy"], int(r["run"])), {})[r["target"]] = (float(r["return"]), int(r["goals_reached"]), float(r["advice_share"]))
want = {k: tuple(v[t] for t in T) for k, v in key_of.items()}
by = {}
for p in glob.glob(str(study / "jobs" / "*.npz")):
    res = _load(p)
    if not res or "rewards" not in res or "return" not in res or np.ndim(res["return"]) != 1 or len(res["return"]) != len(T):
        continue
    sig = tuple((float(res["return"][k]), int(res["goals"][k]), float(res["advice_share"][k])) for k in range(len(T)))
    hits = [k for k, v in want.items() if all(abs(a[0] - b[0]) < 1e-9 and a[1] == b[1] and abs(a[2] - b[2]) < 1e-9 for a, b in zip(v, sig))]
    if len(hits) > 1:
        raise SystemExit(f"ambiguous match {hits}")
    if hits:
        by[hits[0]] = res
missing = set(want) - set(by)
assert not missing, missing
arms = list(dict.fromkeys(r["strategy"] for r in rows))
runs = {a: [by[(a, r)] for r in range(cfg.runs) if (a, r) in by] for a in arms}
print({a: len(v) for a, v in runs.items()})
diffs = s["sfql"]["differences"]
figure = sfql_verdicts.sfql_figure(figdir, T, runs, diffs, cfg.run_s, cfg.control_hz)
write_files([figure])
files = [figure.png.name, *(t.path.name for t in figure.tables)]
# extra diagnostics: w learned vs true, per sfql run
out = []
for a in ("sfql", "sfql_oracle_w"):
    for r, res in enumerate(runs.get(a, [])):
        for k, t in enumerate(T):
            wf, wt = res["w_final"][k], res["w_true"][k]
            goal_idx = int(np.flatnonzero(wt == wt.max())[0])
            out.append([a, r, t, float(res["return"][k]), int(res["goals"][k]), float(res["advice_share"][k]),
                        int(res["source_refinements"][k]), float(wf[goal_idx]), float(wf[-1]), sfql_verdicts.jumpstart(res, k, cfg.control_hz)])
from evobot_sim.results import write_csv
write_csv(figdir / "sfql_runs.csv", ["arm", "run", "target", "return", "goals", "gpi_source_share", "source_refinements",
                                     "w_goal_learned", "w_const_learned", "jumpstart_60s"], out)
js = []
for a, res in runs.items():
    for k, t in enumerate(T):
        v = np.array([sfql_verdicts.jumpstart(r, k, cfg.control_hz) for r in res])
        js.append([t, a, float(v.mean()), float(v.std(ddof=1))])
write_csv(figdir / "jumpstart.csv", ["target", "arm", "mean_return_first_60s", "sd"], js)
print(files)
