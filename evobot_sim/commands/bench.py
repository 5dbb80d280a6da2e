"""``evobot-sim bench som``: our GSOM's fixed-size SOM update against MiniSom.

Both maps get the same grid, the same initial weights (uniform [0, 1)), the same
inputs (``--samples`` random vectors of ``--dim`` elements), the same number of
single-sample iterations and the same schedules: σ = σ0·exp(-t/τ1) with
τ1 = T/ln σ0 (σ reaches 1 at the end), κ = κ0·exp(-t/τ2) with τ2 = T, a Gaussian
neighbourhood and cosine winners (MiniSom ``activation_distance='cosine'``; its learning
rate decay is given as a callable, its σ decay is set on the instance because MiniSom
only accepts names there).  Ours is :class:`agents.som.gsom.GSOM` with ``schedule="sample"``
and growth disabled (G_T = inf), so only the SOM update is timed.  Both engines are
timed: "direct" (in-place weight updates, neighbourhood cut-off) and "coef" (the
coefficient-space update, which ``GSOM.train`` uses when D ≥ 64 or M ≤ D/2, with its compiled
step, :mod:`agents.som.coef_kernel`); ``--engines coef_numpy`` times "coef" with its numpy step
(what ``EVOBOT_SOM_KERNEL=0`` selects; the same map bit for bit).  Inputs are drawn
in random order by each library's own generator.  MiniSom is a test/bench extra and
is imported only here.  The time ratio is ours/MiniSom; the target is ≤ 0.3.

Timings on a shared machine are noisy: runs are interleaved and the best of
``--repeat`` is kept.  With other processes on the cores, multi-threaded OpenBLAS
can slow the BLAS calls a lot; ``OPENBLAS_NUM_THREADS=1`` gives steadier numbers
(the variable is recorded in the JSON summary).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import time
import warnings

import numpy as np

from agents.som import coef_kernel
from agents.som.gsom import GSOM, GSOMConfig
from agents.similarity import cosine_to_rows
from evobot_sim.errors import InputError

TARGET = 0.3


BENCH_MODULES = ["evobot_sim.commands.bench_qlambda", "evobot_sim.commands.bench_kb", "evobot_sim.commands.bench_kernel",
                 "evobot_sim.commands.bench_target"]


def register(subparsers) -> None:
    raw = argparse.RawDescriptionHelpFormatter
    p = subparsers.add_parser("bench", help="speed benchmarks", description=__doc__, formatter_class=raw)
    sub = p.add_subparsers(dest="bench_command", metavar="BENCH", required=True)
    s = sub.add_parser("som", help="GSOM SOM update vs MiniSom (time ratio)", description=__doc__,
                       formatter_class=raw)
    s.add_argument("--grids", type=int, nargs="+", default=[8, 32], help="grid sides (default 8 32)")
    s.add_argument("--dim", type=int, default=803, help="input length D (default 803, the robot's features)")
    s.add_argument("--samples", type=int, default=100, help="number of input vectors M (default 100)")
    s.add_argument("--iterations", type=int, default=1000, help="single-sample iterations T (default 1000)")
    s.add_argument("--sigma0", type=float, default=50.0)
    s.add_argument("--kappa0", type=float, default=0.1)
    s.add_argument("--engines", nargs="+", choices=("direct", "coef", "coef_numpy"), default=["direct", "coef"],
                   help="coef: the coef engine with its compiled step (the default); coef_numpy: with its numpy "
                        "step (EVOBOT_SOM_KERNEL=0), the same map")
    s.add_argument("--repeat", type=int, default=3, help="best of this many interleaved runs (default 3)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--json", action="store_true", help="print a JSON summary")
    s.set_defaults(func=run)
    for name in BENCH_MODULES:  # other benchmarks add their own subcommand under "bench"
        importlib.import_module(name).register_bench(sub)


def _qe(W: np.ndarray, X: np.ndarray) -> float:
    return float(np.mean(1.0 - cosine_to_rows(W, X).max(axis=1)))


def _ours(W0, X, cfg, seed, engine) -> tuple[float, np.ndarray]:
    numpy_step = engine == "coef_numpy"  # the coef engine with its numpy step instead of the compiled one
    old = os.environ.get(coef_kernel.ENV_VAR)
    os.environ[coef_kernel.ENV_VAR] = "0" if numpy_step else "1"
    try:
        g = GSOM(W0, cfg, rng=seed)
        t = time.perf_counter()
        g.train(X, engine="coef" if numpy_step else engine)
        return time.perf_counter() - t, g.nodes
    finally:
        if old is None:
            del os.environ[coef_kernel.ENV_VAR]
        else:
            os.environ[coef_kernel.ENV_VAR] = old


def _minisom(W0, X, side, cfg, seed) -> tuple[float, np.ndarray]:
    try:
        from minisom import MiniSom
    except ImportError:
        raise InputError("bench som needs MiniSom: pip install 'evobot-sim[test]'") from None
    tau1, tau2 = cfg.tau1, cfg.tau2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "sigma might be too high": same σ0 as ours on purpose
        som = MiniSom(side, side, X.shape[1], sigma=cfg.sigma0, learning_rate=cfg.kappa0,
                      decay_function=lambda lr, t, T: lr * math.exp(-t / tau2),
                      neighborhood_function="gaussian", topology="rectangular",
                      activation_distance="cosine", random_seed=seed)
    som._sigma_decay_function = lambda s, t, T: s * math.exp(-t / tau1)
    som._weights = W0.reshape(side, side, -1).copy()
    t = time.perf_counter()
    som.train(X, cfg.n_iter, random_order=True)
    return time.perf_counter() - t, som.get_weights().reshape(side * side, -1)


def run(args) -> int:
    if min(args.grids) < 1 or args.dim < 1 or args.samples < 1 or args.iterations < 1 or args.repeat < 1:
        raise InputError("grids, dim, samples, iterations and repeat must be positive")
    if args.sigma0 <= 1.0:
        raise InputError("--sigma0 must be > 1 (τ1 = T/ln σ0)")
    rng = np.random.default_rng(args.seed)
    X = rng.random((args.samples, args.dim))
    results = []
    for side in args.grids:
        W0 = rng.random((side * side, args.dim))
        cfg = GSOMConfig(initial_nodes=side * side, sigma0=args.sigma0, tau1=args.iterations / math.log(args.sigma0),
                         kappa0=args.kappa0, tau2=float(args.iterations), growth_threshold=math.inf,
                         n_iter=args.iterations, schedule="sample")
        row = {"grid": side, "nodes": side * side, "dim": args.dim, "samples": args.samples,
               "iterations": args.iterations, "ours_s": {}, "ratio": {}, "ours_qe": {}}
        best = {e: math.inf for e in ["minisom", *args.engines]}
        maps = {}
        for _ in range(args.repeat):  # interleaved; the best of each (page-fault warm-up favours repeats)
            for e in best:
                if e == "minisom":
                    t, maps[e] = _minisom(W0, X, side, cfg, args.seed)
                else:
                    t, maps[e] = _ours(W0, X, cfg, args.seed, e)
                best[e] = min(best[e], t)
        best_ms = best["minisom"]
        row["minisom_s"], row["minisom_qe"] = best_ms, _qe(maps["minisom"], X)
        for e in args.engines:
            row["ours_s"][e], row["ratio"][e], row["ours_qe"][e] = best[e], best[e] / best_ms, _qe(maps[e], X)
        row["auto_engine"] = GSOM.auto_engine(args.samples, args.dim)
        row["meets_target"] = {e: r <= TARGET for e, r in row["ratio"].items()}
        results.append(row)
        if not args.json:
            parts = "  ".join(f"{e} {row['ours_s'][e] * 1e3:8.1f} ms (ratio {row['ratio'][e]:.3f})"
                              for e in args.engines)
            print(f"{side:>3}x{side:<3} D={args.dim} T={args.iterations}: MiniSom {best_ms * 1e3:8.1f} ms  {parts}"
                  f"  [1-cos: MiniSom {row['minisom_qe']:.4f}, ours "
                  + ", ".join(f"{row['ours_qe'][e]:.4f}" for e in args.engines) + "]")
    if args.json:
        env = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
        print(json.dumps({"target_ratio": TARGET, "environment": env, "results": results}, indent=2))
    else:
        print(f"target: ours/MiniSom <= {TARGET}; train() uses '{GSOM.auto_engine(args.samples, args.dim)}' here")
    return 0
