"""Statistics of a closed-loop run, kept sample by sample in the numba loop.

:data:`STATS_DTYPE` and :data:`SEG_STATS_DTYPE` are the records the kernel fills (one
per simulation, one per plant segment), read by name on the Python side
(``stats[s]["sse"][joint]``). While the loop runs they are a :class:`Tally` named tuple
that each sample replaces (:func:`tally_sample`): inlined, its fields stay in registers.
Pairs are (knee, ankle).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from elltio.export.control.rk4 import FASTMATH

STATS_DTYPE = np.dtype([
    ("sse", "f8", (2,)),  # sum of squared errors after the transient (rad^2)
    ("n_after", "i8"),  # samples after the transient
    ("max_err", "f8", (2,)),  # max |e| over the whole run (rad)
    ("max_err_after", "f8", (2,)),  # max |e| after the transient (rad)
    ("peak_tau", "f8", (2,)),  # peak |tau| commanded after clipping (N m)
    ("peak_tau_raw", "f8", (2,)),  # peak |tau| the controller asked for (N m)
    ("n_sat", "i8", (2,)),  # samples at the torque limit
    ("n_viol", "i8", (2,)),  # samples more than limit_tol outside the comfort range
    ("max_viol", "f8", (2,)),  # largest excursion outside the comfort range (rad, 0 if none)
    ("peak_qd", "f8", (2,)),  # peak |qd| of the simulated joint (rad/s)
    ("peak_qdd", "f8", (2,)),  # peak |qdd| of the simulated joint (rad/s^2)
    ("v_worst_inc", "f8"),  # largest one-sample increase of V (J), switch samples excluded
    ("v_n_inc", "i8"),  # samples where V increased
    ("v0", "f8"),  # V at the first sample (J)
    ("v_end", "f8"),  # V at the last sample (J)
    ("v_max", "f8"),  # largest V (J)
    ("finite", "?"),  # the state stayed finite
])
#: Per plant segment (segment i starts at switch i).
SEG_STATS_DTYPE = np.dtype([
    ("last_exceed", "i8"),  # last sample where max |e| > tol_err (-1 if never)
    ("max_err", "f8"),  # max |e| over both joints within the segment (rad)
    ("theta_last_off", "i8", (4,)),  # last sample (checked every 8) where a base parameter is off by > tol_theta
])

#: The running statistics (the fields of STATS_DTYPE but ``v_end``/``finite``; ``v_prev``
#: is the previous sample's V).
Tally = namedtuple("Tally", [
    "sse", "n_after", "max_err", "max_err_after", "peak_tau", "peak_tau_raw", "n_sat", "n_viol", "max_viol",
    "peak_qd", "peak_qdd", "v_worst_inc", "v_n_inc", "v0", "v_max", "v_prev",
])
#: What the statistics are checked against: comfort range (2, 2) rad and its tolerance (rad),
#: samples of the adaptation transient, re-convergence tolerances (rad, relative).
Checks = namedtuple("Checks", ["limits", "limit_tol", "skip", "tol_err", "tol_theta"])


@njit(inline="always", fastmath=FASTMATH)
def tally_start():
    """Nothing seen yet."""
    zero, none = (0.0, 0.0), (0, 0)
    return Tally(sse=zero, n_after=0, max_err=zero, max_err_after=zero, peak_tau=zero, peak_tau_raw=zero,
                 n_sat=none, n_viol=none, max_viol=zero, peak_qd=zero, peak_qdd=zero, v_worst_inc=0.0,
                 v_n_inc=0, v0=0.0, v_max=0.0, v_prev=0.0)


@njit(inline="always", fastmath=FASTMATH)
def _max2(pair, x1, x2):
    return max(pair[0], x1), max(pair[1], x2)


@njit(inline="always", fastmath=FASTMATH)
def _excursion(pair, count, q, lo, hi, tol):
    """Largest excursion outside [lo, hi] and samples beyond ``tol``, one joint."""
    x = max(lo - q, q - hi)
    if x > 0.0:
        pair = max(pair, x)
        if x > tol:
            count += 1
    return pair, count


@njit(inline="always", fastmath=FASTMATH)
def _lyapunov_tally(ta, k, V, switched):
    """(v0, v_max, v_worst_inc, v_n_inc) after sample ``k`` of V."""
    if k == 0:
        return V, V, ta.v_worst_inc, ta.v_n_inc
    vmax, vworst, vninc = ta.v_max, ta.v_worst_inc, ta.v_n_inc
    dV = V - ta.v_prev
    if dV > 0.0 and not switched:
        vninc += 1
        if dV > vworst:
            vworst = dV
    if V > vmax:
        vmax = V
    return ta.v0, vmax, vworst, vninc


@njit(inline="always", fastmath=FASTMATH)
def tally_sample(ta, k, x, cmd, t1, t2, sat1, sat2, V, switched, checks):
    """The statistics after sample ``k``: state ``x``, command ``cmd`` (raw torque), applied
    torque ``t1, t2`` (``sat``: clipped), V of eq. (25)."""
    v0, vmax, vworst, vninc = _lyapunov_tally(ta, k, V, switched)
    ae1, ae2 = abs(cmd.e1), abs(cmd.e2)
    sse, n_after, mxa = ta.sse, ta.n_after, ta.max_err_after
    if k >= checks.skip:
        sse = (sse[0] + cmd.e1 * cmd.e1, sse[1] + cmd.e2 * cmd.e2)
        n_after += 1
        mxa = _max2(mxa, ae1, ae2)
    lim = checks.limits
    viol1, nviol1 = _excursion(ta.max_viol[0], ta.n_viol[0], x.q1, lim[0, 0], lim[0, 1], checks.limit_tol)
    viol2, nviol2 = _excursion(ta.max_viol[1], ta.n_viol[1], x.q2, lim[1, 0], lim[1, 1], checks.limit_tol)
    n_sat = (ta.n_sat[0] + np.int64(sat1), ta.n_sat[1] + np.int64(sat2))
    return Tally(
        sse=sse, n_after=n_after, max_err=_max2(ta.max_err, ae1, ae2), max_err_after=mxa,
        peak_tau=_max2(ta.peak_tau, abs(t1), abs(t2)),
        peak_tau_raw=_max2(ta.peak_tau_raw, abs(cmd.t1), abs(cmd.t2)),
        n_sat=n_sat, n_viol=(nviol1, nviol2), max_viol=(viol1, viol2),
        peak_qd=_max2(ta.peak_qd, abs(x.w1), abs(x.w2)), peak_qdd=ta.peak_qdd,
        v_worst_inc=vworst, v_n_inc=vninc, v0=v0, v_max=vmax, v_prev=V,
    )


@njit(inline="always", fastmath=FASTMATH)
def tally_accel(ta, a1, a2):
    """The statistics with the joint accelerations at the sample (rad/s^2)."""
    return Tally(ta.sse, ta.n_after, ta.max_err, ta.max_err_after, ta.peak_tau, ta.peak_tau_raw, ta.n_sat,
                 ta.n_viol, ta.max_viol, ta.peak_qd, _max2(ta.peak_qdd, abs(a1), abs(a2)), ta.v_worst_inc,
                 ta.v_n_inc, ta.v0, ta.v_max, ta.v_prev)


@njit(inline="always", fastmath=FASTMATH)
def tally_write(rec, ta, finite):
    """Copy the statistics into a :data:`STATS_DTYPE` record."""
    for j in range(2):
        rec.sse[j] = ta.sse[j]
        rec.max_err[j] = ta.max_err[j]
        rec.max_err_after[j] = ta.max_err_after[j]
        rec.peak_tau[j] = ta.peak_tau[j]
        rec.peak_tau_raw[j] = ta.peak_tau_raw[j]
        rec.n_sat[j] = ta.n_sat[j]
        rec.n_viol[j] = ta.n_viol[j]
        rec.max_viol[j] = ta.max_viol[j]
        rec.peak_qd[j] = ta.peak_qd[j]
        rec.peak_qdd[j] = ta.peak_qdd[j]
    rec.n_after = ta.n_after
    rec.v_worst_inc, rec.v_n_inc, rec.v0, rec.v_max = ta.v_worst_inc, ta.v_n_inc, ta.v0, ta.v_max
    rec.v_end = ta.v_prev
    rec.finite = finite


@njit(inline="always", fastmath=FASTMATH)
def segments_start(seg_stats):
    """Every segment: never off, no error yet."""
    for i in range(seg_stats.shape[0]):
        seg_stats[i].last_exceed = -1
        seg_stats[i].max_err = 0.0
        for j in range(4):
            seg_stats[i].theta_last_off[j] = -1


@njit(inline="always", fastmath=FASTMATH)
def segment_sample(rec, k, aemax, tol_err):
    """Sample ``k`` in a segment's record: the last sample whose error exceeds ``tol_err``."""
    if aemax > tol_err:
        rec.last_exceed = k


@njit(inline="always", fastmath=FASTMATH)
def parameters_sample(rec, k, base, base_true, tol_theta):
    """Sample ``k`` in a segment's record: the base parameters still off by more than ``tol_theta``."""
    for j in range(4):
        if abs(base[j] - base_true[j]) > tol_theta * abs(base_true[j]):
            rec.theta_last_off[j] = k
