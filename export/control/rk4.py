"""The plant between control samples (numba): forward dynamics, sin/cos tracking, one RK4 step.

The 2-DOF knee/ankle model ``M qdd + C qd + g = tau`` (C12 = -h (qd1 + qd2), see
:mod:`elltio.export.plant.dynamics`) with the torque held over the step. The state
and the running sin/cos of the joint angles are named tuples, so that the loop of
:mod:`elltio.export.control.controller` reads ``x.q1``, ``tr.c2``... and still keeps
them in registers (the helpers are inlined).

Parameter layout of a plant row: ``[m1, m2, l1, lc1, lc2, I1, I2, g]``.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

#: LLVM fast-math flags: contraction, reciprocals, reassociation, no signed zeros.
#: Not "nnan"/"ninf": the kernel checks that the state stays finite.
FASTMATH = {"contract", "arcp", "reassoc", "nsz"}
#: The sample-to-sample sin/cos updates are re-synchronised with libm this often
#: (the rounding drift of 64 updates stays near 1e-14).
RESYNC = 64

#: Coefficients of M, C and g of one plant row: ``M11 = a + 2 b cos q2``, ``M12 = c + b cos q2``,
#: ``M22 = c``, ``g1 = gk1 sin q1 + gk2 sin(q1 + q2)``, ``g2 = gk2 sin(q1 + q2)``.
Coeffs = namedtuple("Coeffs", ["a", "b", "c", "gk1", "gk2"])
#: The joint state: angles (rad) and velocities (rad/s), knee 1, ankle 2.
State = namedtuple("State", ["q1", "q2", "w1", "w2"])
#: sin/cos of the current angles, the angles they were last moved from (qa) and the
#: number of moves since the start (libm every RESYNC moves).
Trig = namedtuple("Trig", ["s1", "c1", "s2", "c2", "qa1", "qa2", "n"])


@njit(cache=True, fastmath=FASTMATH)
def _coeffs(pp):
    m1, m2, l1, lc1, lc2, i1, i2, g = pp[0], pp[1], pp[2], pp[3], pp[4], pp[5], pp[6], pp[7]
    c = i2 + m2 * lc2 * lc2
    a = i1 + m1 * lc1 * lc1 + m2 * l1 * l1 + c
    b = m2 * l1 * lc2
    return Coeffs(a, b, c, (m1 * lc1 + m2 * l1) * g, m2 * lc2 * g)


@njit(cache=True, fastmath=FASTMATH)
def _accel_trig(s1, c1, s2, c2, w1, w2, t1, t2, a, b, c, gk1, gk2):
    """``M^-1 (tau - C qd - g)`` from sin/cos of q1, q2 (C12 = -h (qd1 + qd2), see dynamics)."""
    s12 = s1 * c2 + c1 * s2
    m11 = a + 2.0 * b * c2
    m12 = c + b * c2
    h = b * s2
    r1 = t1 + h * (2.0 * w1 * w2 + w2 * w2) - gk1 * s1 - gk2 * s12
    r2 = t2 - h * w1 * w1 - gk2 * s12
    idet = 1.0 / (m11 * c - m12 * m12)
    return (c * r1 - m12 * r2) * idet, (m11 * r2 - m12 * r1) * idet


@njit(cache=True, fastmath=FASTMATH)
def plant_accel(q, qd, tau, pp):
    """Forward dynamics of one state (for tests against :mod:`elltio.export.plant.dynamics`)."""
    a, b, c, gk1, gk2 = _coeffs(pp)
    a1, a2 = _accel_trig(math.sin(q[0]), math.cos(q[0]), math.sin(q[1]), math.cos(q[1]),
                         qd[0], qd[1], tau[0], tau[1], a, b, c, gk1, gk2)
    return np.array([a1, a2])


@njit(cache=True, fastmath=FASTMATH)
def _shift(x, s, c, d):
    """sin and cos of ``x + d`` from ``s = sin x, c = cos x``.

    Within an RK4 step the angle moves by ``|d|`` of about 1e-3 rad: the Taylor
    series sin d = d - d^3/6 + d^5/120 and cos d = 1 - d^2/2 + d^4/24 - d^6/720 are
    then exact to rounding (the first dropped terms, d^7/5040 and d^8/40320, are
    below 2e-16 relative for ``|d| <= 0.01``); larger moves call libm.
    """
    if abs(d) > 0.01:
        return math.sin(x + d), math.cos(x + d)
    d2 = d * d
    sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0)))
    cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0)))
    return s * cd + c * sd, c * cd - s * sd


@njit(inline="always", fastmath=FASTMATH)
def trig_start(x):
    """sin/cos of the angles of ``x`` from libm."""
    return Trig(math.sin(x.q1), math.cos(x.q1), math.sin(x.q2), math.cos(x.q2), x.q1, x.q2, 0)


@njit(inline="always", fastmath=FASTMATH)
def trig_follow(tr, x):
    """sin/cos of the angles of ``x`` after a move: shifted from ``tr``, or libm every RESYNC moves."""
    n = tr.n + 1
    if n % RESYNC == 0:
        return Trig(math.sin(x.q1), math.cos(x.q1), math.sin(x.q2), math.cos(x.q2), x.q1, x.q2, n)
    s1, c1 = _shift(tr.qa1, tr.s1, tr.c1, x.q1 - tr.qa1)
    s2, c2 = _shift(tr.qa2, tr.s2, tr.c2, x.q2 - tr.qa2)
    return Trig(s1, c1, s2, c2, x.q1, x.q2, n)


@njit(inline="always", fastmath=FASTMATH)
def _accel_at(s1, c1, s2, c2, w1, w2, t1, t2, co):
    return _accel_trig(s1, c1, s2, c2, w1, w2, t1, t2, co.a, co.b, co.c, co.gk1, co.gk2)


@njit(inline="always", fastmath=FASTMATH)
def rk4_step(x, tr, t1, t2, co, h):
    """One classical RK4 step of length ``h`` with the torque held: ``(new state, qdd at x)``.

    The stage angles' sin/cos come from ``tr`` by the addition formula (:func:`_shift`).
    """
    q1, q2, w1, w2 = x.q1, x.q2, x.w1, x.w2
    k1a, k1b = _accel_at(tr.s1, tr.c1, tr.s2, tr.c2, w1, w2, t1, t2, co)
    hh = 0.5 * h
    x1, y1 = _shift(q1, tr.s1, tr.c1, hh * w1)
    x2, y2 = _shift(q2, tr.s2, tr.c2, hh * w2)
    k2a, k2b = _accel_at(x1, y1, x2, y2, w1 + hh * k1a, w2 + hh * k1b, t1, t2, co)
    x1, y1 = _shift(q1, tr.s1, tr.c1, hh * (w1 + hh * k1a))
    x2, y2 = _shift(q2, tr.s2, tr.c2, hh * (w2 + hh * k1b))
    k3a, k3b = _accel_at(x1, y1, x2, y2, w1 + hh * k2a, w2 + hh * k2b, t1, t2, co)
    x1, y1 = _shift(q1, tr.s1, tr.c1, h * (w1 + hh * k2a))
    x2, y2 = _shift(q2, tr.s2, tr.c2, h * (w2 + hh * k2b))
    k4a, k4b = _accel_at(x1, y1, x2, y2, w1 + h * k3a, w2 + h * k3b, t1, t2, co)
    # q increments: h (w + h/6 (k1 + k2 + k3)), the velocity stages being w + c_i h k_i
    new = State(
        q1 + h * (w1 + h / 6.0 * (k1a + k2a + k3a)),
        q2 + h * (w2 + h / 6.0 * (k1b + k2b + k3b)),
        w1 + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a),
        w2 + h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b),
    )
    return new, k1a, k1b


@njit(inline="always", fastmath=FASTMATH)
def is_finite(x):
    """The state holds no NaN or infinity."""
    return math.isfinite(x.q1) and math.isfinite(x.q2) and math.isfinite(x.w1) and math.isfinite(x.w2)
