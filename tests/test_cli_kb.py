"""``evobot-sim kb build|info`` and ``evobot-sim bench som`` through ``evobot_sim.cli.main``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.knowledge_base import KnowledgeBase
from evobot_sim.cli import main

A, F = 2, 12
FAST = ["--n-iter", "120", "--tau1", str(120 / np.log(50)), "--tau2", "120"]


def weights(n: int = 3, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    W = rng.random((n, A, F))
    for k in range(n):
        W[k, :, 4 * k: 4 * k + 4] += 3.0
    return W


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_build_from_npy_then_info_with_inputs(tmp_path, capsys):
    src, kb_path = tmp_path / "w.npy", tmp_path / "kb.npz"
    np.save(src, weights())
    code, out, err = run(capsys, "kb", "build", src, "-o", kb_path, "--seed", 3, *FAST, "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["n_tasks"] == 3 and summary["n_actions"] == A and summary["n_features"] == F
    assert summary["nodes"] == summary["side"] ** 2 and len(summary["quantisation"]["best_cosine"]) == 3
    kb = KnowledgeBase.load(kb_path)
    assert kb.n_nodes == summary["nodes"] and kb.seed == 3 and kb.config.n_iter == 120
    code, out, err = run(capsys, "kb", "info", kb_path, "--inputs", src, "--json")
    assert code == 0, err
    info = json.loads(out)
    q = kb.quantisation_report(weights())
    assert info["quantisation"]["best_cosine"] == pytest.approx(q.best_cosine.tolist())
    assert info["quantisation"]["mean_quantisation_error"] == pytest.approx(q.mean_error)
    assert info["nodes"] == kb.n_nodes and info["side"] == kb.side and info["fingerprint"] == ""
    code, out, _ = run(capsys, "kb", "info", kb_path, "--inputs", src)
    assert code == 0 and f"grid {kb.side}x{kb.side}" in out and "mean quantisation error" in out
    assert out.count("best cosine") == 3


def test_build_from_npz_with_metadata_and_online_matches_the_api(tmp_path, capsys):
    src, kb_path = tmp_path / "w.npz", tmp_path / "kb.npz"
    W = weights(3, seed=1)
    np.savez(src, weights=W.reshape(3, A * F), n_actions=np.int64(A), fingerprint=np.str_("abcd1234"))
    code, out, err = run(capsys, "kb", "build", src, "-o", kb_path, "--online", "--seed", 7, *FAST)
    assert code == 0, err
    assert out.startswith(f"wrote {kb_path}")
    kb = KnowledgeBase.load(kb_path, fingerprint="abcd1234")
    ref = KnowledgeBase(A, F, "abcd1234", kb.config, seed=7)
    for w in W:
        ref.add_task(w)
    assert np.array_equal(kb.nodes, ref.nodes) and kb.n_updates == 3


def test_build_needs_n_actions_for_flat_weights(tmp_path, capsys):
    src = tmp_path / "flat.npy"
    np.save(src, weights().reshape(3, A * F))
    code, out, err = run(capsys, "kb", "build", src, "-o", tmp_path / "kb.npz")
    assert code == 2 and "--n-actions" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "kb.npz").exists()
    code, _, err = run(capsys, "kb", "build", src, "-o", tmp_path / "kb.npz", "--n-actions", 5)
    assert code == 2 and "not divisible" in err


def test_build_refuses_divergent_weights_and_bad_options(tmp_path, capsys):
    src = tmp_path / "w.npy"
    W = weights()
    W[1, 0, 0] = np.nan
    np.save(src, W)
    code, _, err = run(capsys, "kb", "build", src, "-o", tmp_path / "kb.npz")
    assert code == 2 and "non-finite" in err and len(err.strip().splitlines()) == 1
    np.save(src, weights())
    code, _, err = run(capsys, "kb", "build", src, "-o", tmp_path / "kb.npz", "--initial-nodes", 5)
    assert code == 2 and "initial_nodes" in err


@pytest.mark.parametrize("content", [b"garbage, not a zip", b"", None])
def test_info_on_a_corrupt_or_missing_file_exits_2_with_one_line(tmp_path, capsys, content):
    p = tmp_path / "bad.npz"
    if content is not None:
        p.write_bytes(content)
    code, out, err = run(capsys, "kb", "info", p)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(p) in lines[0] and "Traceback" not in err


def test_info_on_a_truncated_file_and_fingerprint_mismatch(tmp_path, capsys):
    src, kb_path = tmp_path / "w.npy", tmp_path / "kb.npz"
    np.save(src, weights())
    assert run(capsys, "kb", "build", src, "-o", kb_path, "--fingerprint", "aaaa", *FAST)[0] == 0
    code, _, err = run(capsys, "kb", "info", kb_path, "--fingerprint", "bbbb")
    assert code == 2 and "does not match" in err and len(err.strip().splitlines()) == 1
    cut = tmp_path / "cut.npz"
    cut.write_bytes(kb_path.read_bytes()[:-200])
    code, _, err = run(capsys, "kb", "info", cut)
    assert code == 2 and str(cut) in err and len(err.strip().splitlines()) == 1


def test_bench_som_smoke(capsys):
    pytest.importorskip("minisom")
    code, out, err = run(capsys, "bench", "som", "--grids", 3, "--dim", 16, "--samples", 10,
                         "--iterations", 30, "--json")
    assert code == 0, err
    res = json.loads(out)["results"][0]
    assert res["grid"] == 3 and set(res["ratio"]) == {"direct", "coef"}
    assert all(r > 0 for r in res["ratio"].values())
    # same data, schedule and start: both maps quantise the inputs about equally well
    assert abs(res["ours_qe"]["direct"] - res["minisom_qe"]) < 0.05


def test_bench_kb_smoke(capsys):
    code, out, err = run(capsys, "bench", "kb", "--sides", 2, 3, "--dim", 24, "--passes", 20, "--repeat", 1,
                         "--engines", "span", "direct", "--json")
    assert code == 0, err
    rows = json.loads(out)["results"]
    assert [r["nodes"] for r in rows] == [4, 9]
    for r in rows:
        assert set(r["ratio"]) == {"span", "direct"} and all(v > 0 for v in r["ratio"].values())
        qe = r["quantisation_error"]  # the same training up to rounding: the same quality of map
        assert abs(qe["span"] - qe["coef"]) < 0.02 and abs(qe["direct"] - qe["coef"]) < 0.02
    code, _, err = run(capsys, "bench", "kb", "--sides", 0)
    assert code == 2 and len(err.strip().splitlines()) == 1
