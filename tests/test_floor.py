"""The physics floor: a raw loop of known length counts exactly its steps; the floor report's arithmetic."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from evobot_sim.errors import InputError
from evobot_sim.robot.drive import ControlStepper
from evobot_sim.robot.floor import floor_rate, floor_report, measured_floor, physics_stages, raw_loop, raw_rate
from evobot_sim.robot.world import World


@pytest.fixture(scope="module")
def world():
    with World("evobot", physics="fast") as w:
        yield w


def _spy(world, monkeypatch):
    calls = {"step": 0, "rays": 0}
    step, rays = world.step, world.ir.true_distances

    def counted_step(a):
        calls["step"] += 1
        step(a)

    def counted_rays():
        calls["rays"] += 1
        return rays()

    monkeypatch.setattr(world, "step", counted_step)
    monkeypatch.setattr(world.ir, "true_distances", counted_rays)
    return calls


def test_raw_loop_of_known_length_runs_exactly_its_steps(monkeypatch):
    start = (0.9, 0.9, 0.4)
    with World("evobot", physics="fast") as w:  # fresh worlds: the same history on both sides
        w.place_robot(start)
        calls = _spy(w, monkeypatch)
        assert raw_loop(w, 37, np.random.default_rng(3)) == 37
        assert calls == {"step": 37, "rays": 37}
        end = w.robot.pose2d()
    monkeypatch.undo()
    # the same 37 commands by hand, one control step each: the same final pose, bit for bit
    with World("evobot", physics="fast") as w:
        w.place_robot(start)
        stepper = ControlStepper(w.robot, w.timing)
        for c in np.random.default_rng(3).integers(0, 6, 37).tolist():
            stepper(None if c == 5 else c)
            w.ir.true_distances()
        assert w.robot.pose2d().tobytes() == end.tobytes()
        stepper(0)  # one step more moves it: the count matters
        assert w.robot.pose2d().tobytes() != end.tobytes()


def test_raw_rate_counts_steps_against_the_clock_it_is_given(world, monkeypatch):
    ticks = itertools.count()
    clock = lambda: 0.25 * next(ticks)  # noqa: E731  every read 0.25 s later: each block takes 0.25 s
    calls = _spy(world, monkeypatch)
    r = raw_rate(seconds=1.0, block=4, clock=clock, world=world)
    assert (r.steps, r.seconds, r.rate, r.physics) == (16, 1.0, 16.0, "fast")  # 4 blocks of 4
    assert calls["step"] == 16 and calls["rays"] >= 16  # (the start poses' checks cast rays too)
    one = raw_rate(seconds=1e-9, block=5, clock=clock, world=world)
    assert one.steps == 5 and one.seconds == 0.25  # at least one block
    with pytest.raises(InputError):
        raw_rate(seconds=0, world=world)


def test_raw_rate_on_its_own_world_measures_something_and_closes_it():
    r = raw_rate("fast", seconds=0.05, block=3)
    assert r.physics == "fast" and r.steps >= 3 and r.steps % 3 == 0 and r.seconds > 0 and r.rate > 0


def test_floor_report_arithmetic_and_line():
    out, line = floor_report(248_400, 2, 500.0, 425.0)
    assert out["floor_s"] == pytest.approx(248_400 / 850)
    assert out["floor_multiple"] == pytest.approx(500.0 / (248_400 / 850))
    assert round(out["floor_multiple"], 2) == 1.71 and round(out["floor_s"]) == 292
    assert line.startswith("wall 500.0 s = 1.71x the physics floor (248,400 control steps / (2 workers x 425")
    out, line = floor_report(1000, 2, 10.0, 100.0, stages={"physics": 10.0, "EKF": 4.0})
    assert out["floor_s"] == 5.0 and out["floor_multiple"] == 2.0
    assert out["stages_s"] == {"physics": 10.0, "EKF": 4.0, "pool overhead": 6.0}  # 2 x 10 s - 14 s
    assert "pool overhead 6.0 s (30 %)" in line and "physics 10.0 s (50 %)" in line
    for bad in [(-1, 2, 1.0, 1.0), (1, 0, 1.0, 1.0), (1, 1, 1.0, 0.0)]:
        with pytest.raises(InputError):
            floor_report(*bad)


def test_physics_stages_split_each_stage_into_its_physics_at_the_raw_rate_and_the_rest():
    st = physics_stages({"exploration": (30.0, 2000), "target runs": (50.0, 3000), "report": (4.0, 0)}, rate=250.0)
    assert st == pytest.approx({"physics": 20.0, "exploration beyond physics": 22.0,
                                "target runs beyond physics": 38.0, "report": 4.0})
    out, line = floor_report(5000, 2, 50.0, 250.0, stages=st)  # 2 x 50 s of workers: 84 s in stages
    assert out["stages_s"]["pool overhead"] == pytest.approx(16.0) and "physics 20.0 s (20 %)" in line
    with pytest.raises(InputError):
        physics_stages({}, rate=0.0)


def test_the_floor_takes_the_fastest_raw_rate_of_the_run_and_says_when_it_drifted():
    assert floor_rate([300.0, 450.0]) == 450.0 and floor_rate([420.0]) == 420.0
    with pytest.raises(InputError):
        floor_rate([])
    with pytest.raises(InputError):
        floor_rate([300.0, 0.0])
    out, line = floor_report(9000, 2, 20.0, floor_rate([300.0, 450.0]), measured=[300.0, 450.0])
    assert out["raw_steps_per_s"] == 450.0 and out["floor_s"] == 10.0 and out["floor_multiple"] == 2.0
    assert out["raw_steps_per_s_measured"] == [300.0, 450.0]
    assert "raw steps/s 300 at the start, 450 at the end, the fastest taken" in line
    assert "drifted 50 %" in line
    out, line = floor_report(9000, 2, 20.0, 450.0, measured=[440.0, 450.0])
    assert "the fastest taken" in line and "drifted" not in line


def test_measured_floor_keeps_the_rate_from_before_the_run_when_it_was_faster():
    out, line = measured_floor(30, 1, 1.0, "fast", seconds=0.05, before=1e9)
    assert out["raw_steps_per_s"] == 1e9 and out["raw_steps_per_s_measured"][0] == 1e9
    now = out["raw_steps_per_s_measured"][1]
    assert 0 < now < 1e9 and "drifted" in line
    out, _ = measured_floor(30, 1, 1.0, "fast", seconds=0.05)
    assert "raw_steps_per_s_measured" not in out and out["raw_steps_per_s"] > 0


def test_the_demos_floor_line_uses_the_rates_from_before_and_after_the_run():
    from evobot_sim.commands.demo import physics_floor
    from evobot_sim.studies.robot_config import RobotStudyConfig

    summaries = {"a": {"control_steps": 600, "stages": {"target runs": [4.0, 600]}}}
    cfg = RobotStudyConfig(physics="fast")
    out, line = physics_floor(summaries, {"a": cfg}, 2, 3.0, start_rate=1e9)
    assert out["raw_steps_per_s"] == 1e9 and len(out["raw_steps_per_s_measured"]) == 2
    assert out["stages_s"]["physics"] == pytest.approx(600 / 1e9)  # the stages split at the same rate
    assert "the fastest taken" in line


def test_jobs_from_the_cache_are_not_in_the_floor():
    # a rerun that made 600 of its 1,000 control steps (the rest read from the cache)
    out, line = floor_report(600, 2, 3.0, 100.0, cached_steps=400)
    assert out["floor_s"] == 3.0 and out["floor_multiple"] == 1.0 and out["control_steps_cached"] == 400
    assert "400 control steps of jobs from the cache not counted" in line
    out, line = floor_report(0, 2, 5.0, 100.0, cached_steps=1000)  # a rerun entirely from the cache
    assert math.isnan(out["floor_multiple"]) and "no physics floor" in line and "nan" not in line
    with pytest.raises(InputError):
        floor_report(10, 2, 1.0, 1.0, cached_steps=-1)
    # the demo counts the steps its stages ran, not the studies' totals
    from evobot_sim.commands.demo import physics_floor
    from evobot_sim.studies.robot_config import RobotStudyConfig

    summaries = {"a": {"control_steps": 1000, "stages": {"exploration": [0.0, 0], "target runs": [4.0, 600]}}}
    out, line = physics_floor(summaries, {"a": RobotStudyConfig(physics="fast")}, 2, 3.0, start_rate=1e9)
    assert out["control_steps"] == 600 and out["control_steps_cached"] == 400

    out, line = physics_floor({"a": {"control_steps": 1000, "stages": {"target runs": [0.0, 0]}}},
                              {"a": RobotStudyConfig(physics="fast")}, 2, 3.0, start_rate=1e9)
    assert line == "wall 3.0 s; no physics ran (every job came from the cache): no physics floor"
    assert out["raw_steps_per_s"] == 1e9 and out["control_steps_cached"] == 1000


def test_a_studys_stages_count_no_steps_for_jobs_from_the_cache():
    from evobot_sim.runner import JobTime
    from evobot_sim.studies.robot_study import stages

    ran, cached = JobTime("x", 2.0, 2.0, False), JobTime("y", 0.0, 0.0, True)
    results = [{"steps": [100]}, {"steps": [30, 20]}, {"steps": [7]}]
    st = stages({"steps": 500}, results, 1, [cached, ran, cached, ran, ran], {"report": 1.5})
    assert st["exploration"] == [0.0, 0] and st["checks"] == [2.0, 100]
    assert st["target runs"] == [2.0, 7] and st["replay"] == [2.0, 0] and st["report"] == [1.5, 0]
    st = stages({"steps": 500}, results, 1, [ran] * 5, {})
    assert st["exploration"] == [2.0, 500] and st["target runs"] == [4.0, 57]


def test_steps_run_counts_only_the_jobs_that_ran():
    from evobot_sim.robot.floor import steps_run
    from evobot_sim.runner import JobTime

    ran, cached = JobTime("a", 1.0, 1.0, False), JobTime("b", 0.0, 0.0, True)
    assert steps_run([{"steps": 500}, {"steps": [3, 4]}, {"x": 1}], [ran, cached, ran]) == 500
    assert steps_run([{"steps": [3, 4]}], [ran]) == 7 and steps_run([], []) == 0
