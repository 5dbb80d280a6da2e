"""A cached job is reused only if every input it read is the same.

The job key (:func:`evobot_sim.runner.job_key`) holds the config, the content of every
file the job's kwargs name, and the code version.  These tests edit each kind of input
in place — an arena file given by path, a knowledge base, a weights file, a packaged
file (URDF, fitted parameters, layout: part of the code version) — and check that
exactly the jobs that read it get new keys: those recompute, the others are reused.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from evobot_sim import runner
from evobot_sim.runner import Job, _digest_tree, job_key, run_jobs
from evobot_sim.studies.robot_study import RobotStudyConfig, run_robot_study

ROOT = Path(__file__).resolve().parents[1]


def _read_len(path: str, extra: int = 0) -> dict:
    return {"n": np.array([len(Path(path).read_bytes()) + extra])}


def _constant(x: int) -> dict:
    return {"x": np.array([x])}


def test_a_job_key_follows_the_content_of_the_files_it_names(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("one")
    b.write_text("two")
    ja, jb = Job(_read_len, {"path": str(a)}), Job(_read_len, {"path": str(b)})
    ka, kb = job_key(ja), job_key(jb)
    a.write_text("three")  # edited in place: same path, same config
    assert job_key(ja) != ka and job_key(jb) == kb
    nested = Job(_constant, {"x": 1, "cfg": {"arena": str(b), "list": [str(a)]}})
    k = job_key(nested)
    b.write_text("changed")
    assert job_key(nested) != k  # names at any depth count
    assert job_key(Job(_constant, {"x": 1, "cfg": {"arena": "evobot"}})) == \
        job_key(Job(_constant, {"x": 1, "cfg": {"arena": "evobot"}}))  # a packaged name: the code version covers it


def test_run_jobs_recomputes_only_the_jobs_whose_file_changed(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("x" * 3)
    b.write_text("y" * 5)
    jobs = [Job(_read_len, {"path": str(a)}), Job(_read_len, {"path": str(b)})]
    first = run_jobs(jobs, tmp_path / "cache", workers=1, progress=False)
    assert [int(r["n"][0]) for r in first] == [3, 5]
    a.write_text("x" * 7)
    keys_before = {p.name for p in (tmp_path / "cache" / "jobs").iterdir()}
    again = run_jobs(jobs, tmp_path / "cache", workers=1, progress=False)
    assert [int(r["n"][0]) for r in again] == [7, 5]  # the stale 3 is not reused
    new = {p.name for p in (tmp_path / "cache" / "jobs").iterdir()} - keys_before
    assert new == {f"{job_key(jobs[0])}.npz"}  # exactly one job recomputed


def test_the_code_version_covers_the_packaged_urdf_params_and_layouts(tmp_path):
    """Editing a shipped data file (URDF, fitted parameters, a layout) or a source changes the code version."""
    import shutil

    for sub in ("assets", "arena", "evobot_sim/params"):
        shutil.copytree(ROOT / sub, tmp_path / sub, ignore=shutil.ignore_patterns("__pycache__"))
    pats = ("*.py", "*.toml", "*.urdf", "*.json")
    roots = [tmp_path / "assets", tmp_path / "arena", tmp_path / "evobot_sim"]
    base = _digest_tree(roots, pats)
    for f in ("assets/urdf/evobot.urdf", "evobot_sim/params/evobot.json", "arena/evobot.toml", "arena/geometry.py"):
        p = tmp_path / f
        old = p.read_bytes()
        p.write_bytes(old + b"\n")
        assert _digest_tree(roots, pats) != base, f
        p.write_bytes(old)
        assert _digest_tree(roots, pats) == base
    assert runner.code_version() == runner.code_version()  # stable within a process
    assert "numpy=" in runner.code_version() and "pybullet=" in runner.code_version()


TINY = replace(RobotStudyConfig(), explore_s=200.0, runs=1, run_s=6.0, physics="fast", targets=("T1",),
               strategies=("epsilon_greedy", "som_advice"), source_starts=1, source_horizon_s=2.0, arena_poses=50)


def _keys(folder: Path) -> set[str]:
    return {p.name for p in (folder / "jobs").iterdir()}


def test_an_edited_arena_or_knowledge_base_recomputes_the_study_jobs_that_read_it(tmp_path):
    arena = tmp_path / "arena.toml"
    arena.write_text((ROOT / "arena" / "evobot.toml").read_text())
    out = tmp_path / "study"
    cfg = replace(TINY, arena=str(arena))
    s1 = run_robot_study(cfg, out, workers=1, progress=False)
    assert s1["source_tasks"], "the exploration must find a source task, or no target job runs"
    k1 = _keys(out)
    run_robot_study(cfg, out, workers=1, progress=False)
    assert _keys(out) == k1  # nothing changed: every job reused, nothing new
    # move goal T1 and the block obstacle, in place
    text = arena.read_text().replace("center = [0.70, 0.45]", "center = [0.75, 0.50]")
    arena.write_text(text.replace("center = [1.45, 0.40]", "center = [1.40, 0.45]"))
    s2 = run_robot_study(cfg, out, workers=1, progress=False)
    fresh = tmp_path / "fresh"
    run_robot_study(cfg, fresh, workers=1, progress=False)  # the edited arena's jobs, from nothing
    # every job reads the arena: none of the old results may be reused (the target jobs' keys also hold their
    # folder's knowledge-base path, so compare counts; exploration and source-check keys are folder-free)
    assert len(_keys(out) - k1) == len(_keys(fresh)) and (_keys(out) - k1) & _keys(fresh)
    assert s2["arena_check"] != s1["arena_check"]

    # a knowledge base given with --kb: the target jobs read the study's own KB (built from it), the
    # exploration does not
    kb_in = tmp_path / "kb_in.npz"
    (out / "knowledge_base.npz").replace(kb_in)
    out2 = tmp_path / "study2"
    run_robot_study(cfg, out2, workers=1, progress=False, kb_in=kb_in)
    before = _keys(out2)
    from agents.som.knowledge_base import KnowledgeBase

    kb = KnowledgeBase.load(kb_in)
    kb.add_task(np.random.default_rng(1).random(kb.n_actions * kb.n_features))  # edited in place
    kb.save(kb_in)
    run_robot_study(cfg, out2, workers=1, progress=False, kb_in=kb_in)
    new = _keys(out2) - before
    # only the target runs (one job per strategy x run) and the replay (its frames show the map) read the KB
    assert len(new) == len(cfg.strategies) * cfg.runs + 1
