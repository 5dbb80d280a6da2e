"""Job runner: identical results whatever the backend and worker count; cache keys never mix configs."""

import sys
from dataclasses import replace

import numpy as np
import pytest

from evobot_sim.errors import InputError
from evobot_sim.paper2d.config import Paper2DConfig
from evobot_sim.paper2d.study import discover_tasks, sequence_jobs
from evobot_sim.runner import job_key, run_jobs

TINY = replace(Paper2DConfig(), runs=2, episodes=2, runs_per_job=1, max_steps=60, eval_starts=5, eval_horizon=20,
               order="paper", explore_steps=400)


@pytest.fixture(scope="module")
def jobs():
    patterns, _ = discover_tasks(TINY)
    return sequence_jobs(TINY, patterns)


@pytest.fixture(scope="module")
def serial(jobs):
    return run_jobs(jobs, None, workers=1, progress=False)


def assert_same(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert set(ra) == set(rb)
        for k in ra:
            np.testing.assert_array_equal(np.asarray(ra[k]), np.asarray(rb[k]), err_msg=k)


def test_process_backend_one_and_two_workers_identical(jobs, serial):
    assert len(jobs) == 4  # 2 strategies x 2 run chunks
    assert_same(serial, run_jobs(jobs, None, workers=2, progress=False, backend="process"))


def test_ray_backend_identical_to_process(jobs, serial):
    pytest.importorskip("ray", reason="Ray is not installed (it is in the test extra: pip install -e .[test])")
    assert_same(serial, run_jobs(jobs, None, workers=2, progress=False, backend="ray"))


def test_ray_backend_without_ray_is_a_clear_input_error(jobs, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail
    with pytest.raises(InputError, match=r"pip install 'evobot-sim\[ray\]'"):
        run_jobs(jobs[:1], None, workers=2, progress=False, backend="ray")


def test_bad_backend_and_workers_are_input_errors(jobs):
    with pytest.raises(InputError, match="backend"):
        run_jobs(jobs, None, backend="dask")
    with pytest.raises(InputError, match="workers"):
        run_jobs(jobs, None, workers=0)


def test_job_keys_follow_the_config(jobs):
    patterns, _ = discover_tasks(TINY)
    other = sequence_jobs(replace(TINY, seed=1), patterns)
    assert not {job_key(j) for j in jobs} & {job_key(j) for j in other}
    # what a job does not use does not change its key: figures share jobs
    same = sequence_jobs(replace(TINY, epsilons=(0.3, 0.5)), patterns)
    assert {job_key(j) for j in jobs} < {job_key(j) for j in same}


@pytest.mark.parametrize("workers", [1, 2])
def test_episode_progress_reaches_every_job_unit_and_changes_nothing(jobs, serial, workers, monkeypatch):
    from evobot_sim import runner

    final = {}

    class RecordingBar(runner.tqdm):  # the real bar, remembering where it ended
        def close(self):
            final[self.desc] = (self.n, self.total)
            super().close()

    monkeypatch.setattr(runner, "tqdm", RecordingBar)
    assert all(j.units == 5 * 1 * TINY.episodes for j in jobs)  # 5 tasks x 1 run x episodes
    res = run_jobs(jobs, None, workers=workers, progress=True, desc="t")
    assert final["t (units)"] == (40, 40) and final["t"] == (4, 4)  # 4 jobs x 10 episodes
    assert_same(serial, res)
    assert runner._PROGRESS is None  # nothing left listening after the run


def _slow_square(x: int) -> dict:
    return {"y": np.array([x * x])}


@pytest.mark.parametrize("workers", [1, 2])
def test_every_job_says_its_seconds_and_a_cached_job_none_without_changing_its_result(tmp_path, workers):
    from evobot_sim.runner import Job, JobTime

    jobs = [Job(_slow_square, {"x": k}, f"sq{k}") for k in range(3)]
    times: list[JobTime] = []
    first = run_jobs(jobs, tmp_path, workers=workers, progress=False, times=times)
    assert [t.label for t in times] == ["sq0", "sq1", "sq2"] and not any(t.cached for t in times)
    assert all(t.wall_s > 0 and t.cpu_s >= 0 for t in times)
    assert [set(r) for r in first] == [{"y"}] * 3  # the seconds are not part of the result...
    again: list[JobTime] = []
    cached = run_jobs(jobs, tmp_path, workers=workers, progress=False, times=again)
    assert [set(r) for r in cached] == [{"y"}] * 3  # ... nor of what the cache holds
    assert [(t.cached, t.wall_s, t.cpu_s) for t in again] == [(True, 0.0, 0.0)] * 3
    assert [int(r["y"][0]) for r in cached] == [0, 1, 4]
