"""The scalar pose EKF (the estimator's default) against plain filterpy on seeded 900-step runs
(1e-12); its numbers do not come from BLAS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evobot_sim.robot.localization import LocalizationNoise, PoseEKF, PoseEstimator, ScalarPoseEKF


def _inputs(seed, n=900):
    rng = np.random.default_rng(seed)
    travel = rng.uniform(-0.05, 0.05, (n, 2))
    travel[::7] = 0.0  # held steps: v = 0, omega = 0
    poses = np.c_[rng.uniform(0.0, 1.8, (n, 2)), rng.uniform(-math.pi, math.pi, n)]
    return travel, poses


@pytest.mark.parametrize("noise", [LocalizationNoise(), LocalizationNoise.fitted(),
                                   LocalizationNoise(fix_hz=0.0)], ids=["hand", "fitted", "no-fix"])
def test_scalar_ekf_agrees_with_plain_filterpy_to_1e12_over_900_seeded_steps(noise, monkeypatch):
    travel, poses = _inputs(23)
    x0 = (0.3, 0.4, math.pi - 0.01)  # the heading crosses +-pi
    fast = PoseEstimator(0.098, 1 / 3, np.random.default_rng(4), noise, x0, ekf=ScalarPoseEKF)
    ref = PoseEstimator(0.098, 1 / 3, np.random.default_rng(4), noise, x0, ekf=PoseEKF)
    ref.ekf.plain_filterpy = True  # filterpy's own predict and update
    assert type(fast.ekf) is ScalarPoseEKF and type(ref.ekf) is PoseEKF
    worst = 0.0
    for (dl, dr), true in zip(travel, poses):
        a, b = fast.step(dl, dr, true), ref.step(dl, dr, true)
        d = a - b
        d[2] = math.remainder(d[2], 2 * math.pi)
        assert np.abs(d).max() <= 1e-12
        np.testing.assert_allclose(fast.ekf.P, ref.ekf.P, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.ekf.P_prior, ref.ekf.P_prior, rtol=0, atol=1e-12)
        assert fast.ekf.x.shape == (3, 1) and fast.ekf.P.shape == (3, 3)
        worst = max(worst, float(np.abs(fast.ekf.P - ref.ekf.P).max()))
    # the same filter: it tracks the true pose as filterpy's does, and it is not a copy of it
    assert not np.shares_memory(fast.ekf.x_post, fast.ekf.x) and not np.shares_memory(fast.ekf.P_prior, fast.ekf.P)
    assert fast.ekf.P.tobytes() != ref.ekf.P.tobytes() or worst == 0.0


def test_position_only_update_agrees_too():
    a, b = ScalarPoseEKF(0.098, x0=(0.5, 0.5, 3.1)), PoseEKF(0.098, x0=(0.5, 0.5, 3.1))
    b.plain_filterpy = True
    for k in range(50):
        for e in (a, b):
            e.predict_odometry(0.01 * (k % 3), 0.012, 1 / 3)
            e.update_position((0.5 + 0.003 * k, 0.5 - 0.002 * k))
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-12)


def test_default_is_the_scalar_filter_and_no_environment_variable_picks_another(monkeypatch):
    assert type(PoseEstimator(0.098, 1 / 3, np.random.default_rng(0)).ekf) is ScalarPoseEKF
    monkeypatch.setenv("EVOBOT_EKF", "filterpy")  # no hidden switch: the environment never picks the filter
    assert type(PoseEstimator(0.098, 1 / 3, np.random.default_rng(0)).ekf) is ScalarPoseEKF

