"""run_jobs_then: each job's follow-ups run in the same pool as soon as it is done, with the results of
two run_jobs calls (1 or 2 workers, from the cache or not), and a follow-up starts before the slowest
first job ends."""

from __future__ import annotations

import time

import numpy as np
import pytest

from evobot_sim.runner import Job, run_jobs, run_jobs_then


def draw(seed: int, n: int) -> dict:
    """A seeded result, and the moment it ended (for the overlap test); ``n`` > 1000: sleeps n ms first."""
    if n > 1000:
        time.sleep(n / 1000.0)
    return {"x": np.random.default_rng(seed).normal(size=3), "seed": seed, "end": time.time()}


def follow_up(seed: int, base: float) -> dict:
    return {"y": np.random.default_rng(seed).normal(size=2) + base, "seed": seed}


def _then(i: int, res: dict) -> list[Job]:
    base = float(res["x"][0])
    return [Job(follow_up, {"seed": 100 * (i + 1) + k, "base": base}, f"f{i}.{k}") for k in range(i + 2)]


FIRST = [Job(draw, {"seed": s, "n": 10}, f"d{s}") for s in range(3)]


def _staged(folder=None):
    first = run_jobs(FIRST, folder, workers=1, progress=False)
    follow = [_then(i, r) for i, r in enumerate(first)]
    flat = run_jobs([j for js in follow for j in js], folder, workers=1, progress=False)
    out, k = [], 0
    for js in follow:
        out.append(flat[k:k + len(js)])
        k += len(js)
    return first, out


def _same(a, b):
    assert set(a) == set(b)
    for key in a:
        if key != "end":
            np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)


@pytest.mark.parametrize("workers", [1, 2])
def test_results_are_those_of_two_staged_calls(workers, tmp_path):
    want_first, want_follow = _staged()
    times = []
    first, follow = run_jobs_then(FIRST, _then, tmp_path, workers=workers, progress=False, times=times)
    assert len(first) == 3 and [len(f) for f in follow] == [2, 3, 4]
    for a, b in zip(first, want_first):
        _same(a, b)
    for fa, fb in zip(follow, want_follow):
        for a, b in zip(fa, fb):
            _same(a, b)
    # times: the first jobs, then each one's follow-ups in turn
    assert [t.label for t in times] == ["d0", "d1", "d2", "f0.0", "f0.1", "f1.0", "f1.1", "f1.2",
                                        "f2.0", "f2.1", "f2.2", "f2.3"]
    assert not any(t.cached for t in times)
    # a rerun reads every job from the cache (then still builds the follow-ups) and returns the same
    again_times = []
    first2, follow2 = run_jobs_then(FIRST, _then, tmp_path, workers=workers, progress=False, times=again_times)
    assert all(t.cached for t in again_times) and len(again_times) == 12
    for a, b in zip(first2, first):
        _same(a, b)
    for fa, fb in zip(follow2, follow):
        for a, b in zip(fa, fb):
            _same(a, b)


def test_follow_ups_of_a_cached_job_run_and_a_missing_follow_up_is_recomputed(tmp_path):
    run_jobs(FIRST[:1], tmp_path, workers=1, progress=False)  # d0 cached, its follow-ups not
    times = []
    first, follow = run_jobs_then(FIRST, _then, tmp_path, workers=2, progress=False, times=times)
    assert [t.cached for t in times[:3]] == [True, False, False]
    assert not any(t.cached for t in times[3:])
    _, want = _staged()
    for fa, fb in zip(follow, want):
        for a, b in zip(fa, fb):
            _same(a, b)


def test_a_follow_up_starts_before_the_slowest_first_job_ends():
    jobs = [Job(draw, {"seed": 1, "n": 3000}, "slow"), Job(draw, {"seed": 2, "n": 10}, "quick")]

    def then(i, res):
        return [Job(draw, {"seed": 50 + i, "n": 10}, f"after{i}")]

    first, follow = run_jobs_then(jobs, then, None, workers=2, progress=False)
    quick_follow_up_end = follow[1][0]["end"]
    assert quick_follow_up_end < first[0]["end"]  # ran while the slow job was still running
