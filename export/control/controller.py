"""Numba kernels of the closed loop: the paper's adaptive PD controller on the 2-DOF leg.

Controller (eq. 17, 18/22), with ``e = q_d - q`` (the paper's q tilde). Eq. (17) is
printed ``tau = Kv e + Kv ed + Phi theta_hat``; the first gain is Kp (eqs. 20, 21 and
the proof use ``Kp e``, and without it ``Kp e + Kv ed = Kv s`` fails):

    v = qd_d + Lam e,  u = qdd_d + Lam ed,  s = ed + Lam e,  Lam = Kv^-1 Kp,
    tau = Kp e + Kv ed + Y(q, qd, u, v) theta_hat,
    theta_hat_dot = Gamma Y^T s.

With the plant ``M qdd + C qd + g = tau`` this gives ``M sdot + C s = -Kv s - Y
theta_tilde`` (``theta_tilde = theta_hat - theta``, and ``Kp e + Kv ed = Kv s``
because ``Kv Lam = Kp`` by construction), so ``V = s^T M s / 2 + e^T Kp e +
theta_tilde^T Gamma^-1 theta_tilde / 2`` (eq. 25) has, using the skew-symmetry
of ``Mdot - 2C`` and ``Lam^T Kv = Kp^T = Kp`` (Kp symmetric),

    Vdot = -ed^T Kv ed - e^T Lam^T Kv Lam e <= 0     (eq. 33).

:func:`run_batch` is the sampled-data loop: the controller runs once per control
period ``dt`` (zero-order hold, torque clipped to the actuator limits, theta_hat
updated by explicit Euler, as a microcontroller does) and the plant is integrated
between samples by classical RK4 (``nsub`` steps per period). :func:`elltio.export.control.continuous.run_continuous`
integrates the ideal continuous-time closed loop: the setting in which the
Lyapunov property holds exactly.

Parameter layout of a plant row: ``[m1, m2, l1, lc1, lc2, I1, I2, g]``.
Regressor kinds: 0 = base (4 parameters), 1 = the paper's seven (corrected).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

#: LLVM fast-math flags: contraction, reciprocals, reassociation, no signed zeros.
#: Not "nnan"/"ninf": the kernel checks that the state stays finite.
FASTMATH = {"contract", "arcp", "reassoc", "nsz"}
#: The sample-to-sample sin/cos updates are re-synchronised with libm this often
#: (the rounding drift of 64 updates stays near 1e-14).
RESYNC = 64

# Columns of the per-simulation statistics row (``stats[s, :]``).
ST_SSE = 0  # 2 columns: sum of squared errors after the transient (rad^2)
ST_NAFTER = 2  # samples after the transient
ST_MAXERR = 3  # 2: max |e| over the whole run (rad)
ST_MAXERR_AFTER = 5  # 2: max |e| after the transient (rad)
ST_PEAK_TAU = 7  # 2: peak |tau| commanded after clipping (N m)
ST_PEAK_TAU_RAW = 9  # 2: peak |tau| the controller asked for (N m)
ST_NSAT = 11  # 2: samples at the torque limit
ST_NVIOL = 13  # 2: samples more than limit_tol outside the comfort range
ST_MAXVIOL = 15  # 2: largest excursion outside the comfort range (rad, 0 if none)
ST_PEAK_QD = 17  # 2: peak |qd| of the simulated joint (rad/s)
ST_PEAK_QDD = 19  # 2: peak |qdd| of the simulated joint (rad/s^2)
ST_V_WORST_INC = 21  # largest one-sample increase of V (J), switch samples excluded
ST_V_NINC = 22  # number of samples where V increased
ST_V0 = 23
ST_VEND = 24
ST_V_MAX = 25
ST_FINITE = 26  # 1.0 when the state stayed finite
N_STATS = 27
# Columns of the per-segment statistics (``seg_stats[s, i, :]``); segment i starts at switch i.
SG_LAST_EXCEED = 0  # last sample index where max |e| > tol_err (-1 if never)
SG_MAXERR = 1  # max |e| over both joints within the segment (rad)
SG_THETA_LAST_OFF = 2  # 4: last sample index (checked every 8) where a base parameter is off by > tol_theta
N_SEG_STATS = 6


@njit(cache=True, fastmath=FASTMATH)
def _coeffs(pp):
    m1, m2, l1, lc1, lc2, i1, i2, g = pp[0], pp[1], pp[2], pp[3], pp[4], pp[5], pp[6], pp[7]
    c = i2 + m2 * lc2 * lc2
    a = i1 + m1 * lc1 * lc1 + m2 * l1 * l1 + c
    b = m2 * l1 * lc2
    return a, b, c, (m1 * lc1 + m2 * l1) * g, m2 * lc2 * g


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
def _accel(q1, q2, w1, w2, t1, t2, a, b, c, gk1, gk2):
    return _accel_trig(
        math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2), w1, w2, t1, t2, a, b, c, gk1, gk2
    )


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


@njit(cache=True, fastmath=FASTMATH)
def _trig_update(nupd, q1, q2, qa1, qa2, sn1, cs1, sn2, cs2):
    """sin/cos of the joint angles after a move from ``qa``: shifted, or from libm every RESYNC updates."""
    if nupd % RESYNC == 0:
        return math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2)
    sn1, cs1 = _shift(qa1, sn1, cs1, q1 - qa1)
    sn2, cs2 = _shift(qa2, sn2, cs2, q2 - qa2)
    return sn1, cs1, sn2, cs2


@njit(cache=True, fastmath=FASTMATH)
def plant_accel(q, qd, tau, pp):
    """Forward dynamics of one state (for tests against :mod:`elltio.export.plant.dynamics`)."""
    a, b, c, gk1, gk2 = _coeffs(pp)
    a1, a2 = _accel(q[0], q[1], qd[0], qd[1], tau[0], tau[1], a, b, c, gk1, gk2)
    return np.array([a1, a2])


@njit(cache=True, fastmath=FASTMATH)
def _fill_regressor(Y, kind, s1, s2, c2, s12, w1, w2, u1, u2, v1, v2, l1, g):
    uu = u1 + u2
    y13 = l1 * c2 * (2.0 * u1 + u2) - l1 * s2 * (w2 * v1 + (w1 + w2) * v2) + g * s12
    y23 = l1 * c2 * u1 + l1 * s2 * w1 * v1 + g * s12
    if kind == 0:
        Y[0, 0] = u1
        Y[0, 1] = uu
        Y[0, 2] = y13
        Y[0, 3] = g * s1
        Y[1, 0] = 0.0
        Y[1, 1] = uu
        Y[1, 2] = y23
        Y[1, 3] = 0.0
    else:
        Y[0, 0] = l1 * l1 * u1 + l1 * g * s1
        Y[0, 1] = g * s1
        Y[0, 2] = y13
        Y[0, 3] = u1
        Y[0, 4] = uu
        Y[0, 5] = u1
        Y[0, 6] = uu
        for j in (0, 1, 3, 5):
            Y[1, j] = 0.0
        Y[1, 2] = y23
        Y[1, 4] = uu
        Y[1, 6] = uu


@njit(cache=True, fastmath=FASTMATH)
def regressor_kernel(q, qd, u, v, l1, g, kind):
    """The kernel's regressor for one state (for tests against :mod:`elltio.export.plant.regressor`)."""
    Y = np.zeros((2, 4 if kind == 0 else 7))
    s1, s2, c2, s12 = math.sin(q[0]), math.sin(q[1]), math.cos(q[1]), math.sin(q[0] + q[1])
    _fill_regressor(Y, kind, s1, s2, c2, s12, qd[0], qd[1], u[0], u[1], v[0], v[1], l1, g)
    return Y


@njit(cache=True, fastmath=FASTMATH)
def _base_of(th, kind, l1, out):
    if kind == 0:
        for i in range(4):
            out[i] = th[i]
    else:
        out[0] = th[5] + th[3] + th[0] * l1 * l1
        out[1] = th[6] + th[4]
        out[2] = th[2]
        out[3] = th[1] + th[0] * l1


@njit(cache=True, fastmath=FASTMATH)
def _lyapunov(e1, e2, s1, s2, c2, a, b, c, Kp, th, th_true, ginv):
    m11 = a + 2.0 * b * c2
    m12 = c + b * c2
    V = 0.5 * (m11 * s1 * s1 + 2.0 * m12 * s1 * s2 + c * s2 * s2)
    V += e1 * (Kp[0, 0] * e1 + Kp[0, 1] * e2) + e2 * (Kp[1, 0] * e1 + Kp[1, 1] * e2)
    for i in range(th.shape[0]):
        d = th[i] - th_true[i]
        V += 0.5 * d * d * ginv[i]
    return V


@njit(cache=True, fastmath=FASTMATH)
def _simulate_one(
    qdes, qdes_d, qdes_dd, dt, nsub, kind, Kp, Kv, Lam, gamma, plant, switch, theta_true,
    theta0, tau_max, x0, limits, limit_tol, skip, tol_err, tol_theta, log_every,
    stats, seg_stats, log_q, log_e, log_tau, log_th, log_V,
):
    n = qdes.shape[0]
    P = theta0.shape[0]
    nseg = switch.shape[0]
    Y = np.zeros((2, P))
    th = theta0.copy()
    ginv = 1.0 / gamma
    base = np.zeros(4)
    base_true = np.zeros(4)
    q1, q2, w1, w2 = x0[0], x0[1], x0[2], x0[3]
    seg = 0
    a, b, c, gk1, gk2 = _coeffs(plant[0])
    l1, g = plant[0, 2], plant[0, 7]
    _base_of(theta_true[0], kind, l1, base_true)
    for i in range(nseg):
        seg_stats[i, SG_LAST_EXCEED] = -1.0
        seg_stats[i, SG_MAXERR] = 0.0
        for j in range(4):
            seg_stats[i, SG_THETA_LAST_OFF + j] = -1.0
    h = dt / nsub
    V_prev = 0.0
    finite = True
    # sin/cos of the current angles: exact (libm) every RESYNC updates, otherwise
    # shifted from the previous values by the angle increment (see _shift).
    sn1, cs1, sn2, cs2 = math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2)
    qa1, qa2 = q1, q2
    nupd = 0
    v0 = vmax = vworst = vninc = 0.0
    mx1 = mx2 = mxa1 = mxa2 = sse1 = sse2 = nafter = segmax = 0.0
    ptr1 = ptr2 = pt1 = pt2 = pqd1 = pqd2 = pqdd1 = pqdd2 = 0.0
    for k in range(n):
        switched = False
        if seg + 1 < nseg and k >= switch[seg + 1]:
            seg_stats[seg, SG_MAXERR] = segmax
            segmax = 0.0
            seg += 1
            a, b, c, gk1, gk2 = _coeffs(plant[seg])
            _base_of(theta_true[seg], kind, l1, base_true)
            switched = True
        e1 = qdes[k, 0] - q1
        e2 = qdes[k, 1] - q2
        ed1 = qdes_d[k, 0] - w1
        ed2 = qdes_d[k, 1] - w2
        v1 = qdes_d[k, 0] + Lam[0, 0] * e1 + Lam[0, 1] * e2
        v2 = qdes_d[k, 1] + Lam[1, 0] * e1 + Lam[1, 1] * e2
        u1 = qdes_dd[k, 0] + Lam[0, 0] * ed1 + Lam[0, 1] * ed2
        u2 = qdes_dd[k, 1] + Lam[1, 0] * ed1 + Lam[1, 1] * ed2
        sv1 = ed1 + Lam[0, 0] * e1 + Lam[0, 1] * e2
        sv2 = ed2 + Lam[1, 0] * e1 + Lam[1, 1] * e2
        if k > 0:
            nupd += 1
            sn1, cs1, sn2, cs2 = _trig_update(nupd, q1, q2, qa1, qa2, sn1, cs1, sn2, cs2)
            qa1, qa2 = q1, q2
        V = _lyapunov(e1, e2, sv1, sv2, cs2, a, b, c, Kp, th, theta_true[seg], ginv)
        _fill_regressor(Y, kind, sn1, sn2, cs2, sn1 * cs2 + cs1 * sn2, w1, w2, u1, u2, v1, v2, l1, g)
        t1 = Kp[0, 0] * e1 + Kp[0, 1] * e2 + Kv[0, 0] * ed1 + Kv[0, 1] * ed2
        t2 = Kp[1, 0] * e1 + Kp[1, 1] * e2 + Kv[1, 0] * ed1 + Kv[1, 1] * ed2
        for i in range(P):
            t1 += Y[0, i] * th[i]
            t2 += Y[1, i] * th[i]
        # statistics of this sample (hot ones in locals, flushed after the loop)
        if k == 0:
            v0 = V
            vmax = V
        else:
            dV = V - V_prev
            if dV > 0.0 and not switched:
                vninc += 1.0
                if dV > vworst:
                    vworst = dV
            if V > vmax:
                vmax = V
        V_prev = V
        ae1, ae2 = abs(e1), abs(e2)
        mx1 = max(mx1, ae1)
        mx2 = max(mx2, ae2)
        if k >= skip:
            sse1 += e1 * e1
            sse2 += e2 * e2
            nafter += 1.0
            mxa1 = max(mxa1, ae1)
            mxa2 = max(mxa2, ae2)
        aemax = max(ae1, ae2)
        segmax = max(segmax, aemax)
        if aemax > tol_err:
            seg_stats[seg, SG_LAST_EXCEED] = k
        if (k & 7) == 0:  # parameter convergence, checked every 8 samples
            _base_of(th, kind, l1, base)
            for j in range(4):
                if abs(base[j] - base_true[j]) > tol_theta * abs(base_true[j]):
                    seg_stats[seg, SG_THETA_LAST_OFF + j] = k
        ptr1 = max(ptr1, abs(t1))
        ptr2 = max(ptr2, abs(t2))
        if t1 > tau_max[0] or t1 < -tau_max[0]:
            t1 = min(max(t1, -tau_max[0]), tau_max[0])
            stats[ST_NSAT] += 1.0
        if t2 > tau_max[1] or t2 < -tau_max[1]:
            t2 = min(max(t2, -tau_max[1]), tau_max[1])
            stats[ST_NSAT + 1] += 1.0
        pt1 = max(pt1, abs(t1))
        pt2 = max(pt2, abs(t2))
        x1 = max(limits[0, 0] - q1, q1 - limits[0, 1])
        if x1 > 0.0:
            stats[ST_MAXVIOL] = max(stats[ST_MAXVIOL], x1)
            if x1 > limit_tol:
                stats[ST_NVIOL] += 1.0
        x2 = max(limits[1, 0] - q2, q2 - limits[1, 1])
        if x2 > 0.0:
            stats[ST_MAXVIOL + 1] = max(stats[ST_MAXVIOL + 1], x2)
            if x2 > limit_tol:
                stats[ST_NVIOL + 1] += 1.0
        pqd1 = max(pqd1, abs(w1))
        pqd2 = max(pqd2, abs(w2))
        if log_every > 0 and k % log_every == 0:
            r = k // log_every
            log_q[r, 0] = q1
            log_q[r, 1] = q2
            log_e[r, 0] = e1
            log_e[r, 1] = e2
            log_tau[r, 0] = t1
            log_tau[r, 1] = t2
            for i in range(P):
                log_th[r, i] = th[i]
            log_V[r] = V
        # adaptation law (22), explicit Euler at the control rate
        for i in range(P):
            th[i] += dt * gamma[i] * (Y[0, i] * sv1 + Y[1, i] * sv2)
        # plant, RK4 with the torque held (zero-order hold)
        for sub in range(nsub):
            if sub > 0:
                nupd += 1
                sn1, cs1, sn2, cs2 = _trig_update(nupd, q1, q2, qa1, qa2, sn1, cs1, sn2, cs2)
                qa1, qa2 = q1, q2
            k1a, k1b = _accel_trig(sn1, cs1, sn2, cs2, w1, w2, t1, t2, a, b, c, gk1, gk2)
            if sub == 0:
                pqdd1 = max(pqdd1, abs(k1a))
                pqdd2 = max(pqdd2, abs(k1b))
            hh = 0.5 * h
            # stage angles q + d: sin/cos by the addition formula (see _shift)
            d1, d2 = hh * w1, hh * w2
            x1, y1 = _shift(q1, sn1, cs1, d1)
            x2, y2 = _shift(q2, sn2, cs2, d2)
            k2a, k2b = _accel_trig(x1, y1, x2, y2, w1 + hh * k1a, w2 + hh * k1b, t1, t2, a, b, c, gk1, gk2)
            d1, d2 = hh * (w1 + hh * k1a), hh * (w2 + hh * k1b)
            x1, y1 = _shift(q1, sn1, cs1, d1)
            x2, y2 = _shift(q2, sn2, cs2, d2)
            k3a, k3b = _accel_trig(x1, y1, x2, y2, w1 + hh * k2a, w2 + hh * k2b, t1, t2, a, b, c, gk1, gk2)
            d1, d2 = h * (w1 + hh * k2a), h * (w2 + hh * k2b)
            x1, y1 = _shift(q1, sn1, cs1, d1)
            x2, y2 = _shift(q2, sn2, cs2, d2)
            k4a, k4b = _accel_trig(x1, y1, x2, y2, w1 + h * k3a, w2 + h * k3b, t1, t2, a, b, c, gk1, gk2)
            # q increments: h (w + h/6 (k1 + k2 + k3)), the velocity stages being w + c_i h k_i
            q1 += h * (w1 + h / 6.0 * (k1a + k2a + k3a))
            q2 += h * (w2 + h / 6.0 * (k1b + k2b + k3b))
            w1 += h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
            w2 += h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
        if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(w1) and math.isfinite(w2)):
            finite = False
            break
    seg_stats[seg, SG_MAXERR] = segmax
    stats[ST_SSE], stats[ST_SSE + 1], stats[ST_NAFTER] = sse1, sse2, nafter
    stats[ST_MAXERR], stats[ST_MAXERR + 1] = mx1, mx2
    stats[ST_MAXERR_AFTER], stats[ST_MAXERR_AFTER + 1] = mxa1, mxa2
    stats[ST_PEAK_TAU], stats[ST_PEAK_TAU + 1] = pt1, pt2
    stats[ST_PEAK_TAU_RAW], stats[ST_PEAK_TAU_RAW + 1] = ptr1, ptr2
    stats[ST_PEAK_QD], stats[ST_PEAK_QD + 1] = pqd1, pqd2
    stats[ST_PEAK_QDD], stats[ST_PEAK_QDD + 1] = pqdd1, pqdd2
    stats[ST_V0], stats[ST_V_MAX], stats[ST_V_WORST_INC], stats[ST_V_NINC] = v0, vmax, vworst, vninc
    stats[ST_VEND] = V_prev
    stats[ST_FINITE] = 1.0 if finite else 0.0


@njit(cache=True, fastmath=FASTMATH, parallel=True)
def run_batch(
    qdes, qdes_d, qdes_dd, dt, nsub, kind, Kp, Kv, Lam, gamma, plants, switches, thetas_true,
    theta0s, tau_maxs, x0s, limits, limit_tol, skip, tol_err, tol_theta, log_every,
    stats, seg_stats, log_q, log_e, log_tau, log_th, log_V,
):
    """Run ``S`` sampled-data simulations on one reference, in parallel over simulations.

    Per simulation ``s``: ``plants[s]`` (K, 8) parameter rows active from sample
    ``switches[s]`` (K,) on (``switches[s, 0] == 0``), ``thetas_true[s]`` (K, P),
    ``theta0s[s]`` (P,), ``tau_maxs[s]`` (2,), ``x0s[s]`` = (q1, q2, qd1, qd2).
    Outputs are written into ``stats`` (S, N_STATS), ``seg_stats`` (S, K, N_SEG_STATS)
    and, when ``log_every > 0``, the logs (S, ceil(n / log_every), ...).
    """
    S = plants.shape[0]
    for s in prange(S):
        _simulate_one(
            qdes, qdes_d, qdes_dd, dt, nsub, kind, Kp, Kv, Lam, gamma, plants[s], switches[s],
            thetas_true[s], theta0s[s], tau_maxs[s], x0s[s], limits, limit_tol, skip, tol_err, tol_theta,
            log_every, stats[s], seg_stats[s], log_q[s], log_e[s], log_tau[s], log_th[s], log_V[s],
        )


@njit(cache=True, fastmath=FASTMATH)
def run_serial(
    qdes, qdes_d, qdes_dd, dt, nsub, kind, Kp, Kv, Lam, gamma, plants, switches, thetas_true,
    theta0s, tau_maxs, x0s, limits, limit_tol, skip, tol_err, tol_theta, log_every,
    stats, seg_stats, log_q, log_e, log_tau, log_th, log_V,
):
    """Same as :func:`run_batch`, one simulation after the other (no thread pool: quicker
    to load from the cache and to start for a single simulation)."""
    S = plants.shape[0]
    for s in range(S):
        _simulate_one(
            qdes, qdes_d, qdes_dd, dt, nsub, kind, Kp, Kv, Lam, gamma, plants[s], switches[s],
            thetas_true[s], theta0s[s], tau_maxs[s], x0s[s], limits, limit_tol, skip, tol_err, tol_theta,
            log_every, stats[s], seg_stats[s], log_q[s], log_e[s], log_tau[s], log_th[s], log_V[s],
        )
