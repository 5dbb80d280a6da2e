"""The robot ablation at a tiny scale: grid, budgets as windows of one run, checks, workers, bad input."""

import csv
import json

import numpy as np
import pytest

from agents.som.knowledge_base import KnowledgeBase
from evobot_sim.cli import main
from evobot_sim.studies.ablation import AblationConfig, run_ablation, windows
from evobot_sim.robot.features import robot_spec

TINY = AblationConfig(representations=("bins", "tiles"), arenas=("evobot_open",), runs=2, budgets_s=(5.0, 10.0),
                      explore_s=200.0, source_starts=2, source_horizon_s=5.0, arena_poses=300)


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    out = tmp_path_factory.mktemp("ablation")
    return out, run_ablation(TINY, out, workers=2, progress=False)


def test_windows_are_returns_per_100_s_of_the_first_all_and_last_part():
    r = np.array([[-10.0] * 6 + [100.0] * 3])  # 9 steps at 3 Hz = 3 s
    w = windows(r, hz=3.0, first_s=1.0)  # windows of 3 steps = 1 s
    assert w["first"][0] == pytest.approx(-30 * 100) and w["last"][0] == pytest.approx(300 * 100)
    assert w["all"][0] == pytest.approx((-60 + 300) / 3 * 100)


def test_grid_writes_one_row_per_cell_strategy_and_target(grid):
    out, s = grid
    for f in ("ablation.png", "ablation.csv", "arena_check.png", "arena_check.csv", "summary.json"):
        assert (out / f).stat().st_size > 0, f
    rows = list(csv.DictReader((out / "ablation.csv").open()))
    assert len(rows) == len(TINY.cells) * len(TINY.strategies) * len(TINY.targets)
    assert {r["strategy"] for r in rows} == {"epsilon_greedy", "som_advice", "greedy"}
    assert all(int(r["runs"]) == TINY.runs for r in rows)
    # a step earns at least -100: per 100 s that is at most -100 * 300 below zero
    assert all(-30_000 <= float(r["return_per_100s_first_5s"]) <= 30_000 for r in rows)
    assert json.loads((out / "summary.json").read_text())["config"]["budgets_s"] == [5.0, 10.0]
    assert 0 < s["arena_check"]["evobot_open"]["close_share"] < 1
    # SOM advice against each other strategy, per cell and window
    assert set(s["som_advice_minus"]) == {f"evobot_open-{r}:som_advice-{o}:T1" for r in TINY.representations
                                          for o in ("epsilon_greedy", "greedy")}
    d = s["som_advice_minus"]["evobot_open-bins:som_advice-greedy:T1"]["first"]
    som, greedy = (s["returns_per_100s"][f"evobot_open-bins:{x}:T1"]["first"][0] for x in ("som_advice", "greedy"))
    assert d[0] == pytest.approx(som - greedy, abs=0.02)


def test_each_cell_has_its_own_representation_kb_and_source_check(grid):
    out, s = grid
    # the physics floor's steps: each cell's exploration and every target run (their whole budget), plus
    # the source checks' episodes (at least one step each, at most the horizon)
    c = TINY.study(*TINY.cells[0])
    n_cells, n_runs = len(TINY.cells), len(TINY.strategies) * TINY.runs * len(TINY.targets)
    fixed = n_cells * (c.steps(c.explore_s) + n_runs * c.steps(c.run_s))
    episodes = sum(2 * TINY.source_starts * len(src["tasks"]) for src in s["source_check"].values())
    assert fixed + episodes <= s["control_steps"] <= fixed + episodes * c.steps(c.source_horizon_s)
    for rep in TINY.representations:
        cell = out / "cells" / f"evobot_open-{rep}"
        kb = KnowledgeBase.load(cell / "knowledge_base.npz")
        assert kb.fingerprint == robot_spec(rep, size=1.8, n_env=3).fingerprint
        src = s["source_check"][f"evobot_open-{rep}"]
        assert isinstance(src["transfer_evaluable"], bool) and src["verdict"]
        if src["tasks"]:
            assert (cell / "source_check.csv").stat().st_size > 0
            for t in src["tasks"].values():
                assert 0 <= t["stored_reach"] <= 1 and 0 <= t["random_reach"] <= 1
    bins, tiles = (s["returns_per_100s"][f"evobot_open-{r}:epsilon_greedy:T1"] for r in TINY.representations)
    assert bins != tiles  # the representation really changes the learner (same seeds otherwise)


def test_results_are_identical_with_one_and_two_workers(grid, tmp_path):
    out, s2 = grid
    s1 = run_ablation(TINY, tmp_path, workers=1, progress=False)
    assert json.dumps(s1["returns_per_100s"], sort_keys=True) == json.dumps(s2["returns_per_100s"], sort_keys=True)
    assert (tmp_path / "ablation.csv").read_text() == (out / "ablation.csv").read_text()


def test_bad_budgets_are_one_line_and_exit_2(tmp_path, capsys):
    assert main(["ablation", "--out", str(tmp_path), "--budgets", "600", "300"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "budgets" in err[0]
    assert not any(tmp_path.iterdir())  # nothing was written


def test_the_grid_takes_the_controls_and_the_selection_rule(tmp_path):
    """Fixed_source (one arm per source), unrelated_kb and som_advice_td run in the ablation grid too."""
    from dataclasses import replace

    cfg = replace(TINY, representations=("tiles_gate",), runs=1, budgets_s=(3.0, 5.0), source_learner="fqi",
                  strategies=("som_advice", "fixed_source", "unrelated_kb", "som_advice_td"))
    s = run_ablation(cfg, tmp_path, workers=2, progress=False)
    sources = [n for n in s["source_check"]["evobot_open-tiles_gate"]["tasks"]]
    rows = list(csv.DictReader((tmp_path / "ablation.csv").open()))
    cell = tmp_path / "cells" / "evobot_open-tiles_gate"
    with np.load(cell / "source_weights.npz") as z:
        names = [str(n) for n in z["names"]]
    assert set(sources) <= set(names) and names
    want = {"som_advice", "unrelated_kb", "som_advice_td"} | {f"fixed_source:{n}" for n in names}
    assert {r["strategy"] for r in rows} == want
    assert (cell / "knowledge_base_unrelated.npz").is_file()
    assert set(s["som_advice_minus"]) == {f"evobot_open-tiles_gate:som_advice-{o}:T1" for o in want - {"som_advice"}}


def test_each_cell_study_gets_the_grids_check_sizes():
    """The cells' source and arena checks are sized by the grid's config, not by the study's defaults."""
    c = TINY.study("bins", "evobot_open")
    assert (c.source_starts, c.source_horizon_s, c.arena_poses) == (2, 5.0, 300)


def test_a_rerun_from_the_cache_counts_no_control_steps_as_run(grid):
    out, s = grid
    assert s["control_steps_run"] == s["control_steps"]  # the first run made every step itself
    again = run_ablation(TINY, out, workers=1, progress=False)  # every job now comes from the cache
    assert again["control_steps"] == s["control_steps"] and again["control_steps_run"] == 0
