"""The compiled "coef" step (agents/som/coef_kernel.py, the default) gives the numpy code's maps bit for bit;
EVOBOT_SOM_KERNEL=0 switches it off."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from agents.som import coef_kernel
from agents.som.gsom import GSOM, GSOMConfig
from evobot_sim.cli import main


def _train(monkeypatch, on, W0, X, cfg, seed):
    monkeypatch.setenv(coef_kernel.ENV_VAR, "1" if on else "0")
    calls = []
    orig = coef_kernel.present
    monkeypatch.setattr(coef_kernel, "present", lambda *a: (calls.append(1), orig(*a)))
    g = GSOM(W0, cfg, rng=seed)
    g.train(X, engine="coef")
    monkeypatch.setattr(coef_kernel, "present", orig)
    return g, len(calls)


CASES = {
    # the bench's shape, small: all inputs are the basis (M <= D/2), σ from 50 down, no growth
    "bench": dict(side=8, M=30, D=200, cfg=dict(sigma0=50.0, kappa0=0.1, growth_threshold=math.inf, n_iter=300,
                                                   schedule="sample")),
    # blocks of the next draws as the basis (M > D/2), growth on (engine restarts on the grown map)
    "blocks+growth": dict(side=2, M=50, D=40, cfg=dict(sigma0=3.0, kappa0=0.3, growth_threshold=0.5, n_iter=400,
                                                         max_nodes=36)),
    # all inputs the basis with growth (the knowledge base's shape: few inputs, small map that grows)
    "basis+growth": dict(side=2, M=9, D=60, cfg=dict(sigma0=3.0, kappa0=0.3, growth_threshold=0.05, n_iter=300,
                                                       max_nodes=25)),
    # every node the same: a tie on the first step, drawn by the map's generator
    "ties": dict(side=4, M=12, D=64, same_nodes=True, cfg=dict(sigma0=2.0, kappa0=0.2, growth_threshold=math.inf,
                                                                n_iter=200)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_coef_step_equals_numpy_bit_for_bit(case, monkeypatch):
    c = CASES[case]
    rng = np.random.default_rng(5)
    X = rng.random((c["M"], c["D"]))
    W0 = rng.random((c["side"] ** 2, c["D"]))
    if c.get("same_nodes"):
        W0[:] = W0[0]
    kw = dict(c["cfg"])
    n = kw["n_iter"]
    cfg = GSOMConfig(initial_nodes=c["side"] ** 2, tau1=n / math.log(kw["sigma0"]), tau2=float(n), **kw)
    a, calls_a = _train(monkeypatch, False, W0, X, cfg, 11)
    b, calls_b = _train(monkeypatch, True, W0, X, cfg, 11)
    assert calls_a == 0 and calls_b > 0  # the switch picks the path
    assert a.nodes.shape == b.nodes.shape and a.nodes.tobytes() == b.nodes.tobytes()
    assert a._e.tobytes() == b._e.tobytes() and a._n2.tobytes() == b._n2.tobytes()
    assert a.rng.bit_generator.state == b.rng.bit_generator.state  # the same draws, ties included
    assert not np.array_equal(a.nodes[:4], W0[:4])  # it trained
    if "growth" in case:
        assert a.nodes.shape[0] > 4  # it grew


@pytest.mark.parametrize("value, compiled", [(None, True), ("1", True), ("", True), ("0", False), (" 0 ", False)])
def test_the_compiled_step_is_the_default_and_0_switches_it_off(value, compiled, monkeypatch):
    if value is None:
        monkeypatch.delenv(coef_kernel.ENV_VAR, raising=False)
    else:
        monkeypatch.setenv(coef_kernel.ENV_VAR, value)
    assert coef_kernel.enabled() is compiled
    calls = []
    orig = coef_kernel.present
    monkeypatch.setattr(coef_kernel, "present", lambda *a: (calls.append(1), orig(*a)))
    rng = np.random.default_rng(1)
    GSOM(rng.random((4, 80)), GSOMConfig(initial_nodes=4, n_iter=5), rng=2).train(rng.random((6, 80)), engine="coef")
    assert bool(calls) is compiled


PASS_CASES = {
    **{k: CASES[k] for k in ("bench", "ties")},
    # the knowledge base's case: passes ("pass" schedule), growth on, every input in the basis
    "passes+growth": dict(side=2, M=9, D=300, cfg=dict(sigma0=4.0, kappa0=0.2, growth_threshold=0.05, n_iter=300,
                                                        max_nodes=49)),
    # the basis in blocks (M > D/2): the compiled engine falls back to the per-step code
    "blocks+growth": CASES["blocks+growth"],
}


@pytest.mark.parametrize("case", sorted(PASS_CASES))
def test_compiled_passes_equal_coef_bit_for_bit(case, monkeypatch):
    """engine "coef_compiled" (coef_kernel.run_pass) gives the "coef" map, errors, norms and draws bit for bit."""
    monkeypatch.delenv(coef_kernel.ENV_VAR, raising=False)
    c = PASS_CASES[case]
    rng = np.random.default_rng(6)
    X = rng.random((c["M"], c["D"]))
    W0 = rng.random((c["side"] ** 2, c["D"]))
    if c.get("same_nodes"):
        W0[:] = W0[0]
    kw = dict(c["cfg"])
    n = kw["n_iter"]
    cfg = GSOMConfig(initial_nodes=c["side"] ** 2, tau1=n / math.log(kw["sigma0"]), tau2=float(n), **kw)
    maps = []
    for engine in ("coef", "coef_compiled"):
        g = GSOM(W0, cfg, rng=13)
        log = g.train(X, engine=engine)
        maps.append((g, log))
    (a, la), (b, lb) = maps
    assert lb.engine == "coef_compiled" and np.array_equal(la.n_nodes, lb.n_nodes)
    assert a.nodes.tobytes() == b.nodes.tobytes() and a._e.tobytes() == b._e.tobytes()
    assert a._n2.tobytes() == b._n2.tobytes() and a.rng.bit_generator.state == b.rng.bit_generator.state
    if case == "passes+growth":
        assert a.nodes.shape[0] > 4


def test_ties_are_drawn():
    # the compiled winner reports the tie count: the numpy code draws among ties, so must the caller
    cos, dots, C = np.empty(4), np.empty(4), np.ones((4, 1))
    win, ties = coef_kernel.winner(C, np.ones(1), dots, np.zeros(4), np.zeros(4), np.ones(4), np.empty(4), cos, 1e-300)
    assert (win, ties) == (0, 4)
    C = np.array([[0.5], [2.0], [np.nan], [2.0]])
    win, ties = coef_kernel.winner(C, np.ones(1), dots, np.zeros(4), np.zeros(4), np.ones(4), np.empty(4), cos, 1e-300)
    assert win == int(np.argmax(cos)) == 2 and ties == 0  # NaN: numpy's argmax picks it, no tie


@pytest.mark.parametrize("M", [1, 2, 3, 7, 8, 9, 12, 15, 16, 17, 25, 100, 803, 4096 + 3])
def test_the_compiled_product_is_einsums_reduction(M):
    # w_j·x_m = Σ_k C_jk·K_km in the numpy code's order: bit for bit against np.einsum("ij,j->i")
    g = np.random.default_rng(M)
    N = 9
    C = g.standard_normal((N, M)) * g.choice([1.0, 1e3, 1e-3, 1e8], (N, M))
    K = g.standard_normal((3, M)) * 100
    ref = np.einsum("ij,j->i", C, K[1])
    got = np.array([coef_kernel.row_dot(C, j, K[1]) for j in range(N)])
    assert got.tobytes() == ref.tobytes()
    for n in (N, 4, 3, 1):  # four rows at a time, and the rows left over
        out = np.full(n, np.nan)
        coef_kernel.products(C[:n], K[1], out)
        assert out.tobytes() == np.einsum("ij,j->i", C[:n], K[1]).tobytes()
    if M >= 12:  # a plain left-to-right sum differs from numpy's on such data: the test has teeth
        plain = np.array([sum(float(a) * float(b) for a, b in zip(C[j], K[1])) for j in range(N)])
        assert not np.array_equal(plain, ref)


def test_bench_som_times_both_steps_on_the_same_map(capsys, monkeypatch):
    pytest.importorskip("minisom")
    monkeypatch.delenv(coef_kernel.ENV_VAR, raising=False)
    code = main(["bench", "som", "--grids", "3", "--dim", "16", "--samples", "6", "--iterations", "40",
                 "--repeat", "1", "--engines", "coef", "coef_numpy", "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)["results"][0]
    assert set(res["ratio"]) == {"coef", "coef_numpy"} and all(r > 0 for r in res["ratio"].values())
    assert res["ours_qe"]["coef"] == res["ours_qe"]["coef_numpy"]  # the same map
    assert coef_kernel.ENV_VAR not in os.environ  # the switch is put back


def test_interleaved_dots_are_the_row_dots():
    rng = np.random.default_rng(3)
    for N, M in ((3, 5), (4, 8), (9, 17), (25, 26), (49, 65)):
        C, y = rng.normal(size=(N, M)), rng.normal(size=M)
        out = np.empty(N)
        coef_kernel.products(C, y, out)
        assert out.tolist() == np.einsum("ij,j->i", C, y).tolist()
