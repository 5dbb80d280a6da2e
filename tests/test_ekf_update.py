"""LeanEKF's update beside plain filterpy: same states, covariances and bookkeeping, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from filterpy.kalman import ExtendedKalmanFilter

from evobot_sim.robot import ekf_update
from evobot_sim.robot.ekf_update import LeanEKF
from evobot_sim.robot.localization import LocalizationNoise, PoseEKF, PoseEstimator
from evobot_sim.robot.localization_profiles import make_estimator

_SAVED = ("x", "P", "x_prior", "P_prior", "x_post", "P_post", "z", "K", "S", "SI", "y")


def _seeded_inputs(seed, n=900):
    rng = np.random.default_rng(seed)
    travel = rng.uniform(-0.05, 0.05, (n, 2))
    poses = np.c_[rng.uniform(0.0, 1.8, (n, 2)), rng.uniform(-math.pi, math.pi, n)]
    return travel, poses


def _pair(profile, noise, x0, seed):
    """The same estimator twice, one of them on filterpy's own update."""
    if profile == "tracked":
        lean = PoseEstimator(0.098, 1 / 3, np.random.default_rng(seed), noise, x0, ekf=PoseEKF)
        plain = PoseEstimator(0.098, 1 / 3, np.random.default_rng(seed), noise, x0, ekf=PoseEKF)
    else:
        lean = make_estimator(profile, 0.098, 1 / 3, np.random.default_rng(seed), x0=x0)
        plain = make_estimator(profile, 0.098, 1 / 3, np.random.default_rng(seed), x0=x0)
    plain.ekf.plain_filterpy = True
    assert isinstance(lean.ekf, LeanEKF) and not lean.ekf.plain_filterpy
    return lean, plain


@pytest.mark.parametrize("profile,noise", [("tracked", LocalizationNoise()), ("tracked", LocalizationNoise.fitted()),
                                           ("evobot", None)], ids=["hand", "fitted", "evobot"])
def test_lean_update_equals_plain_filterpy_over_900_seeded_steps(profile, noise, monkeypatch):
    calls = {"lean": 0, "plain": 0}
    inv, which = scipy.linalg.inv, ["lean"]

    def counting_inv(a, *args, **kw):
        calls[which[0]] += 1
        return inv(a, *args, **kw)

    monkeypatch.setattr(ekf_update.linalg, "inv", counting_inv)  # the same module object filterpy uses
    travel, poses = _seeded_inputs(19)
    lean, plain = _pair(profile, noise, (0.3, 0.4, math.pi - 0.01), 4)
    updates = 0
    for (dl, dr), true in zip(travel, poses):
        which[0] = "lean"
        a = lean.step(dl, dr, true)
        which[0] = "plain"
        b = plain.step(dl, dr, true)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        np.testing.assert_allclose(lean.ekf.P, plain.ekf.P, rtol=0, atol=1e-12)
        for name in _SAVED:
            x, y = getattr(lean.ekf, name), getattr(plain.ekf, name)
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
        updates += 1
    assert a.tobytes() == b.tobytes() and updates == 900
    assert not np.shares_memory(lean.ekf.z, lean.ekf.x) and not np.shares_memory(lean.ekf.x_post, lean.ekf.x)
    # filterpy's inv runs on every update; the lean one never for a 1 x 1 S (the heading-only
    # steps), only for the 3 x 3 (and 4 x 4) ones
    assert calls["plain"] >= 900 and calls["lean"] < calls["plain"]
    if profile == "tracked":
        assert calls["lean"] == 300  # a fix every third step: 600 of the 900 updates are 1 x 1


def test_reciprocal_of_a_1x1_is_lapacks_inverse_bit_for_bit():
    rng = np.random.default_rng(0)
    for _ in range(20000):
        s = np.array([[rng.random() * 10.0 ** rng.integers(-14, 6)]])
        assert (1.0 / s).tobytes() == scipy.linalg.inv(s).tobytes()


def test_unusual_arguments_fall_back_to_filterpy():
    def run(cls):
        ekf = cls(dim_x=2, dim_z=1)
        ekf.x = np.array([[1.0], [2.0]])
        ekf.P = np.eye(2) * 0.5
        H = np.array([[1.0, 0.5]])
        ekf.update(3.0, lambda x, k: H * k, lambda x, k: H.dot(x) * k, R=0.1, args=2.0, hx_args=(2.0,))
        return ekf

    a, b = run(LeanEKF), run(ExtendedKalmanFilter)  # scalar z and R, Jacobian arguments
    for name in ("x", "P", "K", "S", "y", "z"):
        assert np.asarray(getattr(a, name)).tobytes() == np.asarray(getattr(b, name)).tobytes(), name
