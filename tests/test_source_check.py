"""The source-policy check: frozen greedy source policies vs random weights."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from evobot_sim.cli import main
from evobot_sim.robot.drive import N_ACTIONS, Action
from evobot_sim.errors import InputError
from evobot_sim.runner import Job, _save, job_key
from evobot_sim.studies.source_check import (
    _bootstrap_diff,
    lines,
    source_policy_check,
    verdict,
    weights_from_file,
    wilson,
    write_source_report,
)
from evobot_sim.studies.study_folder import weights_from_study
from evobot_sim.robot.features import robot_spec

F = 803  # the paper's features (evobot_sim.robot.features.paper_robot_spec)
KW = dict(n_starts=2, horizon_s=4.0, seed=5, env_kwargs={"physics": "fast"})


def straight_weights() -> np.ndarray:
    W = np.zeros((N_ACTIONS, F))
    W[int(Action.STRAIGHT)] = 1.0  # Q(straight) = number of active features > 0 = Q(others)
    return W.reshape(1, -1)


@pytest.fixture(scope="module")
def result():
    W = straight_weights()
    before = W.copy()
    res = source_policy_check(W, ["S1"], **KW)
    return res, W, before


def test_frozen_policy_leaves_the_weights_unchanged(result):
    _, W, before = result
    np.testing.assert_array_equal(W, before)


def test_straight_policy_and_random_weights_drive_differently_from_the_same_starts(result):
    res, _, _ = result
    rows = {(r[0], r[1], r[2]): r for r in res["episodes"]}
    assert len(rows) == 2 * KW["n_starts"]
    for i in range(KW["n_starts"]):
        s, r = rows[("S1", "stored", i)], rows[("S1", "random", i)]
        assert s[3:6] == r[3:6]  # paired design: the same start pose for both policies
    stored = [rows[("S1", "stored", i)][6:] for i in range(KW["n_starts"])]  # reached .. held share
    rand = [rows[("S1", "random", i)][6:] for i in range(KW["n_starts"])]
    assert stored != rand  # (reached, steps, return, close share) differ
    assert res["horizon_steps"] == 12


def test_rates_lie_in_0_1_and_the_summary_is_consistent(result):
    res, _, _ = result
    t = res["tasks"]["S1"]
    for pol in ("stored", "random"):
        s = t[pol]
        assert 0.0 <= s["reach_rate"] <= 1.0 and s["starts"] == KW["n_starts"]
        lo, hi = s["reach_ci95_wilson"]
        assert 0.0 <= lo <= s["reach_rate"] <= hi <= 1.0
        assert 0.0 <= s["close_share"] <= 1.0
        assert -100.0 * res["horizon_steps"] <= s["mean_return"] <= 100.0
    assert t["reach_diff"] == round(t["stored"]["reach_rate"] - t["random"]["reach_rate"], 4)
    assert res["transfer_evaluable"] == bool(res["beating"])
    assert lines(res)[-1] == f"  verdict: {res['verdict']}"


def test_held_and_masked(result):
    res, W, _ = result
    straight = res["tasks"]["S1"]["stored"]
    assert 0.0 < straight["held_share"] <= straight["close_share"]  # drives into a wall, then is held
    masked = source_policy_check(W, ["S1"], mask_unsafe=True, **KW)
    assert masked["config"]["mask_unsafe"]
    for pol in ("stored", "random"):
        assert masked["tasks"]["S1"][pol]["held_share"] == 0.0  # only safe actions are ever chosen


def test_one_and_two_workers_agree(result):
    res, W, _ = result
    two = source_policy_check(W, ["S1"], workers=2, **KW)
    assert two["tasks"] == res["tasks"] and two["episodes"] == res["episodes"]


def test_wilson_bootstrap_and_verdict():
    lo, hi = wilson(10, 20)
    assert abs(lo - 0.2993) < 1e-3 and abs(hi - 0.7007) < 1e-3
    assert wilson(0, 20)[0] == 0.0 and abs(wilson(0, 20)[1] - 0.1611) < 1e-3
    rng = np.random.default_rng(0)
    assert _bootstrap_diff(np.ones(20), np.zeros(20), 500, rng)[0] > 0.9
    lo, hi = _bootstrap_diff(np.r_[np.ones(10), np.zeros(10)], np.r_[np.zeros(10), np.ones(10)], 500, rng)
    assert lo < 0 < hi
    tasks = {"S1": {}, "S2": {}}
    assert "cannot be evaluated" in verdict({"tasks": tasks, "beating": []})
    assert "only on S2" in verdict({"tasks": tasks, "beating": ["S2"]})
    assert "every source task" in verdict({"tasks": tasks, "beating": ["S1", "S2"]})


def test_report_files(tmp_path, result):
    res, _, _ = result
    write_source_report(res, tmp_path)
    assert (tmp_path / "source_check.png").read_bytes()[:4] == b"\x89PNG"
    with open(tmp_path / "source_check.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["task"], r["policy"]) for r in rows] == [("S1", "stored"), ("S1", "random")]
    assert float(rows[0]["reach_rate"]) == res["tasks"]["S1"]["stored"]["reach_rate"]
    js = json.loads((tmp_path / "source_check.json").read_text())
    assert js["tasks"] == res["tasks"] and "episodes" not in js


def test_bad_input_is_one_line(tmp_path, capsys):
    with pytest.raises(InputError, match="no goal of the arena"):
        source_policy_check(straight_weights(), ["S9"], **KW)
    with pytest.raises(InputError, match="one name per task"):
        source_policy_check(straight_weights(), ["S1", "S2"], **KW)
    with pytest.raises(InputError, match="entries"):  # a weight vector for another feature set
        source_policy_check(np.ones((1, 5 * 10)), ["S1"], **KW)
    bad = tmp_path / "w.npz"
    bad.write_bytes(b"not a zip file")
    assert main(["source-check", "--weights", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"evobot-sim: error: {bad}: not a readable")
    np.savez(bad, weights=straight_weights())
    with pytest.raises(InputError, match="'names'"):
        weights_from_file(bad)
    assert main(["source-check", "--study-dir", str(tmp_path)]) == 2
    assert "no summary.json" in capsys.readouterr().err


def test_env_kwargs_reach_the_env():
    
    n = robot_spec("tabular").n_features
    assert n != F
    kw = dict(KW, n_starts=1, horizon_s=1.0, env_kwargs={"physics": "fast", "representation": "tabular"})
    res = source_policy_check(np.zeros((1, N_ACTIONS * n)), ["S2"], **kw)
    assert res["config"]["env_kwargs"]["representation"] == "tabular" and res["horizon_steps"] == 3
    with pytest.raises(InputError, match=f"{N_ACTIONS} actions x {n} features"):
        source_policy_check(straight_weights(), ["S2"], **kw)


def test_weights_are_found_in_a_study_folder(tmp_path):
    from evobot_sim.studies.robot_config import RobotStudyConfig
    from evobot_sim.studies.robot_exploration import explore_job as _explore_job

    cfg = RobotStudyConfig(explore_s=10.0, physics="fast")
    W = np.random.default_rng(0).random((2, N_ACTIONS * F))
    key = job_key(Job(_explore_job, {"cfg": cfg.to_dict()}))
    _save(tmp_path / "jobs" / f"{key}.npz", {"weights": W, "patterns": np.array([[1.0, 0, 0], [0, 0, 1.0]]),
                                              "steps": 30})
    (tmp_path / "summary.json").write_text(json.dumps({"config": cfg.to_dict()}))
    got, names, study = weights_from_study(tmp_path)
    np.testing.assert_array_equal(got, W)
    assert names == ["S1", "S3"] and study["arena"] == "evobot"
    assert study["env_kwargs"]["physics"] == "fast"
    assert study["env_kwargs"]["localization_profile"] == cfg.localization


def test_a_study_folders_saved_source_weights_come_first(tmp_path):
    """A pooled demo caches its jobs in the demo folder, not the study's: the saved weights are what counts."""
    from evobot_sim.studies.robot_config import RobotStudyConfig
    from evobot_sim.studies.study_jobs import write_source_weights

    cfg = RobotStudyConfig(explore_s=10.0, physics="fast")
    W = np.random.default_rng(1).random((2, N_ACTIONS * F))
    write_source_weights(tmp_path / "source_weights.npz", W, ["S2", "S3"], np.array([[0, 1.0, 0], [0, 0, 1.0]]),
                         cfg.arena, cfg.representation, "fp")
    (tmp_path / "summary.json").write_text(json.dumps({"config": cfg.to_dict()}))
    got, names, _ = weights_from_study(tmp_path)  # no jobs/ folder at all
    np.testing.assert_array_equal(got, W)
    assert names == ["S2", "S3"]
    (tmp_path / "source_weights.npz").write_bytes(b"damaged")
    with pytest.raises(InputError, match="source_weights.npz: the source weights of this study are missing"):
        weights_from_study(tmp_path)
