"""The pose EKF's predict and updates on scalars: the same filter, rounding in a fixed order.

The paper's robot keeps its pose estimate with an extended Kalman filter (Karimpanal &
Bouffanais, Sec. 4.2).  :class:`ScalarPoseMixin` gives
:class:`evobot_sim.robot.localization.PoseEKF` (as ``localization.ScalarPoseEKF``) the matrix
products written out for the 3-state unicycle:

* predict: ``P = F P F^T + V M V^T`` with ``F`` the identity but for its last column
  ``(-v dt s, v dt c, 1)``;
* the heading update (``H = [0, 0, 1]``): ``S = p_22 + r``, ``K = P e_2 / S``,
  ``x += K wrap(z - theta)``, ``P -= P e_2 e_2^T P / S``.  This is filterpy's Joseph form
  ``(I - K H) P (I - K H)^T + K R K^T`` simplified for the optimal gain;
* the heading-and-fix update as three such scalar updates in turn (heading, x, y).  With
  independent noises (a diagonal ``R``) this is the joint update of filterpy.

The numbers agree with filterpy's to rounding: ``tests/test_ekf_scalar.py`` runs both on
seeded 900-step runs and requires states and covariances within 1e-12.  They are not
filterpy's bit for bit (its products are BLAS calls, whose rounding depends on the BLAS
kernel; these sums are written out in one fixed order, so they do not).  This is the filter
the estimator runs by default (``localization.ScalarPoseEKF``); ``compiled = True`` runs the
same operations from :mod:`evobot_sim.robot.ekf_kernels`, bit for bit the Python floats here
(``tests/test_ekf_kernels.py``).  filterpy's bookkeeping of ``K``, ``S``, ``y``, ``z``, ``F``
and ``Q`` is not kept. ``x``, ``P`` and the prior and posterior copies are kept.
"""

from __future__ import annotations

import math

import numpy as np

from evobot_sim.robot.ekf_kernels import pose_predict, pose_updates

__all__ = ["ScalarPoseMixin"]

_TWO_PI = 2.0 * math.pi


def _scalar_update(x: list, P: list, k: int, z: float, r: float, wrap: bool) -> None:
    """One scalar measurement ``z = x[k] + noise(r)``, in place on the lists ``x`` and ``P``."""
    Pk = P[k]
    S = Pk[k] + r
    y = z - x[k]
    if wrap:
        y = math.remainder(y, _TWO_PI)
    for i in range(3):
        x[i] += Pk[i] / S * y
    g = [v / S for v in Pk]
    P[:] = [[P[i][j] - g[i] * Pk[j] for j in range(3)] for i in range(3)]


class ScalarPoseMixin:
    """``PoseEKF``'s predict and updates on scalars (module docstring); the same interface.

    Mixed in before ``PoseEKF``, whose attributes (``x``, ``P``, ``noise``, ``R``, ...) it uses.
    ``compiled = True`` (the default) runs :mod:`evobot_sim.robot.ekf_kernels`, the same
    operations in the same order, compiled; ``False`` runs the Python floats below (the
    readable reference; ``tests/test_ekf_kernels.py`` checks both agree bit for bit).
    """

    #: run the compiled kernels (False: the Python-float reference below, the same numbers)
    compiled = True

    def predict_odometry(self, d_left: float, d_right: float, dt: float) -> None:
        frac, b, dt = self.noise.odom_frac, self.track_width, float(dt)
        dl, dr = float(d_left), float(d_right)
        if self.compiled:
            self.x, self.P, v, w = pose_predict(self.x, self.P, dl, dr, dt, frac, self._floor_var, b)
            self.dt, self._vw = dt, (v, w)
            self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
            return
        ql, qr = frac * dl, frac * dr
        var_l = ql * ql + self._floor_var
        var_r = qr * qr + self._floor_var
        dt2 = dt * dt
        m00 = (var_l + var_r) / 4.0 / dt2
        m01 = (var_r - var_l) / (2.0 * b) / dt2
        m11 = (var_l + var_r) / (b * b) / dt2
        v, w = (dl + dr) / (2.0 * dt), (dr - dl) / (b * dt)
        (x0,), (x1,), (th,) = self.x.tolist()
        phi = th + w * dt / 2.0
        c, s = math.cos(phi), math.sin(phi)
        vdt = v * dt
        a, e = -vdt * s, vdt * c  # F's last column
        h = vdt * dt / 2.0
        V = ((dt * c, -h * s), (dt * s, h * c), (0.0, dt))
        MV = [(m00 * r0 + m01 * r1, m01 * r0 + m11 * r1) for r0, r1 in V]  # M V_i^T
        P = self.P.tolist()
        # F P F^T: row i of F P is P_i + f_i P_2 (f = a, e, 0), then the same on the columns
        f = (a, e, 0.0)
        FP = [[P[i][j] + f[i] * P[2][j] for j in range(3)] for i in range(3)]
        Pn = [[FP[i][j] + FP[i][2] * f[j] + V[i][0] * MV[j][0] + V[i][1] * MV[j][1] for j in range(3)]
              for i in range(3)]
        self.dt, self._vw = dt, (v, w)
        self.x = np.array([[x0 + vdt * c], [x1 + vdt * s], [math.remainder(th + w * dt, _TWO_PI)]])
        self.P = np.array(Pn)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()

    def _scalar_updates(self, heading: bool, yaw: float, r_yaw: float, fix: bool, xy, r_x: float,
                        r_y: float) -> None:
        """The heading (if ``heading``), then the fix's x and y (if ``fix``), then the wrap."""
        fx, fy = (float(xy[0]), float(xy[1])) if fix else (0.0, 0.0)
        if self.compiled:
            self.x, self.P = pose_updates(self.x, self.P, heading, float(yaw), r_yaw, fix, fx, fy, r_x, r_y)
        else:
            x = [v for (v,) in self.x.tolist()]
            P = self.P.tolist()
            if heading:
                _scalar_update(x, P, 2, float(yaw), r_yaw, True)
            if fix:
                _scalar_update(x, P, 0, fx, r_x, False)
                _scalar_update(x, P, 1, fy, r_y, False)
            x[2] = math.remainder(x[2], _TWO_PI)
            self.x = np.array([[x[0]], [x[1]], [x[2]]])
            self.P = np.array(P)
        self.x_post, self.P_post = self.x.copy(), self.P.copy()

    def update_heading(self, yaw: float) -> None:
        self._scalar_updates(True, yaw, float(self.R[0, 0]), False, None, 0.0, 0.0)

    def update_position(self, xy) -> None:
        R = self._R_xy
        self._scalar_updates(False, 0.0, 0.0, True, xy, float(R[0, 0]), float(R[1, 1]))

    def update_heading_position(self, yaw: float, xy) -> None:
        R = self._R_fix
        self._scalar_updates(True, yaw, float(R[0, 0]), True, xy, float(R[1, 1]), float(R[2, 2]))
