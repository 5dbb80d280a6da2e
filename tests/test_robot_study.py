"""The robot study end to end at a tiny scale: discovery, knowledge base, targets, report, workers, bad input."""

import json
from dataclasses import replace

import numpy as np
import pytest

from agents.som.knowledge_base import KnowledgeBase, KnowledgeBaseError
from evobot_sim.cli import main
from evobot_sim.studies.robot_study import STRATEGIES, RobotStudyConfig, run_robot_study
from evobot_sim.studies.target_runs import target_job as _target_job
from evobot_sim.robot.features import paper_robot_spec, robot_tiles_spec

TINY = replace(RobotStudyConfig(), explore_s=200.0, runs=1, run_s=15.0, physics="fast", targets=("T1", "T2"),
               source_starts=2, source_horizon_s=5.0, arena_poses=300)
TILES = replace(TINY, representation="tiles", targets=("T1",), strategies=("epsilon_greedy", "som_advice", "som_advice_zero"))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("robot")
    return out, run_robot_study(TINY, out, workers=2, progress=False)


def test_study_discovers_tasks_builds_a_kb_and_writes_the_report(study):
    out, s = study
    assert s["source_tasks"], "random driving found no stimulus at all"
    assert set(s["source_tasks"]) <= {"S1", "S2", "S3"}
    kb = KnowledgeBase.load(out / "knowledge_base.npz")
    assert kb.n_nodes >= 4 and kb.dim == 5 * 803
    video = s["media"][-1]  # the first codec of BROWSER_CODECS this OpenCV writes (VP8 WebM here: no H.264 encoder)
    assert video in ("run.mp4", "run.webm") and [m for m in s["media"] if m.startswith("run.")] == [video]
    for f in ("clusters.png", "som_map.png", "returns.png", "curves.png", "runs.csv", "returns.csv", "summary.json", video):
        assert (out / f).stat().st_size > 0, f
    on_disk = json.loads((out / "summary.json").read_text())
    for t in ("T1", "T2"):
        for strat in ("epsilon_greedy", "som_advice"):
            row = on_disk["results"][t][strat]
            assert np.isfinite(row["mean_return"]) and row["runs"] == 1
            # every step earns -10, -100 or +100: a 15 s run (45 steps) is bounded accordingly
            assert -100 * 45 <= row["mean_return"] <= 100 * 45
    assert on_disk["results"]["T1"]["epsilon_greedy"]["advice_share"] == 0.0
    assert on_disk["results"]["T1"]["greedy"]["advice_share"] == 0.0  # the ε = 0 control ran too
    assert on_disk["results"]["T1"]["som_advice"]["advice_share"] > 0.3  # ε = 0.7 of the steps are advised
    ret = on_disk["kb_retention"]  # the retention of the stored sources, from the knowledge base's record
    assert ret["present"] and ret["tasks"] == len(s["source_tasks"]) and len(ret["curve"]["min"]) == ret["adds"] == 1
    assert abs(ret["final_min"] - min(on_disk["som_map"]["best_node_cosine_per_task"].values())) < 1e-4


def test_study_counts_the_control_steps_its_physics_floor_is_made_of(study):
    out, s = study
    # where the time went: every stage's seconds where it ran, and the stages' steps are the floor's steps
    assert list(s["stages"]) == ["exploration", "checks", "target runs", "replay", "knowledge base", "arena check"]
    assert sum(n for _, n in s["stages"].values()) == s["control_steps"]
    assert all(sec > 0 for sec, _ in s["stages"].values())
    runs = np.genfromtxt(out / "runs.csv", delimiter=",", names=True, dtype=None, encoding=None)
    explore = int(round(TINY.explore_s * TINY.control_hz))
    checks = s["control_steps"] - explore - int(runs["steps"].sum())
    assert s["exploration_steps"] == explore
    # every target run takes its whole budget (a reached goal re-places the robot and the run goes on)
    assert set(runs["steps"].tolist()) == {int(round(TINY.run_s * TINY.control_hz))}
    # the source checks' episodes: at least one step each, at most the horizon each (2 starts x 2 policies x sources)
    n_ep = 2 * TINY.source_starts * len(s["source_tasks"])
    assert n_ep <= checks <= n_ep * int(round(TINY.source_horizon_s * TINY.control_hz))


def test_study_runs_the_arena_and_source_checks_and_saves_the_source_weights(study):
    out, s = study
    assert 0.0 < s["arena_check"]["close_share"] < 1.0 and s["arena_check"]["layout"].endswith("evobot.toml")
    src = s["source_check"]
    assert set(src["tasks"]) == set(s["source_tasks"]) and isinstance(src["transfer_evaluable"], bool)
    for f in ("arena_check.png", "arena_check.csv", "source_check.png", "source_check.csv", "source_weights.npz"):
        assert (out / f).stat().st_size > 0, f
    with np.load(out / "source_weights.npz") as z:  # the learned source weights, not the SOM nodes
        assert [str(n) for n in z["names"]] == list(s["source_tasks"]) and z["weights"].shape == (len(s["source_tasks"]), 5 * 803)
        assert str(z["fingerprint"]) == KnowledgeBase.load(out / "knowledge_base.npz").fingerprint
        kb = KnowledgeBase.load(out / "knowledge_base.npz")
        assert not any(np.array_equal(w, n) for w in z["weights"] for n in kb.nodes)


def test_a_short_run_is_the_first_part_of_a_long_one(study):
    """The budgets: nothing in a target run depends on its length, so 300 s is the start of 600 s."""
    out, _ = study
    kb = str(out / "knowledge_base.npz")
    c = replace(TINY, targets=("T1",))
    short = _target_job(c.to_dict(), "som_advice", 0, kb, "x")
    long = _target_job(replace(c, run_s=2 * c.run_s).to_dict(), "som_advice", 0, kb, "x")
    n = short["rewards"].shape[1]
    assert long["rewards"].shape[1] == 2 * n and np.isfinite(long["rewards"]).all()
    assert np.array_equal(short["rewards"][0], long["rewards"][0, :n])
    assert short["rewards"][0].sum() == short["return"][0]  # the per-step log is what the return sums


def _same_with_one_worker(cfg, two_workers, tmp_path, files=("runs.csv",)) -> None:
    """The study rerun with 1 worker gives the 2-worker results and files, bit for bit."""
    out, s2 = two_workers
    s1 = run_robot_study(cfg, tmp_path, workers=1, progress=False)
    same = lambda a, b: json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)  # NaN-safe
    assert same(s1["results"], s2["results"]) and s1["source_tasks"] == s2["source_tasks"]
    for f in files:
        assert (tmp_path / f).read_text() == (out / f).read_text(), f


def test_results_do_not_depend_on_the_worker_count(study, tmp_path):
    _same_with_one_worker(TINY, study, tmp_path)


def test_continual_study_extends_a_saved_knowledge_base(study, tmp_path):
    out, _ = study
    before = KnowledgeBase.load(out / "knowledge_base.npz")
    s = run_robot_study(replace(TINY, targets=("T1",)), tmp_path, workers=1, progress=False, kb_in=out / "knowledge_base.npz")
    after = KnowledgeBase.load(tmp_path / "knowledge_base.npz")
    assert after.n_tasks == before.n_tasks + len(s["source_tasks"])


def test_a_corrupt_knowledge_base_is_refused_before_any_work(tmp_path, capsys):
    bad = tmp_path / "kb.npz"
    bad.write_bytes(b"not a zip")
    out = tmp_path / "out"
    assert main(["study", "--kb", str(bad), "--out", str(out), "--runs", "1", "--run-s", "3", "--explore-s", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0]
    assert not (out / "summary.json").exists()
    assert main(["demo", "--workers", "0"]) == 2


# ---------------------------------------------------------------- representations, logging
@pytest.fixture(scope="module")
def tiles_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("robot_tiles")
    return out, run_robot_study(TILES, out, workers=2, progress=False)


def test_the_default_strategies_and_their_seeds_are_unchanged():
    """The rng of a run is seeded with STRATEGIES.index: new strategies only ever go at the end."""
    assert STRATEGIES[:4] == ("epsilon_greedy", "som_advice", "som_advice_kb_update", "greedy")
    assert RobotStudyConfig().strategies == STRATEGIES[:4] and RobotStudyConfig().representation == "bins"
    with pytest.raises(ValueError, match="representation"):
        RobotStudyConfig(representation="rbf")
    with pytest.raises(ValueError, match="unknown strategies"):
        RobotStudyConfig(strategies=("epsilon_greedy", "softmax"))


def test_bins_study_logs_advice_differs_and_steps(study):
    out, s = study
    rows = (out / "runs.csv").read_text().splitlines()
    assert rows[0].endswith(",advice_differs_share,steps")
    assert s["representation"] == "bins" and s["n_features"] == 803
    assert s["feature_fingerprint"] == paper_robot_spec().fingerprint
    for t in ("T1", "T2"):
        adv = s["results"][t]["som_advice"]
        assert 0.0 <= adv["advice_differs_share"] <= 1.0 and adv["steps_per_run"] == 45
        assert s["results"][t]["epsilon_greedy"]["advice_differs_share"] is None  # never advised


def test_tiles_study_stores_tile_weights_under_the_tile_fingerprint(tiles_study, tmp_path, capsys):
    out, s = tiles_study
    tiles = robot_tiles_spec()
    assert s["representation"] == "tiles" and s["n_features"] == tiles.n_features == 7747
    assert s["feature_fingerprint"] == tiles.fingerprint and s["config"]["representation"] == "tiles"
    kb = KnowledgeBase.load(out / "knowledge_base.npz", fingerprint=tiles.fingerprint)
    assert kb.dim == 5 * 7747 and kb.n_tasks == len(s["source_tasks"]) >= 1
    with pytest.raises(KnowledgeBaseError, match="does not match"):
        KnowledgeBase.load(out / "knowledge_base.npz", fingerprint=paper_robot_spec().fingerprint)
    # a bins study refuses the tile knowledge base before any work, saying what each side holds
    with pytest.raises(KnowledgeBaseError, match=r"\('tiles' features\) does not match the study's representation 'bins'"):
        run_robot_study(TINY, tmp_path / "a", workers=1, progress=False, kb_in=out / "knowledge_base.npz")
    assert not (tmp_path / "a" / "summary.json").exists()
    capsys.readouterr()
    assert main(["study", "--kb", str(out / "knowledge_base.npz"), "--out", str(tmp_path / "b"), "--runs", "1",
                 "--run-s", "3", "--explore-s", "3", "--representation", "tabular", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'tiles' features" in err[0] and "'tabular'" in err[0]
    r = s["results"]["T1"]
    assert r["som_advice"]["advice_share"] > 0.3 and 0.0 <= r["som_advice"]["advice_differs_share"] <= 1.0
    assert r["som_advice_zero"]["steps_per_run"] == 45 and -4500 <= r["som_advice_zero"]["mean_return"] <= 4500


def test_tiles_results_do_not_depend_on_the_worker_count(tiles_study, tmp_path):
    _same_with_one_worker(TILES, tiles_study, tmp_path, files=("runs.csv", "curves.csv"))


def test_zero_init_controls_and_no_state_carried_between_runs(tiles_study):
    """A run gives the same numbers whatever ran before it in the process (a fresh world per run)."""
    out, s = tiles_study
    kb, cfg = str(out / "knowledge_base.npz"), TILES.to_dict()
    a = _target_job(cfg, "som_advice_zero", 0, kb, "t")
    uniform = _target_job(cfg, "som_advice", 0, kb, "t")
    b = _target_job(cfg, "som_advice_zero", 0, kb, "t")
    for key in ("return", "goals", "advice_share", "advice_differs_share", "curve", "weights_T1_run0"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert a["return"][0] == s["results"]["T1"]["som_advice_zero"]["mean_return"]  # = the pool's run
    assert uniform["return"][0] == s["results"]["T1"]["som_advice"]["mean_return"]
    # zero-initialised: 45 steps touch at most 45 x 11 of the 5 x 7747 weights; uniform [0, 1): none is 0
    assert (a["weights_T1_run0"] == 0).mean() > 0.95
    assert (uniform["weights_T1_run0"] == 0).mean() == 0.0


def test_pooled_studies_give_each_study_its_own_results(study, tiles_study, tmp_path):
    """The demo pools two configurations' jobs (run_robot_studies): each folder is what run_robot_study writes."""
    from evobot_sim.studies.robot_study import plan_study, run_robot_studies

    plans = [plan_study(TINY, tmp_path / "bins"), plan_study(TILES, tmp_path / "tiles")]
    pooled = run_robot_studies(plans, tmp_path, workers=2, progress=False)
    same = lambda a, b: json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)  # NaN-safe
    for (out, alone), s, name in zip((study, tiles_study), pooled, ("bins", "tiles")):
        assert same(s["results"], alone["results"]) and s["source_tasks"] == alone["source_tasks"], name
        for f in ("runs.csv", "curves.csv", "source_check.csv"):
            assert (tmp_path / name / f).read_text() == (out / f).read_text(), (name, f)
        assert (tmp_path / name / "knowledge_base.npz").read_bytes() == (out / "knowledge_base.npz").read_bytes()
    assert s["wall_time_s"] == pooled[0]["wall_time_s"]  # one pooled run
    from evobot_sim.runner import job_key

    for p in plans:  # the pooled jobs are cached in the pool's folder (the source checks in each study's own)
        assert (tmp_path / "jobs" / f"{job_key(p.exploration())}.npz").is_file()


# ---------------------------------------------------------------- the knowledge base's growth rule
def test_the_growth_rule_reaches_the_knowledge_base_and_the_kb_update_runs(tmp_path):
    from agents.som.retentive import GrowthRule

    cfg = replace(TINY, kb_rule="vigilance", kb_rho=0.9, strategies=("som_advice_kb_update",))
    s = run_robot_study(cfg, tmp_path, workers=1, progress=False)
    assert KnowledgeBase.load(tmp_path / "knowledge_base.npz").rule == GrowthRule("vigilance", 0.9)
    assert RobotStudyConfig.from_dict(s["config"]) == cfg
    for t in cfg.targets:  # every stored task (sources and the targets added so far) kept to rho after each add
        assert s["results"][t]["som_advice_kb_update"]["kb_min_cos_after_add"] >= 0.9 - 1e-12
    assert s["results"]["T2"]["som_advice_kb_update"]["kb_nodes"] >= s["results"]["T1"]["som_advice_kb_update"]["kb_nodes"]


def test_a_growth_rule_that_contradicts_a_saved_knowledge_base_or_a_lone_rho_is_one_line(study, tmp_path, capsys):
    out, _ = study  # its knowledge base stores with the paper's rule
    args = ["--out", str(tmp_path / "o"), "--runs", "1", "--run-s", "3", "--explore-s", "3"]
    assert main(["study", "--kb", str(out / "knowledge_base.npz"), "--kb-rule", "vigilance", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "knowledge_base.npz" in err[0] and "'paper'" in err[0] and "'vigilance'" in err[0]
    assert main(["study", "--kb-rho", "0.9", *args]) == 2
    assert "--kb-rho" in capsys.readouterr().err
    assert main(["ablation", "--kb-rule", "vigilance", "--kb-rho", "1.5", *args[:2]]) == 2
    assert not (tmp_path / "o").exists()
