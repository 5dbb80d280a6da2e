"""Issue 15: is S1's disc a sink through the shared stimulus-bit features?  (session script, 2026-12-18)

Replays :mod:`s3_diagnosis`'s rollouts of a stored fqi/tiles_gate source (its ``EXPL`` cached
explorations, 4 h) with the weights of the three stimulus bits (features 0-2 of every action
row: the env bits come first in :class:`agents.features.FeatureSpec`) set to 0, and prints the
bits' weights, the reach rate and the share of failed runs that end within 0.15 m of S1.
Usage: ``s3_nobits.py SEED SOURCE nobits|bits``.  Result (docs/results_robot.md, "Why S3 fails"):
reach 0.050 / 0.175 / 0.200 on seeds 0-2 without the bits, 0.050 / 0.175 / 0.175 with them.
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import s3_diagnosis as d  # noqa: E402

seed, name, mode = int(sys.argv[1]), sys.argv[2], sys.argv[3]
_orig_load = d._load


def _patched(path):
    ex = dict(_orig_load(path))
    w = ex["weights"].copy()
    A = 5
    W = w.reshape(len(w), A, -1)
    names = ["+".join(s for s, b in zip(d.STIM, p) if b > 0.5) for p in ex["patterns"]]
    print("bit weights (action x bit) of", name, np.round(W[names.index(name), :, :3], 2).tolist(), flush=True)
    if mode == "nobits":
        W[:, :, :3] = 0.0
    ex["weights"] = W.reshape(len(w), -1)
    return ex


d._load = _patched
rows = d.rollouts(seed, name)
failed = [r for r in rows if not r["reached"]]
in_s1 = [np.hypot(r["end_x"] - d.STIM["S1"][0], r["end_y"] - d.STIM["S1"][1]) < 0.15 for r in failed]
print(seed, name, mode, "reach", np.mean([r["reached"] for r in rows]), "failed runs ending in S1's disc",
      np.mean(in_s1) if in_s1 else float("nan"), flush=True)
