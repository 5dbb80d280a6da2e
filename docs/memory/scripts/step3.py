"""Issue 17 step 3: the 1000-task stream (10 seeds) and the paper's 5 tasks, every rule; one result file per run.

Usage: step3.py run [seeds...]   compute the missing runs of those seeds (stream weights must exist)
       step3.py report OUT       write the study's figures/CSVs from every finished run
"""
import os, sys, time, json
from multiprocessing import Pool
from pathlib import Path
import numpy as np
from tqdm import tqdm
from evobot_sim.paper2d import memory
from evobot_sim.runner import _save, _load

CFG = memory.MemoryConfig()
WD, SD = Path("/tmp/h17/weights"), Path("/tmp/h17/store")


def runs(seeds):
    out = []
    for s in seeds:
        for v in list(CFG.paper_variants) + list(CFG.stream_variants):
            n = CFG.paper_n_tasks if v.startswith("paper") else CFG.n_tasks
            out.append(("stream", s, v, [str(WD / f"stream_s{s}_0.npz"), str(WD / f"stream_s{s}_500.npz")], n))
        for v in CFG.paper5_variants:
            out.append(("paper5", s, v, [str(WD / f"paper5_s{s}.npz")], 5))
    return out


def name(ds, s, v):
    return SD / f"{ds}_{s}_{v.replace(':', '_')}.npz"


def one(r):
    ds, s, v, files, n = r
    if name(ds, s, v).exists():  # another runner did it
        return ds, s, v, 0.0
    t = time.perf_counter()
    res = memory._store_job(CFG.to_dict(), s, v, files, n)
    res["wall_s"] = time.perf_counter() - t
    _save(name(ds, s, v), res)
    return ds, s, v, res["wall_s"]


if __name__ == "__main__":
    if sys.argv[1] == "run":
        seeds = [int(x) for x in sys.argv[2:]]
        todo = [r for r in runs(seeds) if not name(*r[:3]).exists() and all(Path(f).exists() for f in r[3])]
        only = os.environ.get("ONLY", "")  # "vig": stream vigilance + paper5 only; "paper": the stream paper rule only
        if only == "vig":
            todo = [r for r in todo if not (r[0] == "stream" and r[2].startswith("paper"))]
        elif only == "paper":
            todo = [r for r in todo if r[0] == "stream" and r[2].startswith("paper")]
        if os.environ.get("NO99"):
            todo = [r for r in todo if r[2] != "vigilance:0.99"]
        if os.environ.get("STREAM_ONLY"):
            todo = [r for r in todo if r[0] == "stream"]
        todo.sort(key=lambda r: (r[0] != "stream", r[2] != "vigilance:0.99", r[2]))
        with Pool(2) as pool:
            for ds, s, v, w in tqdm(pool.imap_unordered(one, todo), total=len(todo), desc="step 3 runs"):
                print(f"{ds} seed {s} {v}: {w:.1f} s", flush=True)
    else:
        meta, res = [], []
        for r in runs(range(10)):
            f = name(*r[:3])
            if f.exists():
                meta.append(r[:3])
                res.append(_load(f))
        cfg = CFG
        stream_seeds = sorted({s for ds, s, v in meta if ds == "stream"})
        summ = memory._report(cfg, Path(sys.argv[2]), meta, res, 0.0)
        json.dump(summ, open(Path(sys.argv[2]) / "summary_step3.json", "w"), indent=1, default=float)
        for k, d in summ.items():
            print(k, d["seeds"], "nodes", d["final_nodes"], "worst", d["worst_ever"], "mean", d["final_mean"],
                  "km", d["kmeans_min_same_K"], "som", d["fixed_som_min_same_K"], "ms", d["ms_per_add"])
