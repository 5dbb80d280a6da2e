"""The compiled pose EKF kernels against the Python-float reference (bit for bit), and the
heading wrap against ``math.remainder`` (bit for bit, the half-way cases included)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evobot_sim.robot.ekf_kernels import wrap_remainder
from evobot_sim.robot.localization import LocalizationNoise, PoseEstimator, ScalarPoseEKF
from numba import njit

TWO_PI = 2.0 * math.pi


@njit(cache=False)
def _wrap_all(xs):
    out = np.empty_like(xs)
    for i in range(xs.size):
        out[i] = wrap_remainder(xs[i])
    return out


def test_wrap_is_math_remainder_bit_for_bit():
    rng = np.random.default_rng(0)
    half = TWO_PI / 2.0
    edges = [0.0, -0.0, half, -half, 3 * half, -3 * half, 5 * half, TWO_PI, -TWO_PI, 1e-300, 5e-324, 1e300,
             np.nextafter(half, 4.0), np.nextafter(half, 0.0), np.nextafter(-half, -4.0), np.nextafter(3 * half, 0.0)]
    xs = np.concatenate([rng.normal(0.0, 4.0, 100_000), rng.uniform(-10.0, 10.0, 100_000),
                         rng.normal(0.0, 1e4, 10_000), np.array(edges)])
    got = _wrap_all(xs)
    want = np.array([math.remainder(x, TWO_PI) for x in xs])
    assert got.tobytes() == want.tobytes()  # the same bits, signs of zeros included


def _inputs(seed, n=900):
    rng = np.random.default_rng(seed)
    travel = rng.uniform(-0.05, 0.05, (n, 2))
    travel[::7] = 0.0  # held steps
    poses = np.c_[rng.uniform(0.0, 1.8, (n, 2)), rng.uniform(-math.pi, math.pi, n)]
    return travel, poses


@pytest.mark.parametrize("noise", [LocalizationNoise(), LocalizationNoise.fitted(), LocalizationNoise(fix_hz=0.0)],
                         ids=["hand", "fitted", "no-fix"])
def test_compiled_kernels_are_the_python_reference_bit_for_bit(noise):
    travel, poses = _inputs(5)
    x0 = (0.3, 0.4, math.pi - 0.01)  # the heading crosses +-pi
    fast = PoseEstimator(0.098, 1 / 3, np.random.default_rng(9), noise, x0, ekf=ScalarPoseEKF)
    ref = PoseEstimator(0.098, 1 / 3, np.random.default_rng(9), noise, x0, ekf=ScalarPoseEKF)
    ref.ekf.compiled = False
    assert fast.ekf.compiled
    for (dl, dr), true in zip(travel, poses):
        a, b = fast.step(dl, dr, true), ref.step(dl, dr, true)
        assert a.tobytes() == b.tobytes()
        for name in ("x", "P", "x_prior", "P_prior", "x_post", "P_post"):
            u, v = getattr(fast.ekf, name), getattr(ref.ekf, name)
            assert u.shape == v.shape and u.tobytes() == v.tobytes(), name
        assert fast.ekf._vw == ref.ekf._vw
    assert not np.shares_memory(fast.ekf.x_post, fast.ekf.x) and not np.shares_memory(fast.ekf.P_prior, fast.ekf.P)
    # position-only fixes too
    for e in (fast.ekf, ref.ekf):
        e.update_position((0.71, 0.33))
    assert fast.ekf.x.tobytes() == ref.ekf.x.tobytes() and fast.ekf.P.tobytes() == ref.ekf.P.tobytes()
