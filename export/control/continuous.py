"""The ideal continuous-time closed loop (a numba kernel), for the Lyapunov property.

The controller of :mod:`elltio.export.control.controller` is evaluated at every RK4 stage of the
plant (no sampling, no zero-order hold), theta_hat is integrated as part of the
state (no Euler step) and the torque is not clipped. Along such a motion eq. (33)
``dV/dt = -ed^T Kv ed - e^T Lam^T Kv Lam e <= 0`` holds exactly; the kernel
returns V and this analytic derivative so that a test can check both that V never
rises and that ``V(t) - V(0)`` equals the integral of dV/dt.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from elltio.export.control.controller import FASTMATH, _accel_trig, _coeffs, _fill_regressor, _lyapunov


@njit(cache=True, fastmath=FASTMATH)
def _cl_rhs(x, r, rd, rdd, kind, Kp, Kv, Lam, gamma, pp, Y, dx):
    """Continuous-time closed loop: dx for x = (q, qd, theta_hat); returns tau."""
    a, b, c, gk1, gk2 = _coeffs(pp)
    q1, q2, w1, w2 = x[0], x[1], x[2], x[3]
    P = Y.shape[1]
    e1, e2 = r[0] - q1, r[1] - q2
    ed1, ed2 = rd[0] - w1, rd[1] - w2
    v1 = rd[0] + Lam[0, 0] * e1 + Lam[0, 1] * e2
    v2 = rd[1] + Lam[1, 0] * e1 + Lam[1, 1] * e2
    u1 = rdd[0] + Lam[0, 0] * ed1 + Lam[0, 1] * ed2
    u2 = rdd[1] + Lam[1, 0] * ed1 + Lam[1, 1] * ed2
    s1 = ed1 + Lam[0, 0] * e1 + Lam[0, 1] * e2
    s2 = ed2 + Lam[1, 0] * e1 + Lam[1, 1] * e2
    sn1, cs1, sn2, cs2 = math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2)
    _fill_regressor(Y, kind, sn1, sn2, cs2, sn1 * cs2 + cs1 * sn2, w1, w2, u1, u2, v1, v2, pp[2], pp[7])
    t1 = Kp[0, 0] * e1 + Kp[0, 1] * e2 + Kv[0, 0] * ed1 + Kv[0, 1] * ed2
    t2 = Kp[1, 0] * e1 + Kp[1, 1] * e2 + Kv[1, 0] * ed1 + Kv[1, 1] * ed2
    for i in range(P):
        t1 += Y[0, i] * x[4 + i]
        t2 += Y[1, i] * x[4 + i]
        dx[4 + i] = gamma[i] * (Y[0, i] * s1 + Y[1, i] * s2)
    acc1, acc2 = _accel_trig(sn1, cs1, sn2, cs2, w1, w2, t1, t2, a, b, c, gk1, gk2)
    dx[0], dx[1], dx[2], dx[3] = w1, w2, acc1, acc2


@njit(cache=True, fastmath=FASTMATH)
def run_continuous(r, rd, rdd, dt, kind, Kp, Kv, Lam, gamma, pp, theta_true, theta0, x0):
    """Ideal continuous-time closed loop by RK4 with the controller inside every stage.

    ``r, rd, rdd`` (2n+1, 2): the reference at ``t0 + j dt / 2``. Returns
    ``V`` (n+1,) of eq. (25) and ``Vdot`` (n+1,), the analytic derivative
    ``-ed^T Kv ed - e^T Lam^T Kv Lam e`` at each step, and the states (n+1, 4+P).
    """
    n = (r.shape[0] - 1) // 2
    P = theta0.shape[0]
    dim = 4 + P
    X = np.zeros((n + 1, dim))
    x = np.zeros(dim)
    x[:4] = x0
    x[4:] = theta0
    Y = np.zeros((2, P))
    k1 = np.zeros(dim)
    k2 = np.zeros(dim)
    k3 = np.zeros(dim)
    k4 = np.zeros(dim)
    tmp = np.zeros(dim)
    for k in range(n + 1):
        X[k, :] = x
        if k == n:
            break
        j = 2 * k
        _cl_rhs(x, r[j], rd[j], rdd[j], kind, Kp, Kv, Lam, gamma, pp, Y, k1)
        for i in range(dim):
            tmp[i] = x[i] + 0.5 * dt * k1[i]
        _cl_rhs(tmp, r[j + 1], rd[j + 1], rdd[j + 1], kind, Kp, Kv, Lam, gamma, pp, Y, k2)
        for i in range(dim):
            tmp[i] = x[i] + 0.5 * dt * k2[i]
        _cl_rhs(tmp, r[j + 1], rd[j + 1], rdd[j + 1], kind, Kp, Kv, Lam, gamma, pp, Y, k3)
        for i in range(dim):
            tmp[i] = x[i] + dt * k3[i]
        _cl_rhs(tmp, r[j + 2], rd[j + 2], rdd[j + 2], kind, Kp, Kv, Lam, gamma, pp, Y, k4)
        for i in range(dim):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    V = np.zeros(n + 1)
    Vdot = np.zeros(n + 1)
    a, b, c, gk1, gk2 = _coeffs(pp)
    ginv = 1.0 / gamma
    for k in range(n + 1):
        e1, e2 = r[2 * k, 0] - X[k, 0], r[2 * k, 1] - X[k, 1]
        ed1, ed2 = rd[2 * k, 0] - X[k, 2], rd[2 * k, 1] - X[k, 3]
        l1e = Lam[0, 0] * e1 + Lam[0, 1] * e2
        l2e = Lam[1, 0] * e1 + Lam[1, 1] * e2
        V[k] = _lyapunov(e1, e2, ed1 + l1e, ed2 + l2e, math.cos(X[k, 1]), a, b, c, Kp, X[k, 4:], theta_true, ginv)
        # Vdot = -ed^T Kv ed - (Lam e)^T Kv (Lam e)
        Vdot[k] = -(ed1 * (Kv[0, 0] * ed1 + Kv[0, 1] * ed2) + ed2 * (Kv[1, 0] * ed1 + Kv[1, 1] * ed2))
        Vdot[k] -= l1e * (Kv[0, 0] * l1e + Kv[0, 1] * l2e) + l2e * (Kv[1, 0] * l1e + Kv[1, 1] * l2e)
    return V, Vdot, X
