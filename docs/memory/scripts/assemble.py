import json, subprocess, sys
import numpy as np
summ = json.load(open("/tmp/h17/report/summary_step3.json"))
out = subprocess.run(["/work/main/.venv/bin/python", "/tmp/h17/tables.py", "/tmp/h17/report/summary_step3.json"],
                     capture_output=True, text=True).stdout.splitlines()
hdr = out[:2]
rows = [l for l in out[2:] if l.startswith("|")]
per = [l for l in out if not l.startswith("|") and l.strip()]
p5 = "\n".join(hdr + [r.replace("| paper5 ", "| ") for r in rows if r.startswith("| paper5")])
st = "\n".join(hdr + [r.replace("| stream ", "| ") for r in rows if r.startswith("| stream")])
st = st.replace("| paper:0.3 |", "| paper G_T 0.3, **first 100 tasks** |").replace("| paper:0.7 |", "| paper G_T 0.7, **first 100 tasks** |")
pps = "; ".join(f"{l.split(' nodes ')[0].replace('stream ', '')}: nodes {l.split(' nodes ')[1].split(' worst ')[0]}, worst ever {l.split(' worst ')[1]}"
                for l in per if l.startswith("stream"))
import glob as _g
def _seeds(v):
    return sorted(int(f.split("/")[-1].split("_")[1]) for f in _g.glob(f"/tmp/h17/store/stream_*_{v}.npz"))
def _rng(x):
    return f"{x[0]}–{x[-1]}" if x == list(range(x[0], x[-1] + 1)) else ", ".join(map(str, x))
sp3, sp7 = _seeds("paper_0.3"), _seeds("paper_0.7")
seeds_paper = _rng(sp3) if sp3 == sp7 else f"{_rng(sp3)} (G_T 0.3) / {_rng(sp7)} (G_T 0.7)"
sv = _seeds("vigilance_0.95")
print("vig seeds", sv, "paper", sp3, sp7)
def g(k, q): return summ[k][q][0]
def _cmp(k):
    v, km, fs = g(k, 'worst_ever'), g(k, 'kmeans_min_same_K'), g(k, 'fixed_som_min_same_K')
    t = f"{k.split()[1].replace('vigilance:', 'ρ ')}: {v:.3f} vs k-means {km:.3f}" + ("" if np.isnan(fs) else f", fixed SOM {fs:.3f}")
    return t, v > km, (np.isnan(fs) or v > fs)
cm = [_cmp(k) for k in summ if k.startswith("stream vigilance")]
above_km = [c[0].split(":")[0] for c in cm if c[1]]
below_km = [c[0].split(":")[0] for c in cm if not c[1]]
ref = ("Worst-ever retention of the online vigilance map vs the worst stored task of the batch references fitted to all 1000 vectors "
       "with the same K (mean over seeds): " + "; ".join(c[0] for c in cm) + ". "
       + ("The vigilance map's worst task is above the fixed-grid SOM's at every K; " if all(c[2] for c in cm) else "")
       + (f"above k-means at {', '.join(above_km)}" if above_km else "") + (f", **below k-means at {', '.join(below_km)}** "
       "(a batch quantiser that sees all vectors does better than the online bound there)" if below_km else "") + ". "
       f"The paper's online rule is far below both (G_T 0.3, {summ['stream paper:0.3']['nodes_per_seed']} nodes, first 100 tasks: "
       f"{g('stream paper:0.3','worst_ever'):.3f} vs {g('stream paper:0.3','kmeans_min_same_K'):.3f} / {g('stream paper:0.3','fixed_som_min_same_K'):.3f}; "
       f"G_T 0.7, {summ['stream paper:0.7']['nodes_per_seed']} nodes: {g('stream paper:0.7','worst_ever'):.3f} vs "
       f"{g('stream paper:0.7','kmeans_min_same_K'):.3f} / {g('stream paper:0.7','fixed_som_min_same_K'):.3f}). "
       "The fixed-grid SOM is below k-means everywhere (its σ = 1 neighbourhood pulls nodes toward each other; k-means has no grid).")
mean = "; ".join(f"{k.split()[1].replace('vigilance:', 'ρ ')}: vigilance {g(k,'final_mean'):.3f}, k-means {g(k,'kmeans_mean_same_K'):.3f}, fixed SOM "
                 + ("–" if np.isnan(g(k,'fixed_som_mean_same_K')) else f"{g(k,'fixed_som_mean_same_K'):.3f}")
                 for k in summ if k.startswith("stream vigilance"))
mid = open("/tmp/h17/mid.md").read().replace("MEAN_SENTENCE", "mean best cosine after the last add, " + mean)
mid = mid.replace("PAPER5_TABLE", p5).replace("STREAM_TABLE", st).replace("STREAM_PER_SEED", pps)
import re, glob
times = {}
for f in glob.glob("/tmp/h17/step3_*.log"):
    for seed, v, t in re.findall(r"stream seed (\d) ([a-z]+:[0-9.]+): ([0-9.]+) s", open(f).read()):
        times.setdefault(v, {})[seed] = float(t)
for v, key in (("vigilance:0.8", "TIMES_0.8"), ("vigilance:0.9", "TIMES_0.9"), ("vigilance:0.95", "TIMES_0.95"),
               ("paper:0.3", "TIMES_P0.3"), ("paper:0.7", "TIMES_P0.7")):
    x = list(times[v].values())
    mid = mid.replace(key + " ", f"{min(x):.0f}–{max(x):.0f} ")
mid = mid.replace("seeds 0–9**: vigilance", "seeds 0–9**: vigilance").replace("ρ 0.8 / 0.9 / 0.95 **seeds 0–9**", f"ρ 0.8 / 0.9 / 0.95 **seeds {_rng(sv)}**")
mid = mid.replace("SEEDS_PAPER", seeds_paper).replace("REF_SENTENCE", ref)
tail = open("/tmp/h17/tail.md").read().replace("SEEDS_PAPER", seeds_paper)
p = "/work/main/docs/results_memory.md"
s = open(p).read()
a, b, c = s.index("## What was run"), s.index("### Cost per add"), s.index("## Tests (what they pin)")
s = s[:a] + mid + s[b:c] + tail
s = s.replace("seeds 0–2** for the vigilance rule", "")
open(p, "w").write(s)
print("ok", seeds_paper)
