"""`bench target`: the by-part timing of a robot target run is the real job, and its parts add up.

No speed is asserted (``evobot-sim bench target`` prints it, beside the raw physics loop).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from evobot_sim.cli import main
from evobot_sim.commands.bench_target import demo_target_config
from evobot_sim.studies.target_parts import PARTS, random_kb, timed_job
from evobot_sim.envs.evobot import EvoBotEnv
from evobot_sim.robot.world import World
from evobot_sim.studies import target_runs


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    cfg = demo_target_config(run_s=6.0, targets=("T1",))
    path = tmp_path_factory.mktemp("kb") / "kb.npz"
    sha = random_kb(path, cfg.representation, nodes=2, seed=0)
    return cfg.to_dict(), "som_advice", 0, str(path), sha


def test_timed_job_returns_the_plain_jobs_result_and_restores_every_timed_call(job):
    before = (EvoBotEnv.step, World.step, target_runs.learn, target_runs.make_env)
    plain = target_runs.target_job(*job)
    out, watch, seconds = timed_job(*job)
    assert sorted(out) == sorted(plain)
    for k in plain:
        assert np.array_equal(out[k], plain[k], equal_nan=True), k
    assert (EvoBotEnv.step, World.step, target_runs.learn, target_runs.make_env) == before
    n = int(plain["steps"].sum())
    assert n == 18
    # every control step went through the physics, the EKF, the learner and the strategy
    assert watch.calls["physics"] >= n and watch.calls["EKF"] >= n
    assert watch.calls["learning"] >= n and watch.calls["advice + selection"] >= n
    # exclusive times: the parts add up to the job (each timer's time is taken off the one it opened in)
    assert set(watch.seconds) == set(PARTS)
    assert all(v >= 0 for v in watch.seconds.values())
    assert sum(watch.seconds.values()) == pytest.approx(seconds, rel=0.02, abs=2e-3)
    assert watch.seconds["physics"] > watch.seconds["noise draws"]


def test_bench_target_cli_prints_every_part_beside_the_raw_loop(capsys):
    rc = main(["bench", "target", "--run-s", "3", "--rounds", "1", "--raw-s", "0.2", "--nodes", "2", "--json"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    (r,) = s["rounds"]
    assert s["representation"] == "tiles_gate" and s["protocol"] == "starts"
    assert r["control_steps"] == 27  # 9 control steps on each of T1..T3
    assert set(r["parts_s"]) == set(PARTS) and all(x > 0 for x in r["raw_rate"])
    assert sum(r["parts_s"].values()) == pytest.approx(r["timed_s"], rel=0.03, abs=5e-3)
