"""A robot study whose exploration finds no source task: the arms that need none run and
report, SOM advice uses a --kb it was given, and without any knowledge the SOM arms say so
in one line (never a traceback, never a row of NaNs)."""

from __future__ import annotations

import html
import json
import re

import numpy as np
import pytest

from agents.som.gsom import GSOMConfig
from agents.som.knowledge_base import KnowledgeBase
from evobot_sim.cli import main
from evobot_sim.robot.features import robot_spec
from evobot_sim.studies.study_jobs import skipped_arms

# the smallest study: 10 s of exploration (30 random steps find no goal), 1 run of 5 s per arm
TINY = ["study", "--explore-s", "10", "--runs", "1", "--run-s", "5", "--physics", "fast", "--workers", "1",
        "--no-progress"]


def _study(tmp_path, capsys, name, *extra):
    out = tmp_path / name
    rc = main([*TINY, "--out", str(out), *extra])
    text = capsys.readouterr().out
    return rc, text, json.loads((out / "summary.json").read_text())


def test_no_source_and_no_kb_runs_the_arms_that_need_none(tmp_path, capsys):
    rc, text, summary = _study(tmp_path, capsys, "bare")
    assert rc == 0 and summary["source_tasks"] == {}
    assert "nan" not in text.lower() and "None goals" not in text
    for target, row in summary["results"].items():
        assert set(row) == {"epsilon_greedy", "greedy"}, target
        for arm in row.values():
            assert arm["runs"] == 1 and np.isfinite(arm["mean_return"]) and arm["goals_per_run"] is not None
    lines = [ln for ln in text.splitlines() if "not run" in ln]
    assert lines == ["  not run: som_advice, som_advice_kb_update (no knowledge base to advise: the exploration "
                     "found no source task and no --kb was given)"]
    assert set(summary["skipped_arms"]) == {"som_advice", "som_advice_kb_update"}
    page = html.unescape(re.sub(r"<[^>]+>", "", (tmp_path / "bare" / "report.html").read_text(encoding="utf-8")))
    assert "not run: som_advice, som_advice_kb_update (no knowledge base to advise" in page
    assert not re.search(r"\bnan\b", page)  # what a reader sees: a single run's CI is n/a
    assert text.count("  T1  epsilon_greedy: ") == 1 and "greedy: -" in text


def test_no_source_with_kb_advises_from_the_given_knowledge_base(tmp_path, capsys):
    spec = robot_spec("bins", size=1.8, n_env=3)
    kb = KnowledgeBase(5, spec.n_features, spec.fingerprint, GSOMConfig(), seed=0)
    kb.build(np.random.default_rng(0).uniform(0, 1, (2, 5 * spec.n_features)))
    kb.save(tmp_path / "kb.npz")
    rc, text, summary = _study(tmp_path, capsys, "with_kb", "--kb", str(tmp_path / "kb.npz"))
    assert rc == 0 and summary["source_tasks"] == {} and summary["skipped_arms"] == {}
    assert "nan" not in text.lower() and "not run" not in text and "Traceback" not in text
    for row in summary["results"].values():
        assert set(row) == {"epsilon_greedy", "som_advice", "som_advice_kb_update", "greedy"}
        assert row["som_advice"]["runs"] == 1 and row["som_advice"]["advice_share"] > 0  # it did advise
    assert summary["kb_nodes"] == kb.n_nodes and "knowledge base: 4 nodes for 2 stored tasks" in text


@pytest.mark.parametrize("n_sources, kb_empty, kb_in, skipped", [
    (0, True, None, {"som_advice", "som_advice_td", "fixed_source", "sfql"}),
    (0, False, "kb.npz", {"fixed_source", "sfql"}),
    (2, False, None, set()),
])
def test_skipped_arms(n_sources, kb_empty, kb_in, skipped):
    arms = ("epsilon_greedy", "greedy", "som_advice", "som_advice_td", "fixed_source", "sfql", "unrelated_kb")
    got = skipped_arms(arms, n_sources, kb_empty, kb_in)
    assert set(got) == skipped
    assert all("no source task" in why for why in got.values())
