"""The pose EKF's predict and scalar updates as compiled kernels (numba), in a fixed order.

The paper's robot keeps its pose estimate with an extended Kalman filter (Karimpanal &
Bouffanais, Sec. 4.2).  These are the equations of :mod:`evobot_sim.robot.ekf_scalar`, written
once more on the same scalars in the same order of operations, so the two give the same
numbers bit for bit (``tests/test_ekf_kernels.py``):

* :func:`pose_predict`: ``M = cov(v, omega)`` from the wheels' variances, ``x = f(x, u)``
  (the midpoint unicycle), ``P = F P F^T + V M V^T``;
* :func:`pose_updates`: the heading (``H = e_2``), then a position fix's ``x`` and ``y``
  (``H = e_0``, ``e_1``), each ``S = p_kk + r``, ``x += (P e_k / S) y``,
  ``P -= (P e_k / S) e_k^T P``, the heading wrapped at the end.

Every sum is written out left to right on float64 scalars: no BLAS call, so the numbers do
not depend on the machine's BLAS kernel (a ``numpy.dot`` of 3 x 3 matrices rounds
differently under OpenBLAS's Haswell and Sandybridge kernels: FMA or not).  numba emits
no fused multiply-adds unless asked (``fastmath`` off).  The heading is wrapped with
:func:`wrap_remainder`, CPython's ``math.remainder`` (``Modules/mathmodule.c``,
``m_remainder``) in numba, on ``np.fmod`` (C's ``fmod``): each of its steps is exact, so it
returns ``math.remainder``'s number (numba has neither ``math.remainder`` nor ``math.fmod``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["pose_predict", "pose_updates", "wrap_remainder"]

_TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def wrap_remainder(x: float) -> float:
    """``math.remainder(x, 2 pi)`` (CPython's algorithm: ``fmod`` and one exact subtraction)."""
    if not math.isfinite(x):
        return math.nan
    absx = abs(x)
    m = np.fmod(absx, _TWO_PI)
    c = _TWO_PI - m
    if m < c:
        r = m
    elif m > c:
        r = -c
    else:  # half-way: the even multiple
        r = m - 2.0 * np.fmod(0.5 * (absx - m), _TWO_PI)
    return math.copysign(1.0, x) * r


@njit(cache=True)
def pose_predict(x, P, dl: float, dr: float, dt: float, frac: float, floor_var: float, b: float):
    """One odometry predict (the order of ``ScalarPoseMixin.predict_odometry``).

    ``x`` (3, 1) and ``P`` (3, 3) are read, not written; returns the new ``x`` and ``P``
    and the unicycle's ``v``, ``omega``.
    """
    ql, qr = frac * dl, frac * dr
    var_l = ql * ql + floor_var
    var_r = qr * qr + floor_var
    dt2 = dt * dt
    m00 = (var_l + var_r) / 4.0 / dt2
    m01 = (var_r - var_l) / (2.0 * b) / dt2
    m11 = (var_l + var_r) / (b * b) / dt2
    v, w = (dl + dr) / (2.0 * dt), (dr - dl) / (b * dt)
    x0, x1, th = x[0, 0], x[1, 0], x[2, 0]
    phi = th + w * dt / 2.0
    c, s = math.cos(phi), math.sin(phi)
    vdt = v * dt
    h = vdt * dt / 2.0
    V = np.empty((3, 2))  # V = df/du
    V[0, 0], V[0, 1] = dt * c, -h * s
    V[1, 0], V[1, 1] = dt * s, h * c
    V[2, 0], V[2, 1] = 0.0, dt
    MV = np.empty((3, 2))  # row i: M V_i^T
    for i in range(3):
        MV[i, 0] = m00 * V[i, 0] + m01 * V[i, 1]
        MV[i, 1] = m01 * V[i, 0] + m11 * V[i, 1]
    f0, f1 = -vdt * s, vdt * c  # F's last column (f2 = 0)
    FP = np.empty((3, 3))  # row i of F P: P_i + f_i P_2
    for j in range(3):
        FP[0, j] = P[0, j] + f0 * P[2, j]
        FP[1, j] = P[1, j] + f1 * P[2, j]
        FP[2, j] = P[2, j] + 0.0 * P[2, j]
    Pn = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            fj = f0 if j == 0 else (f1 if j == 1 else 0.0)
            Pn[i, j] = FP[i, j] + FP[i, 2] * fj + V[i, 0] * MV[j, 0] + V[i, 1] * MV[j, 1]
    xn = np.empty((3, 1))
    xn[0, 0] = x0 + vdt * c
    xn[1, 0] = x1 + vdt * s
    xn[2, 0] = wrap_remainder(th + w * dt)
    return xn, Pn, v, w


@njit(cache=True, inline="always")
def _scalar_update(x, P, k: int, z: float, r: float, wrap: bool) -> None:
    """``z = x[k] + noise(r)`` in place on ``x`` (3,) and ``P`` (3, 3) (``ekf_scalar._scalar_update``)."""
    p0, p1, p2 = P[k, 0], P[k, 1], P[k, 2]
    S = P[k, k] + r
    y = z - x[k]
    if wrap:
        y = wrap_remainder(y)
    x[0] += p0 / S * y
    x[1] += p1 / S * y
    x[2] += p2 / S * y
    g0, g1, g2 = p0 / S, p1 / S, p2 / S
    for j in range(3):
        pj = p0 if j == 0 else (p1 if j == 1 else p2)
        P[0, j] = P[0, j] - g0 * pj
        P[1, j] = P[1, j] - g1 * pj
        P[2, j] = P[2, j] - g2 * pj


@njit(cache=True)
def pose_updates(x, P, heading: bool, yaw: float, r_yaw: float, fix: bool, fx: float, fy: float,
                 r_x: float, r_y: float):
    """The heading update (if ``heading``), then the fix's ``x`` and ``y`` updates (if ``fix``),
    then the heading wrapped.  ``x``, ``P`` are read, not written; returns the new ones."""
    xs = np.empty(3)
    xs[0], xs[1], xs[2] = x[0, 0], x[1, 0], x[2, 0]
    Pn = P.copy()
    if heading:
        _scalar_update(xs, Pn, 2, yaw, r_yaw, True)
    if fix:
        _scalar_update(xs, Pn, 0, fx, r_x, False)
        _scalar_update(xs, Pn, 1, fy, r_y, False)
    xn = np.empty((3, 1))
    xn[0, 0], xn[1, 0], xn[2, 0] = xs[0], xs[1], wrap_remainder(xs[2])
    return xn, Pn
