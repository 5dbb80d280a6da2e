"""Learn figure 6's stream tasks for seeds 3-9 (and seed 0 chunk 0 to check the old files) into named files."""
import shutil
from pathlib import Path
import numpy as np
from evobot_sim.paper2d import storage
from evobot_sim.paper2d.memory import MemoryConfig
from evobot_sim.runner import Job, run_jobs, _save

cfg = MemoryConfig()
old = {(0, 0): "a4b2a6e00156d5e11735", (0, 500): "6dcaf8683f1d74ac01bf", (1, 0): "b56b8a9b90b168155752",
       (1, 500): "b7d4c73ee56bb69aa260", (2, 0): "01645cae5f72ecaa0d14", (2, 500): "ba3226f439f9defac225"}
W = Path("/tmp/h17/weights")
for (s, a), k in old.items():
    shutil.copy(f"/tmp/mem17/run/jobs/{k}.npz", W / f"stream_s{s}_{a}.npz")
jobs, names = [], []
for s in [0] + list(range(3, 10)):
    sc = storage.ScalingConfig(seed=s, n_tasks=cfg.n_tasks, gsom=cfg.gsom)
    for a, b in ((0, 500), (500, 1000)):
        if s == 0 and a == 500:
            continue
        jobs.append(Job(storage._learn_job, {"cfg": sc.to_dict(), "tasks": [a, b]}, f"learn {s}:{a}"))
        names.append(f"stream_s{s}_{a}.npz" if s else "check_s0_0.npz")
res = run_jobs(jobs, "/tmp/h17/learn", 2, True, "learn stream tasks")
for n, r in zip(names, res):
    _save(W / n, r)
old0 = np.load(W / "stream_s0_0.npz")["weights"]
new0 = np.load(W / "check_s0_0.npz")["weights"]
print("seed 0 chunk 0 identical to the old file:", np.array_equal(old0, new0), float(np.abs(old0 - new0).max()))
