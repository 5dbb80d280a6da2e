"""The EvoBot step's own overhead -- what `bench env` times is the real step, and the
cheaper bookkeeping changes no number.

No timing is asserted here (speed is measured by ``evobot-sim bench env``, which prints the
overhead per control step and its breakdown by stage); these tests pin what a bug would break:

* ``bench_env_stages.timed_step`` (the step with a clock read between stages) returns what
  ``EvoBotEnv.step`` returns, bit for bit, and draws the same random numbers;
* the env's single draw per control step (EKF then IR) gives the numbers of separate
  ``rng.normal`` calls (the env against the plainly written reference is in
  ``tests/test_evobot_env.py``);
* the observation clipped on floats equals numpy's float32 clip at the edges (-0.0, NaN,
  numbers that round onto a bound);
* the EKF with its heading wrap written into filterpy's ``x_post`` in place equals plain
  filterpy over a seeded 900-step run: state, covariance, prior and posterior copies.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from evobot_sim.cli import main
from evobot_sim.commands import bench_env_stages as stages
from evobot_sim.envs.evobot import EvoBotEnv
from evobot_sim.robot.localization import LocalizationNoise, PoseEKF, PoseEstimator, wrap_angle


def _same(a, b, where):
    if isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where} {k}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, where
        assert a.tobytes() == b.tobytes(), where
    else:
        assert type(a) is type(b) and a == b, (where, a, b)


@pytest.mark.parametrize("kw", [dict(task="S1"), dict(task=None, localization_profile="evobot"),
                                dict(task="T1", goal_source="true", representation="tiles_gate")],
                         ids=["default", "evobot-profile", "true-pose-tiles-gate"])
def test_timed_step_returns_what_step_returns_bit_for_bit(kw):
    with EvoBotEnv(physics="fast", **kw) as env, EvoBotEnv(physics="fast", **kw) as timed:
        acc = [0] * len(stages.STAGES)
        for seed in (2, 5):
            _same(env.reset(seed=seed), timed.reset(seed=seed), "reset")
            for t, a in enumerate(np.random.default_rng(seed).integers(0, 5, 60).tolist()):
                out = env.step(a)
                _same(out, stages.timed_step(timed, a, acc), f"seed {seed} step {t}")
                if out[2] or out[3]:
                    break
            assert env.np_random.random() == timed.np_random.random()  # the same draws
    assert all(v > 0 for k, v in zip(stages.STAGES, acc) if k != "EKF update") and acc[2] == max(acc)
    with pytest.raises(ValueError, match="invalid action"):
        stages.timed_step(timed, 9, acc)


def test_one_draw_per_step_is_the_estimators_then_the_irs():
    # EvoBotEnv._draws: PoseEstimator.draws() numbers for the EKF, then 3 for the IR; the
    # EKF's step from those numbers equals PoseEstimator.step drawing its own
    noise = LocalizationNoise.fitted()
    a = PoseEstimator(0.098, 1 / 3, np.random.default_rng(7), noise, (0.4, 0.5, 3.0))
    b = PoseEstimator(0.098, 1 / 3, np.random.default_rng(7), noise, (0.4, 0.5, 3.0))
    rng = np.random.default_rng(1)
    for k in range(90):
        dl, dr = rng.uniform(-0.04, 0.04, 2).tolist()
        pose = [float(rng.uniform(0, 1.8)), float(rng.uniform(0, 1.8)), float(rng.uniform(-math.pi, math.pi))]
        n = a.draws()
        assert n == (5 if (k + 1) % 3 == 0 else 3)
        z = a.rng.standard_normal(n + 3).tolist()
        a.predict(dl, dr, z)
        a.correct(*pose, z)
        out = b.step(dl, dr, np.array(pose))
        ir = b.rng.normal(0.0, 0.004, 3)
        assert a.ekf.x.tobytes() == b.ekf.x.tobytes() and a.ekf.P.tobytes() == b.ekf.P.tobytes()
        assert out.tobytes() == a.ekf.x[:, 0].tobytes()
        assert np.array([0.0 + 0.004 * v for v in z[n:]]).tobytes() == ir.tobytes()
        assert (a.last_fix is None) == (b.last_fix is None) and a.last_odometry == b.last_odometry
    assert a.rng.random() == b.rng.random()


def test_observation_clip_on_floats_equals_numpys_float32_clip():
    with EvoBotEnv("evobot_open", physics="fast") as env:
        env.reset(seed=0)
        lo, hi = env.observation_space.low, env.observation_space.high
        edges = [0.0, -0.0, -1e-300, 1e-300, -1e-40, 1.8, float(hi[0]), float(np.nextafter(hi[0], 9)),
                 1.8 + 1e-9, math.pi, -math.pi, float(lo[2]), float(np.nextafter(lo[2], -9)), -4.0, 4.0,
                 math.nan, math.inf, -math.inf]
        rng = np.random.default_rng(3)
        cases = [[float(rng.choice(edges)) if rng.random() < 0.6 else float(rng.uniform(-0.5, 4)) for _ in range(3)]
                 for _ in range(3000)]
        for xs in cases:
            ref = np.minimum(np.maximum(np.array(xs, dtype=np.float32), lo), hi)
            got = env._obs(xs)
            assert got.dtype == np.float32 and got.tobytes() == ref.tobytes(), xs


class _PlainEKF(ExtendedKalmanFilter):
    """The unicycle EKF in plain filterpy: every matrix built afresh, filterpy's bookkeeping untouched."""

    def __init__(self, b, n, x0):
        super().__init__(dim_x=3, dim_z=1, dim_u=2)
        self.b, self.n = b, n
        self.x = np.array(x0, float).reshape(3, 1)
        self.x[2, 0] = wrap_angle(self.x[2, 0])
        self.P = np.diag([n.init_sigma_xy_m ** 2, n.init_sigma_xy_m ** 2, n.init_sigma_theta_rad ** 2])

    def predict_x(self, u=0):
        v, w = float(u[0, 0]), float(u[1, 0])
        dt, th = self.dt, float(self.x[2, 0])
        c, s = math.cos(th + w * dt / 2.0), math.sin(th + w * dt / 2.0)
        self.F = np.array([[1.0, 0.0, -v * dt * s], [0.0, 1.0, v * dt * c], [0.0, 0.0, 1.0]])
        V = np.array([[dt * c, -v * dt * dt / 2.0 * s], [dt * s, v * dt * dt / 2.0 * c], [0.0, dt]])
        self.Q = V @ self.M @ V.T
        self.x = self.x + np.array([[v * dt * c], [v * dt * s], [w * dt]])
        self.x[2, 0] = wrap_angle(self.x[2, 0])

    def step(self, dl, dr, dt, yaw, fix):
        n, b = self.n, self.b
        var_l = (n.odom_frac * dl) ** 2 + n.odom_floor_m ** 2
        var_r = (n.odom_frac * dr) ** 2 + n.odom_floor_m ** 2
        c = (var_r - var_l) / (2.0 * b)
        self.M = np.array([[(var_l + var_r) / 4.0, c], [c, (var_l + var_r) / (b * b)]]) / (dt * dt)
        self.dt = dt
        self.predict(u=np.array([[(dl + dr) / (2.0 * dt)], [(dr - dl) / (b * dt)]]))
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
        self.x_post = self.x.copy()  # filterpy copied x before the wrap: the wrapped posterior


@pytest.mark.parametrize("noise", [LocalizationNoise(), LocalizationNoise.fitted()], ids=["hand", "fitted"])
def test_ekf_bookkeeping_equals_plain_filterpy_over_900_seeded_steps(noise):
    rng = np.random.default_rng(19)
    travel = rng.uniform(-0.05, 0.05, (900, 2))
    poses = np.c_[rng.uniform(0.0, 1.8, (900, 2)), rng.uniform(-math.pi, math.pi, 900)]
    x0 = (0.3, 0.4, math.pi - 0.01)
    est = PoseEstimator(0.098, 1 / 3, np.random.default_rng(4), noise, x0, ekf=PoseEKF)  # filterpy's form
    ref = _PlainEKF(0.098, noise, x0)
    ekf = est.ekf
    for (dl, dr), true in zip(travel, poses):
        out = est.step(dl, dr, true)
        z = ekf.z.ravel().tolist()  # filterpy's own copy of the measurement
        ref.step(*est.last_odometry, 1 / 3, z[0], None if len(z) == 1 else z[1:])
        for name in ("x", "P", "x_prior", "P_prior", "x_post", "P_post", "z", "K", "S", "y"):
            assert getattr(ekf, name).tobytes() == getattr(ref, name).tobytes(), name
        assert out.tobytes() == ref.x.ravel().tobytes()
    assert not np.shares_memory(ekf.x_post, ekf.x) and not np.shares_memory(ekf.x_prior, ekf.x)


def test_bench_env_prints_the_overhead_and_its_stages(capsys):
    rc = main(["bench", "env", "--steps", "4", "--repeat", "2", "--frames", "0", "--physics", "fast",
               "--arena", "evobot_open", "--json"])
    assert rc == 0
    phys = json.loads(capsys.readouterr().out)["physics"][0]
    st = phys["stages_us_per_step"]
    assert list(st) == list(stages.STAGES) and all(v >= 0 for v in st.values())
    own = sum(v for k, v in st.items() if k not in stages.SHARED_STAGES)
    assert phys["env_stages_us_per_step"] == pytest.approx(own)
    assert phys["call_overhead_us_per_step"] == pytest.approx(phys["env_overhead_us_per_step"] - own)
    assert st["physics"] > st["EKF predict"] > 0
    main(["bench", "env", "--steps", "3", "--repeat", "1", "--frames", "0", "--physics", "fast",
          "--arena", "evobot_open"])
    text = capsys.readouterr().out
    assert "overhead by stage" in text and "EKF update" in text and "Python call overhead" in text


def test_mp4_writer_encodes_the_frames_of_the_plain_channel_swap(tmp_path):
    # Mp4Writer swaps RGB -> BGR with cv2.cvtColor (the video ratio): the file must be
    # the one the plain strided copy rgb[:, :, ::-1] gave, byte for byte
    import cv2

    from evobot_sim.render import Mp4Writer

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(6)]
    frames[2] = np.asfortranarray(frames[2])  # a non-C-contiguous frame goes through too
    with Mp4Writer(tmp_path / "a.mp4", 3, (64, 48)) as w:
        for f in frames:
            w.write(f)
    ref = cv2.VideoWriter(str(tmp_path / "ref.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 3.0, (64, 48))
    for f in frames:
        ref.write(np.ascontiguousarray(f[:, :, ::-1]))
    ref.release()
    assert (tmp_path / "a.mp4").read_bytes() == (tmp_path / "ref.mp4").read_bytes()
    bad = Mp4Writer(tmp_path / "b.mp4", 3, (64, 48))
    with pytest.raises(ValueError, match="frame size"):
        bad.write(frames[0][:, :32])
    bad.abort()
