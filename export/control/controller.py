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
between samples by classical RK4 (``nsub`` steps per period). Each sample is three
inlined parts with named fields: the control law (:func:`control_law`, :func:`adapt`),
the plant's RK4 step (:func:`elltio.export.control.rk4.rk4_step`) and the statistics
(:func:`elltio.export.control.tally.tally_sample`, records of
:data:`~elltio.export.control.tally.STATS_DTYPE`). :func:`elltio.export.control.continuous.run_continuous`
integrates the ideal continuous-time closed loop: the setting in which the
Lyapunov property holds exactly.

Parameter layout of a plant row: ``[m1, m2, l1, lc1, lc2, I1, I2, g]``.
Regressor kinds: 0 = base (4 parameters), 1 = the paper's seven (corrected).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

from elltio.export.control.rk4 import (  # noqa: F401  (plant_accel, RESYNC: the kernel's public names)
    FASTMATH,
    RESYNC,
    State,
    _accel_trig,
    _coeffs,
    is_finite,
    plant_accel,
    rk4_step,
    trig_follow,
    trig_start,
)
from elltio.export.control.tally import (  # noqa: F401  (the records' layouts, read by name)
    SEG_STATS_DTYPE,
    STATS_DTYPE,
    Checks,
    parameters_sample,
    segment_sample,
    segments_start,
    tally_accel,
    tally_sample,
    tally_start,
    tally_write,
)

#: The reference at the control rate: angles, velocities, accelerations, each (N, 2).
Reference = namedtuple("Reference", ["q", "qd", "qdd"])
#: The controller: control period (s), RK4 steps per period, regressor kind (0 base,
#: 1 paper), gains Kp, Kv, Lam = Kv^-1 Kp (2, 2) and the adaptation gains (P,).
Law = namedtuple("Law", ["dt", "nsub", "kind", "Kp", "Kv", "Lam", "gamma"])
#: One simulated patient: parameter rows (K, 8) active from sample ``switch`` (K,), their
#: true parameters (K, P), the controller's initial estimate (P,), torque limits (2,) and
#: the initial state (q1, q2, qd1, qd2). For a batch the same fields, stacked.
Patient = namedtuple("Patient", ["plant", "switch", "theta_true", "theta0", "tau_max", "x0"])
#: Signals logged every ``every`` samples (0: none): q, e, tau (n, 2), theta_hat (n, P), V (n,).
Logs = namedtuple("Logs", ["every", "q", "e", "tau", "th", "V"])
#: The controller's output at one sample: tracking errors, the sliding variable
#: ``s = ed + Lam e`` and the torque asked for (before clipping).
Command = namedtuple("Command", ["e1", "e2", "s1", "s2", "t1", "t2"])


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


@njit(inline="always", fastmath=FASTMATH)
def control_law(ref, k, x, tr, law, th, Y, l1, g):
    """Eqs. (17)-(18) at sample ``k``: the command, with the regressor written into ``Y``."""
    Lam, Kp, Kv = law.Lam, law.Kp, law.Kv
    e1 = ref.q[k, 0] - x.q1
    e2 = ref.q[k, 1] - x.q2
    ed1 = ref.qd[k, 0] - x.w1
    ed2 = ref.qd[k, 1] - x.w2
    v1 = ref.qd[k, 0] + Lam[0, 0] * e1 + Lam[0, 1] * e2
    v2 = ref.qd[k, 1] + Lam[1, 0] * e1 + Lam[1, 1] * e2
    u1 = ref.qdd[k, 0] + Lam[0, 0] * ed1 + Lam[0, 1] * ed2
    u2 = ref.qdd[k, 1] + Lam[1, 0] * ed1 + Lam[1, 1] * ed2
    s1 = ed1 + Lam[0, 0] * e1 + Lam[0, 1] * e2
    s2 = ed2 + Lam[1, 0] * e1 + Lam[1, 1] * e2
    _fill_regressor(Y, law.kind, tr.s1, tr.s2, tr.c2, tr.s1 * tr.c2 + tr.c1 * tr.s2, x.w1, x.w2, u1, u2, v1, v2, l1, g)
    t1 = Kp[0, 0] * e1 + Kp[0, 1] * e2 + Kv[0, 0] * ed1 + Kv[0, 1] * ed2
    t2 = Kp[1, 0] * e1 + Kp[1, 1] * e2 + Kv[1, 0] * ed1 + Kv[1, 1] * ed2
    for i in range(th.shape[0]):
        t1 += Y[0, i] * th[i]
        t2 += Y[1, i] * th[i]
    return Command(e1, e2, s1, s2, t1, t2)


@njit(inline="always", fastmath=FASTMATH)
def adapt(th, Y, cmd, law):
    """The adaptation law (22), ``theta_hat += dt Gamma Y^T s``, explicit Euler at the control rate."""
    for i in range(th.shape[0]):
        th[i] += law.dt * law.gamma[i] * (Y[0, i] * cmd.s1 + Y[1, i] * cmd.s2)


@njit(inline="always", fastmath=FASTMATH)
def saturate(t, limit):
    """The torque clipped to ``[-limit, limit]``, and whether it was."""
    if t > limit or t < -limit:
        return min(max(t, -limit), limit), True
    return t, False


@njit(inline="always", fastmath=FASTMATH)
def _log(logs, k, x, cmd, t1, t2, th, V):
    r = k // logs.every
    logs.q[r, 0], logs.q[r, 1] = x.q1, x.q2
    logs.e[r, 0], logs.e[r, 1] = cmd.e1, cmd.e2
    logs.tau[r, 0], logs.tau[r, 1] = t1, t2
    for i in range(th.shape[0]):
        logs.th[r, i] = th[i]
    logs.V[r] = V


@njit(cache=True, fastmath=FASTMATH)
def _simulate_one(ref, law, checks, pat, logs, stats, seg_stats):
    """One sampled-data run: per sample the control law, the statistics, the RK4 step(s)."""
    n, nseg = ref.q.shape[0], pat.switch.shape[0]
    Y = np.zeros((2, pat.theta0.shape[0]))
    th = pat.theta0.copy()
    ginv = 1.0 / law.gamma
    base, base_true = np.zeros(4), np.zeros(4)
    seg = 0
    co = _coeffs(pat.plant[0])
    l1, g = pat.plant[0, 2], pat.plant[0, 7]
    _base_of(pat.theta_true[0], law.kind, l1, base_true)
    segments_start(seg_stats)
    h = law.dt / law.nsub
    x = State(pat.x0[0], pat.x0[1], pat.x0[2], pat.x0[3])
    tr = trig_start(x)  # sin/cos of the angles, shifted from sample to sample (see rk4._shift)
    ta = tally_start()
    segmax = 0.0
    finite = True
    for k in range(n):
        switched = seg + 1 < nseg and k >= pat.switch[seg + 1]
        if switched:  # the patient changes (a mass change): new plant, new true parameters
            seg_stats[seg].max_err = segmax
            segmax = 0.0
            seg += 1
            co = _coeffs(pat.plant[seg])
            _base_of(pat.theta_true[seg], law.kind, l1, base_true)
        if k > 0:
            tr = trig_follow(tr, x)
        cmd = control_law(ref, k, x, tr, law, th, Y, l1, g)
        V = _lyapunov(cmd.e1, cmd.e2, cmd.s1, cmd.s2, tr.c2, co.a, co.b, co.c, law.Kp, th, pat.theta_true[seg], ginv)
        t1, sat1 = saturate(cmd.t1, pat.tau_max[0])
        t2, sat2 = saturate(cmd.t2, pat.tau_max[1])
        ta = tally_sample(ta, k, x, cmd, t1, t2, sat1, sat2, V, switched, checks)
        aemax = max(abs(cmd.e1), abs(cmd.e2))
        segmax = max(segmax, aemax)
        segment_sample(seg_stats[seg], k, aemax, checks.tol_err)
        if (k & 7) == 0:  # parameter convergence, checked every 8 samples
            _base_of(th, law.kind, l1, base)
            parameters_sample(seg_stats[seg], k, base, base_true, checks.tol_theta)
        if logs.every > 0 and k % logs.every == 0:
            _log(logs, k, x, cmd, t1, t2, th, V)
        adapt(th, Y, cmd, law)
        for sub in range(law.nsub):  # the plant, RK4 with the torque held (zero-order hold)
            if sub > 0:
                tr = trig_follow(tr, x)
            x, a1, a2 = rk4_step(x, tr, t1, t2, co, h)
            if sub == 0:
                ta = tally_accel(ta, a1, a2)
        if not is_finite(x):
            finite = False
            break
    seg_stats[seg].max_err = segmax
    tally_write(stats, ta, finite)


@njit(inline="always")
def _patient(batch, s):
    return Patient(batch.plant[s], batch.switch[s], batch.theta_true[s], batch.theta0[s], batch.tau_max[s],
                   batch.x0[s])


@njit(inline="always")
def _logs(batch, s):
    return Logs(batch.every, batch.q[s], batch.e[s], batch.tau[s], batch.th[s], batch.V[s])


@njit(cache=True, fastmath=FASTMATH, parallel=True)
def run_batch(ref, law, checks, patients, logs, stats, seg_stats):
    """Run ``S`` sampled-data simulations on one reference, in parallel over simulations.

    ``patients`` is a :class:`Patient` of stacked arrays: ``plant`` (S, K, 8) parameter
    rows active from sample ``switch`` (S, K) on (``switch[s, 0] == 0``), ``theta_true``
    (S, K, P), ``theta0`` (S, P), ``tau_max`` (S, 2), ``x0`` (S, 4) = (q1, q2, qd1, qd2).
    Outputs go to ``stats`` (S,) of :data:`STATS_DTYPE`, ``seg_stats`` (S, K) of
    :data:`SEG_STATS_DTYPE` and, when ``logs.every > 0``, the logs (S, ceil(n / every), ...).
    """
    for s in prange(patients.plant.shape[0]):
        _simulate_one(ref, law, checks, _patient(patients, s), _logs(logs, s), stats[s], seg_stats[s])


@njit(cache=True, fastmath=FASTMATH)
def run_serial(ref, law, checks, patients, logs, stats, seg_stats):
    """Same as :func:`run_batch`, one simulation after the other (no thread pool: quicker
    to load from the cache and to start for a single simulation)."""
    for s in range(patients.plant.shape[0]):
        _simulate_one(ref, law, checks, _patient(patients, s), _logs(logs, s), stats[s], seg_stats[s])
