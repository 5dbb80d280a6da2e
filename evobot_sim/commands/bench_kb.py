"""``evobot-sim bench kb``: one knowledge-base add (Algorithm 1 on nodes ∪ {w_T}) per GSOM engine.

The online update of Section 3.1 (:meth:`agents.knowledge_base.KnowledgeBase.add_task`)
trains the map on its own nodes plus the new task's weights for N_iter passes.  This is
what figure 6 repeats 1000 times per growth threshold, at 4-16 nodes of 9 × 204 = 1836
values.  Here, for each map side, the nodes are random task-like vectors (uniform, with
one block of large values per node, so the inputs are well separated), the new vector
another one, and each engine trains a copy of the same map with the same seed and
growth off (G_T = inf).  Runs are interleaved and the best of ``--repeat`` is kept; the
result is the time ratio against the "coef" engine (the one ``train(engine="auto")``
picks for these vectors).  The engines agree up to rounding until a near-tie of the
winner search resolves differently — likely here, as σ0 = 50 first pulls every node
to nearly the same vector — so each map's quantisation error (mean 1 - best cosine of
the inputs, Eq. 1) is printed instead of a difference.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from agents.gsom import GSOM, GSOMConfig
from agents.similarity import cosine_to_rows
from evobot_sim.errors import InputError

BASELINE = "coef"


def register_bench(sub) -> None:
    p = sub.add_parser("kb", help="one knowledge-base add per GSOM engine (time ratio vs 'coef')",
                       description=__doc__)
    p.add_argument("--sides", type=int, nargs="+", default=[2, 3, 4], help="map sides (default 2 3 4: 4-16 nodes)")
    p.add_argument("--dim", type=int, default=1836, help="vector length (default 1836 = 9 actions x 204 features)")
    p.add_argument("--passes", type=int, default=1000, help="N_iter (default 1000, the paper's)")
    p.add_argument("--engines", nargs="+", choices=("direct", "span"), default=["span"])
    p.add_argument("--repeat", type=int, default=3, help="best of this many interleaved runs (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=run)


def _task_vectors(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    V = rng.random((n, dim))
    block = max(1, dim // n)
    for i in range(n):
        V[i, i * block:(i + 1) * block] += 5.0
    return V


def run(args) -> int:
    if min(args.sides) < 1 or args.dim < 1 or args.passes < 1 or args.repeat < 1:
        raise InputError("--sides, --dim, --passes and --repeat must be >= 1")
    rng = np.random.default_rng(args.seed)
    engines = [BASELINE, *[e for e in args.engines if e != BASELINE]]
    results = []
    for side in args.sides:
        N = side * side
        V = _task_vectors(N + 1, args.dim, rng)
        W0, X = V[:N], V  # the knowledge base's training set: its nodes and the new vector
        cfg = GSOMConfig(initial_nodes=N, n_iter=args.passes, tau1=args.passes / math.log(50.0),
                         tau2=float(args.passes), growth_threshold=math.inf)
        best, maps = {e: math.inf for e in engines}, {}
        for _ in range(args.repeat):
            for e in engines:
                g = GSOM(W0, cfg, rng=args.seed)
                t = time.perf_counter()
                g.train(X, engine=e)
                best[e] = min(best[e], time.perf_counter() - t)
                maps[e] = g.nodes
        row = {"side": side, "nodes": N, "inputs": N + 1, "dim": args.dim, "passes": args.passes,
               "seconds": {e: round(best[e], 4) for e in engines},
               "us_per_step": {e: round(best[e] / (args.passes * (N + 1)) * 1e6, 2) for e in engines},
               "ratio": {e: round(best[e] / best[BASELINE], 3) for e in engines if e != BASELINE},
               "quantisation_error": {e: round(float(np.mean(1.0 - cosine_to_rows(maps[e], X).max(axis=1))), 6)
                                      for e in engines}}
        results.append(row)
        if not args.json:
            parts = "  ".join(f"{e} {best[e] * 1e3:7.1f} ms ({row['us_per_step'][e]:5.1f} µs/step"
                              + (f", ratio {row['ratio'][e]:.2f}" if e != BASELINE else "")
                              + f", 1-cos {row['quantisation_error'][e]:.4f})" for e in engines)
            print(f"{N:>3} nodes + 1 input, D={args.dim}, {args.passes} passes: {parts}")
    if args.json:
        print(json.dumps({"baseline": BASELINE, "results": results}, indent=2))
    return 0
