"""The filterpy EKF: shapes, angle wrapping, accuracy over a 300 s physics drive, seeding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evobot_sim.robot.body import load_into
from evobot_sim.robot.drive import ControlTiming, run_control_step
from evobot_sim.robot.localization import (LocalizationNoise, PoseEKF, PoseEstimator, dead_reckon,
                                     wrap_angle)

TIMING = ControlTiming()
NOISE = LocalizationNoise()


@pytest.fixture(scope="module")
def drive(model, plane_client):
    """300 s of random actions at 3 Hz in PyBullet: true wheel travel and poses per step."""
    with plane_client(TIMING) as cid:
        h = load_into(cid, (0.0, 0.0, 0.0), model)
        rng = np.random.default_rng(2024)
        start, angles = h.pose2d(), h.wheel_angles()
        travel, poses = [], []
        for _ in range(int(300 * TIMING.control_hz)):
            run_control_step(h, TIMING, int(rng.integers(5)))
            new = h.wheel_angles()
            travel.append((new - angles) * model.wheel_radius)
            angles = new
            poses.append(h.pose2d())
        return start, np.array(travel), np.array(poses)


def _run(model, drive, seed, noise=NOISE):
    start, travel, poses = drive
    est = PoseEstimator(model.track_width, TIMING.control_dt, np.random.default_rng(seed),
                        noise, x0=start)
    dr = start.copy()
    out = {"ekf": [], "dr": [], "fix_err": [], "cov": []}
    for (dl, drt), true in zip(travel, poses):
        out["ekf"].append(est.step(dl, drt, true))
        out["cov"].append(est.ekf.cov)
        dr = dead_reckon(dr, *est.last_odometry, model.track_width)
        out["dr"].append(dr)
        if est.last_fix is not None:
            out["fix_err"].append(est.last_fix - true[:2])
    return {k: np.array(v) for k, v in out.items()}


def _rmse(xy_err) -> float:
    return float(np.sqrt(np.mean(np.sum(np.square(xy_err), axis=-1))))


def test_wrap_angle():
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    np.testing.assert_allclose(wrap_angle([0.1, -7.0, 2 * math.pi]),
                               [0.1, -7.0 + 2 * math.pi, 0.0], atol=1e-12)


def test_u_must_be_a_column():
    ekf = PoseEKF(0.098)
    ekf.dt = 0.5
    with pytest.raises(ValueError, match=r"\(2, 1\)"):
        ekf.predict(u=np.array([0.1, 0.0]))  # flat u: filterpy would make x (3, 3)
    ekf.predict(u=np.array([[0.1], [0.0]]))
    assert ekf.x.shape == (3, 1) and ekf.x[0, 0] == pytest.approx(0.05)


def test_heading_update_wraps_across_pi():
    ekf = PoseEKF(0.098, x0=(0.0, 0.0, math.pi - 0.01))
    ekf.update_heading(-math.pi + 0.01)  # 0.02 rad away, across the +-pi seam
    assert abs(wrap_angle(ekf.pose[2] - math.pi)) < 0.011
    assert abs(ekf.y[0, 0]) == pytest.approx(0.02)  # residual wrapped, not 2 pi - 0.02
    ekf.predict_odometry(0.0, 0.05, 1 / 3)  # turning left across the seam
    assert -math.pi <= ekf.pose[2] <= math.pi


def test_fix_schedule():
    est = PoseEstimator(0.098, 1 / 3, np.random.default_rng(0))
    fixes = []
    for _ in range(9):
        est.step(0.01, 0.01, (0, 0, 0))
        fixes.append(est.last_fix is not None)
    assert fixes == [False, False, True] * 3  # 1 Hz at 3 Hz control
    assert PoseEstimator(0.098, 1 / 3, np.random.default_rng(0),
                         LocalizationNoise(fix_hz=0)).fix_every == 0


def test_encoders_see_the_physics_without_slip(model, drive):
    start, travel, poses = drive
    before = np.vstack([start, poses[:-1]])
    yaw_step = wrap_angle(poses[:, 2] - before[:, 2])
    encoder_step = (travel[:, 1] - travel[:, 0]) / model.track_width
    assert np.abs(yaw_step - encoder_step).max() < 0.01  # rad per control step
    dist = np.hypot(*(poses[:, :2] - before[:, :2]).T)
    assert np.abs(dist - np.abs(travel.mean(axis=1))).max() < 0.003


def test_ekf_beats_the_raw_fixes_and_dead_reckoning_drifts(model, drive):
    _, _, poses = drive
    r = _run(model, drive, seed=1)
    ekf_err = r["ekf"][:, :2] - poses[:, :2]
    fix_rmse = _rmse(r["fix_err"])
    assert fix_rmse == pytest.approx(NOISE.fix_sigma_m * math.sqrt(2), rel=0.15)
    ekf_rmse = _rmse(ekf_err)
    assert ekf_rmse < 0.7 * fix_rmse  # below the raw measurement noise
    # bounded: no growth over the run, never far off
    thirds = [_rmse(e) for e in np.array_split(ekf_err, 3)]
    assert max(thirds) < 0.02 and np.hypot(*ekf_err.T).max() < 0.06
    # heading within the IMU's noise
    th_err = wrap_angle(r["ekf"][:, 2] - poses[:, 2])
    assert np.sqrt(np.mean(th_err ** 2)) < NOISE.yaw_sigma_rad
    # dead reckoning from the same noisy odometry drifts away
    dr_err = np.hypot(*(r["dr"][:, :2] - poses[:, :2]).T)
    assert _rmse(r["dr"][:, :2] - poses[:, :2]) > 5 * ekf_rmse
    assert dr_err[-100:].mean() > 0.15 and dr_err[-100:].mean() > 10 * thirds[-1]


def test_ekf_is_consistent(model, drive):
    _, _, poses = drive
    r = _run(model, drive, seed=3)
    e = r["ekf"] - poses
    e[:, 2] = wrap_angle(e[:, 2])
    nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(r["cov"]), e)
    assert 1.5 < nees.mean() < 6.0  # 3 for a perfectly matched filter
    assert np.mean(nees < 11.34) > 0.9  # chi2(3) 99 % bound


def test_same_seed_same_estimate(model, drive):
    a, b, c = (_run(model, drive, s)["ekf"] for s in (5, 5, 6))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_without_position_fixes_the_position_drifts(model, drive):
    # the "evobot" profile: odometry + IMU yaw only, no absolute fix
    _, _, poses = drive
    runs = {hz: [_run(model, drive, seed, LocalizationNoise(fix_hz=hz)) for seed in (1, 3, 5)]
            for hz in (0.0, 1.0)}
    rmse = {hz: np.mean([_rmse(r["ekf"][:, :2] - poses[:, :2]) for r in rs])
            for hz, rs in runs.items()}
    assert rmse[0.0] > 2 * rmse[1.0]
    sd_end = {hz: math.sqrt(rs[0]["cov"][-1, 0, 0] + rs[0]["cov"][-1, 1, 1])
              for hz, rs in runs.items()}
    assert sd_end[0.0] > 5 * sd_end[1.0]  # the filter knows it drifts
    for r in runs[0.0]:
        th_err = wrap_angle(r["ekf"][:, 2] - poses[:, 2])
        assert np.abs(th_err).max() < 5 * NOISE.yaw_sigma_rad  # heading held by the IMU


# ------------------------------------------------------------------ the optimised paths
# PoseEKF and EvoBotEKF update F in place, move x in place and wrap with math.remainder
# (the speed target).  The references below are the straightforward form: every
# matrix built afresh, filterpy's plain predict/update.  Same seed, same inputs: the
# states and covariances must agree bit for bit.

from filterpy.kalman import ExtendedKalmanFilter  # noqa: E402

from evobot_sim.robot.localization_profiles import EvoBotEKF, EvoBotEstimator, make_estimator  # noqa: E402


class _RefPoseEKF(ExtendedKalmanFilter):
    """The unicycle EKF written plainly (the form before the speed work)."""

    def __init__(self, b, n, x0):
        super().__init__(dim_x=3, dim_z=1, dim_u=2)
        self.b, self.n = b, n
        self.x = np.array(x0, float).reshape(3, 1)
        self.x[2, 0] = wrap_angle(self.x[2, 0])
        self.P = np.diag([n.init_sigma_xy_m ** 2, n.init_sigma_xy_m ** 2, n.init_sigma_theta_rad ** 2])

    def predict_x(self, u=0):
        v, w = float(u[0, 0]), float(u[1, 0])
        dt, th = self.dt, float(self.x[2, 0])
        phi = th + w * dt / 2.0
        c, s = math.cos(phi), math.sin(phi)
        self.F = np.array([[1.0, 0.0, -v * dt * s], [0.0, 1.0, v * dt * c], [0.0, 0.0, 1.0]])
        V = np.array([[dt * c, -v * dt * dt / 2.0 * s], [dt * s, v * dt * dt / 2.0 * c], [0.0, dt]])
        self.Q = V @ self.M @ V.T
        self.x = self.x + np.array([[v * dt * c], [v * dt * s], [w * dt]])

    def step(self, dl, dr, dt, yaw, fix):
        n, b = self.n, self.b
        var_l = (n.odom_frac * dl) ** 2 + n.odom_floor_m ** 2
        var_r = (n.odom_frac * dr) ** 2 + n.odom_floor_m ** 2
        c = (var_r - var_l) / (2.0 * b)
        self.M = np.array([[(var_l + var_r) / 4.0, c], [c, (var_l + var_r) / (b * b)]]) / (dt * dt)
        self.dt = dt
        self.predict(u=np.array([[(dl + dr) / (2.0 * dt)], [(dr - dl) / (b * dt)]]))
        self.x[2, 0] = wrap_angle(self.x[2, 0])
        if fix is None:
            H, z, R = np.array([[0.0, 0.0, 1.0]]), np.array([[yaw]]), np.array([[n.yaw_sigma_rad ** 2]])
        else:
            H = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
            z = np.array([[yaw], [fix[0]], [fix[1]]])
            R = np.diag([n.yaw_sigma_rad ** 2, n.fix_sigma_m ** 2, n.fix_sigma_m ** 2])

        def residual(a, b_):
            y = a - b_
            y[0, 0] = wrap_angle(y[0, 0])
            return y

        self.update(z, lambda x: H, lambda x: H @ x, R=R, residual=residual)
        self.x[2, 0] = wrap_angle(self.x[2, 0])


def _synthetic(n=600, seed=11):
    """Wheel travel and 'true' poses that sweep headings across +-pi and both signs of motion."""
    rng = np.random.default_rng(seed)
    travel = rng.uniform(-0.05, 0.05, (n, 2))
    poses = np.c_[rng.uniform(0.0, 1.8, (n, 2)), rng.uniform(-math.pi, math.pi, n)]
    return travel, poses


@pytest.mark.parametrize("noise", [NOISE, LocalizationNoise.fitted(), LocalizationNoise(fix_hz=0)],
                         ids=["hand", "fitted-with-drift", "no-fix"])
def test_pose_estimator_equals_plain_filterpy_bit_for_bit(noise):
    travel, poses = _synthetic()
    x0 = (0.3, 0.4, math.pi - 0.01)
    est = PoseEstimator(0.098, 1 / 3, np.random.default_rng(4), noise, x0, ekf=PoseEKF)  # filterpy's form
    ref = _RefPoseEKF(0.098, noise, x0)
    seen = {}
    ekf = est.ekf

    def spy_heading(yaw, _orig=ekf.update_heading):
        seen["yaw"], seen["fix"] = yaw, None
        _orig(yaw)

    def spy_heading_position(yaw, xy, _orig=ekf.update_heading_position):
        seen["yaw"], seen["fix"] = yaw, (float(xy[0]), float(xy[1]))
        _orig(yaw, xy)

    ekf.update_heading, ekf.update_heading_position = spy_heading, spy_heading_position
    fixes = 0
    for (dl, dr), true in zip(travel, poses):
        out = est.step(dl, dr, true)
        ref.step(*est.last_odometry, 1 / 3, seen["yaw"], seen["fix"])
        fixes += seen["fix"] is not None
        np.testing.assert_array_equal(ekf.x, ref.x)
        np.testing.assert_array_equal(ekf.P, ref.P)
        np.testing.assert_array_equal(out, ref.x.ravel())
    np.testing.assert_array_equal(ekf.F, ref.F)
    np.testing.assert_array_equal(ekf.Q, ref.Q)
    assert fixes == (len(travel) // 3 if noise.fix_hz else 0)


def test_estimates_are_fresh_arrays_never_views_of_the_state():
    # x is moved in place: what the caller got before must not move with it
    est = PoseEstimator(0.098, 1 / 3, np.random.default_rng(0))
    first = est.step(0.02, 0.03, (0.0, 0.0, 0.0))
    kept, pose, cov = first.copy(), est.ekf.pose, est.ekf.cov
    for _ in range(5):
        est.step(0.02, 0.03, (0.0, 0.0, 0.0))
    np.testing.assert_array_equal(first, kept)
    assert not np.array_equal(first, est.ekf.pose)  # the filter did move
    assert not np.shares_memory(pose, est.ekf.x) and not np.shares_memory(cov, est.ekf.P)
    assert not np.shares_memory(est.ekf.x_prior, est.ekf.x)
    assert not np.shares_memory(est.ekf.x_post, est.ekf.x)


def test_jacobian_written_in_place_matches_a_finite_difference():
    ekf = PoseEKF(0.098, x0=(0.1, 0.2, 2.5))
    ekf.M = np.diag([1e-4, 1e-3])
    ekf.dt = 1 / 3
    u = np.array([[0.1], [0.8]])

    def f(x):
        e = PoseEKF(0.098, x0=x)
        e.dt, e.M = ekf.dt, ekf.M
        e.predict_x(u)
        return e.x.ravel()

    x0 = ekf.x.ravel().copy()
    for _ in range(2):  # twice: the second call rewrites the first one's entries
        ekf.x = x0.reshape(3, 1).copy()
        ekf.predict_x(u)
    J = np.column_stack([(f(x0 + h) - f(x0 - h)) / 2e-6 for h in np.eye(3) * 1e-6])
    np.testing.assert_allclose(ekf.F, J, atol=1e-8)


class _RefEvoBotEKF(ExtendedKalmanFilter):
    """The 5-state EvoBot EKF written plainly (every matrix afresh)."""

    def __init__(self, ekf: EvoBotEKF):
        super().__init__(dim_x=5, dim_z=5)
        self.b, self.q, self.dt = ekf.track_width, ekf.speed_q, ekf.dt
        self.x, self.P, self.Q_model = ekf.x.copy(), ekf.P.copy(), ekf.Q_model.copy()
        self.H = np.array([[0, 0, 1, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1],
                           [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]], float)

    def step(self, z_speeds, R_speeds, yaw, r_yaw):
        self.F = np.eye(5)
        self.Q = np.diag([0.0, 0.0, 0.0, self.q ** 2, self.q ** 2])
        super().predict()
        H = self.H[1:]
        self.update(np.asarray(z_speeds, float).reshape(4, 1), lambda x: H, lambda x: H @ x, R=R_speeds)
        b, dt = self.b, self.dt
        th, vr, vl = (float(self.x[i, 0]) for i in (2, 3, 4))
        v, w = (vr + vl) / 2.0, (vr - vl) / b
        phi = th + w * dt / 2.0
        c, s = math.cos(phi), math.sin(phi)
        a = v * dt * dt / (2.0 * b)
        F = np.eye(5)
        F[0, 2], F[1, 2] = -v * dt * s, v * dt * c
        F[:3, 3:] = [[dt * c / 2 - a * s, dt * c / 2 + a * s], [dt * s / 2 + a * c, dt * s / 2 - a * c],
                     [dt / b, -dt / b]]
        self.x[:3, 0] += [v * dt * c, v * dt * s, w * dt]
        self.x[2, 0] = wrap_angle(self.x[2, 0])
        self.P = F @ self.P @ F.T + self.Q_model
        H = self.H[:1]

        def residual(a_, b_):
            y = a_ - b_
            y[0, 0] = wrap_angle(y[0, 0])
            return y

        self.update(np.array([[yaw]]), lambda x: H, lambda x: H @ x, R=np.array([[r_yaw]]), residual=residual)
        self.x[2, 0] = wrap_angle(self.x[2, 0])


def test_evobot_profile_equals_plain_filterpy_bit_for_bit():
    travel, poses = _synthetic(seed=12)
    est = make_estimator("evobot", 0.098, 1 / 3, np.random.default_rng(9), x0=(0.5, 0.5, -3.1))
    assert isinstance(est, EvoBotEstimator)
    ref = _RefEvoBotEKF(est.ekf)
    seen = {}

    def spy_speeds(z, R, _orig=est.ekf.update_speeds):
        seen["speeds"] = (list(z), R.copy())
        _orig(z, R)

    def spy_heading(yaw, R, _orig=est.ekf.update_heading):
        seen["heading"] = (yaw, R)
        _orig(yaw, R)

    est.ekf.update_speeds, est.ekf.update_heading = spy_speeds, spy_heading
    for (dl, dr), true in zip(travel, poses):
        out = est.step(dl, dr, true)
        ref.step(*seen["speeds"], *seen["heading"])
        np.testing.assert_array_equal(est.ekf.x, ref.x)
        np.testing.assert_array_equal(est.ekf.P, ref.P)
        np.testing.assert_array_equal(out, ref.x[:3, 0])
    # the inputs the filter got are the straightforward numpy ones
    n, p = est.noise, est.p
    dl, dr = est.last_odometry
    floor = n.odom_floor_m / est.control_dt
    R = seen["speeds"][1]
    np.testing.assert_array_equal(np.diag(R)[2:], (n.odom_frac * np.abs([dr, dl]) / est.control_dt) ** 2 + floor ** 2)
    assert p.flow_scale > 0


def test_batched_noise_draws_equal_separate_normal_calls_bit_for_bit():
    # PoseEstimator.step draws the step's noise in one standard_normal call (the speed target's
    # speed target); the reference draws it as rng.normal(0, sigma) one at a time
    for noise in (NOISE, LocalizationNoise.fitted(), LocalizationNoise(fix_hz=0)):
        travel, poses = _synthetic(n=300, seed=5)
        travel[::7] = 0.0  # held steps: sigma 0 (signed zeros below)
        travel[3::7] = -0.0
        travel[5::11] *= 1e-300
        est = PoseEstimator(0.098, 1 / 3, np.random.default_rng(9), noise, (0.2, 0.3, 1.0))
        ref_rng = np.random.default_rng(9)
        sign = float(ref_rng.choice((-1.0, 1.0))) if noise.yaw_drift_rad_per_s > 0 else 0.0
        seen = []
        est.ekf.update_heading = lambda yaw: seen.append((yaw, None))
        est.ekf.update_heading_position = lambda yaw, xy: seen.append((yaw, xy))
        fixes = 0
        for k, ((dl, dr), true) in enumerate(zip(travel, poses), start=1):
            est.step(dl, dr, true)
            rdl = float(dl + ref_rng.normal(0.0, noise.odom_frac * abs(dl)))
            rdr = float(dr + ref_rng.normal(0.0, noise.odom_frac * abs(dr)))
            bias = sign * noise.yaw_drift_rad_per_s * k * (1 / 3)
            ryaw = math.remainder(float(true[2] + bias + ref_rng.normal(0.0, noise.yaw_sigma_rad)),
                                  2 * math.pi)
            yaw, xy = seen[-1]
            assert np.array([rdl, rdr, ryaw]).tobytes() == np.array([*est.last_odometry, yaw]).tobytes()
            if est.fix_every and k % est.fix_every == 0:
                rfix = true[:2] + ref_rng.normal(0.0, noise.fix_sigma_m, size=2)
                assert xy is est.last_fix and xy.tobytes() == rfix.tobytes() and xy.dtype == rfix.dtype
                fixes += 1
            else:
                assert xy is None and est.last_fix is None
        assert est.rng.random() == ref_rng.random()  # the same number of draws
        assert fixes == (100 if noise.fix_hz else 0)


def test_q_by_dot_equals_the_matmul_form_bit_for_bit():
    # predict_x forms Q = V M V^T with np.dot (less call overhead than @)
    rng = np.random.default_rng(1)
    for _ in range(20000):
        V = rng.standard_normal((3, 2)) * 10.0 ** rng.integers(-6, 3)
        A = rng.standard_normal((2, 2))
        M = A @ A.T * 10.0 ** rng.integers(-8, 0)
        assert np.dot(np.dot(V, M), V.T).tobytes() == (V @ M @ V.T).tobytes()
        assert V.dot(M).dot(V.T).tobytes() == (V @ M @ V.T).tobytes()  # the method form
