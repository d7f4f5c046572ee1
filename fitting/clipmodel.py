"""The hard-clipped trajectory as a least-squares residual with its analytic Jacobian.

Intended form: ``m = B (1 - e1) + Ci e1 + C (1 - e2) sin(w tau)``; paper form
(the offset term is ``A Ci``): ``m = A (1 - e1) + A Ci + C (1 - e2) sin(w tau)``,
``A = B - Ci``; ``e1 = exp(-a tau^2)``, ``e2 = exp(-b tau^3)``,
``tau = max(t + t_shift, 0)``. Partial derivatives, by hand:

=========  =====================================  =====================================
parameter  intended                               paper
=========  =====================================  =====================================
B          1 - e1                                 1 - e1 + Ci
Ci         e1                                     B - 2 Ci - 1 + e1
C          (1 - e2) s                             (1 - e2) s
omega      C (1 - e2) tau c                       C (1 - e2) tau c
t_shift    2 a tau e1 (B - Ci) + C dS             2 a tau e1 A + C dS
=========  =====================================  =====================================

with ``s, c = sin, cos (w tau)`` and ``dS = 3 b tau^2 e2 s + (1 - e2) w c``. Before
the onset (tau = 0) every column is 0 except the offset ones. Held samples
(``m > sat_high`` or ``m < sat_low``) have derivative 1 for their level and 0
for the rest. ``tests/test_fit.py`` checks the columns against central differences.

The ramps only matter early: e1 < exp(-40) once tau > sqrt(40 / a) (45 s for the
paper's a) and e2 once tau > (40 / b)^(1/3), so they are computed on that prefix only.
"""

from __future__ import annotations

import numpy as np

from fitting.model import Form

RAW = ("B", "C", "Ci", "omega", "t_shift")
NAMES = RAW + ("sat_high", "sat_low")
_EXP_CUT = 40.0
STEP_TOL = 0.01  # Gauss-Newton stops when every step is below this fraction of its standard error
COST_TOL = 1e-3  # ... or when the cost changes by less than this many noise variances


class ClippedModel:
    """Residual ``clip(m(t)) - q`` and its Jacobian for a set of varying parameters.

    Parameters
    ----------
    t, q
        Samples (s, rad), t strictly increasing.
    form
        ``"intended"`` or ``"paper"``.
    ramp_a, ramp_b
        The ramp constants (fixed).
    """

    def __init__(self, t: np.ndarray, q: np.ndarray, form: Form, ramp_a: float, ramp_b: float) -> None:
        self.t, self.q, self.form = t, q, form
        self.a, self.b = ramp_a, ramp_b
        self.cut1 = np.sqrt(_EXP_CUT / ramp_a)
        self.cut2 = (_EXP_CUT / ramp_b) ** (1.0 / 3.0)
        self._key: tuple | None = None
        self._jac_key: tuple | None = None
        self._jac = np.empty((0, 0))
        self.nfev = 0
        n = len(t)
        self.dt = float(t[-1] - t[0]) / (n - 1)
        grid = t[0] + self.dt * np.arange(n)
        self.uniform = bool(np.max(np.abs(t - grid)) <= 1e-9 * self.dt)

    def _sincos(self, w: float, ts: float, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """sin and cos of ``w tau``; on a uniform grid by angle addition over blocks.

        ``w (t0 + ts) + w dt (L j + l)``: trig of ~n/L block starts and L offsets,
        combined as ``sin(a + b) = sin a cos b + cos a sin b`` (4 times fewer
        transcendental calls than np.sin + np.cos; exact to rounding).
        """
        if not self.uniform:
            ph = w * tau
            return np.sin(ph), np.cos(ph)
        n, L = len(self.t), 256
        nb = -(-n // L)
        a = w * (self.t[0] + ts) + (w * self.dt * L) * np.arange(nb)
        b = (w * self.dt) * np.arange(L)
        sa, ca, sb, cb = np.sin(a)[:, None], np.cos(a)[:, None], np.sin(b), np.cos(b)
        s = (sa * cb + ca * sb).ravel()[:n]
        c = (ca * cb - sa * sb).ravel()[:n]
        i0 = int(np.searchsorted(self.t, -ts, side="right"))  # before the onset: tau = 0
        if i0:
            s[:i0], c[:i0] = 0.0, 1.0
        return s, c

    def _core(self, v: dict[str, float | None]) -> None:
        key = tuple(v.get(k) for k in NAMES)
        if key == self._key:
            return
        self._key = key
        self.nfev += 1
        t, a, b = self.t, self.a, self.b
        B, C, Ci, w, ts = (float(v[k]) for k in RAW)  # type: ignore[arg-type]
        tau = np.maximum(t + ts, 0.0)
        i1 = int(np.searchsorted(t, self.cut1 - ts))
        i2 = int(np.searchsorted(t, self.cut2 - ts))
        s, c = self._sincos(w, ts, tau)
        e1 = np.exp(-a * tau[:i1] ** 2)
        e2 = np.exp(-b * tau[:i2] ** 3)
        A = B - Ci
        m = (B if self.form == "intended" else A * (1.0 + Ci)) + C * s
        m[:i1] -= A * e1
        m[:i2] -= C * e2 * s[:i2]
        hi, lo = v.get("sat_high"), v.get("sat_low")
        held_hi = m > hi if hi is not None else None
        held_lo = m < lo if lo is not None else None
        mc = m
        if held_hi is not None or held_lo is not None:
            mc = m.copy()
            if held_hi is not None:
                mc[held_hi] = hi
            if held_lo is not None:
                mc[held_lo] = lo
        self._st = (B, C, Ci, w, ts, tau, i1, i2, s, c, e1, e2, held_hi, held_lo)
        self.held_hi, self.held_lo = held_hi, held_lo  # boolean masks, or None without that level
        self.model = mc

    def residual(self, v: dict[str, float | None]) -> np.ndarray:
        """``clip(m) - q`` at the parameter values ``v``."""
        self._core(v)
        return self.model - self.q

    def jacobian(self, v: dict[str, float | None], names: list[str]) -> np.ndarray:
        """Jacobian rows ``d residual / d name`` (shape ``(len(names), n)``, col_deriv layout).

        Cached for the last parameter values (scipy's leastsq asks twice at the start).
        """
        self._core(v)
        if self._jac_key == (self._key, tuple(names)):
            return self._jac
        B, C, Ci, w, ts, tau, i1, i2, s, c, e1, e2, held_hi, held_lo = self._st
        a, b, n = self.a, self.b, len(self.t)
        A = B - Ci
        J = np.zeros((len(names), n))
        paper = self.form == "paper"
        for r, name in enumerate(names):
            row = J[r]
            if name == "B":
                row[:] = 1.0 + (Ci if paper else 0.0)
                row[:i1] -= e1
            elif name == "Ci":
                if paper:
                    row[:] = B - 2.0 * Ci - 1.0
                row[:i1] += e1
            elif name == "C":
                row[:] = s
                row[:i2] -= e2 * s[:i2]
            elif name == "omega":
                row[:] = C * tau * c
                row[:i2] -= C * e2 * tau[:i2] * c[:i2]
            elif name == "t_shift":
                row[:] = C * w * c
                row[:i1] += 2.0 * a * A * tau[:i1] * e1
                tp = tau[:i2]
                row[:i2] += C * (3.0 * b * tp**2 * e2 * s[:i2] - e2 * w * c[:i2])
        free = None
        for held in (held_hi, held_lo):
            if held is not None:
                free = ~held if free is None else free & ~held
        if free is not None:
            J *= free
        for r, name in enumerate(names):
            if name == "sat_high":
                J[r] = held_hi
            elif name == "sat_low":
                J[r] = held_lo
        self._jac_key, self._jac = (self._key, tuple(names)), J
        return J

    def gauss_newton(
        self, v: dict[str, float | None], names: list[str], max_iter: int = 20
    ) -> tuple[dict[str, float | None], bool]:
        """Damped Gauss-Newton (Levenberg-Marquardt on the normal equations).

        Cheap iterations (``J J^T`` is p x p) that bring the start to the
        optimum, so that the final lmfit pass needs a single step. Stops when
        the next step is below :data:`STEP_TOL` of every parameter's standard error
        (from the diagonal of ``J J^T``, i.e. ignoring correlations), or when an
        accepted step below 10 times that lowers the cost by less than
        :data:`COST_TOL` noise variances (the hard clip makes the cost piecewise
        smooth: Gauss-Newton can wobble at that level).

        Returns
        -------
        values, converged
        """
        v = dict(v)
        r = self.residual(v)
        cost = float(r @ r)
        dof = max(len(r) - len(names), 1)
        lam = 1e-4
        for _ in range(max_iter):
            J = self.jacobian(v, names)
            H = J @ J.T
            g = J @ r
            dd = np.maximum(np.diag(H), 1e-300)
            se = np.sqrt(cost / dof / dd)  # uncorrelated standard errors: the step scale
            while True:
                try:
                    step = -np.linalg.solve(H + lam * np.diag(dd), g)
                except np.linalg.LinAlgError:
                    return v, False
                small = bool(np.all(np.abs(step) < STEP_TOL * se))
                if small:
                    return v, True
                trial = dict(v)
                for k, name in enumerate(names):
                    trial[name] = float(v[name]) + float(step[k])  # type: ignore[arg-type]
                rt = self.residual(trial)
                ct = float(rt @ rt)
                if ct < cost:
                    break
                lam *= 10.0
                if lam > 1e10:
                    self.residual(v)
                    return v, bool(np.all(np.abs(step) < 10 * STEP_TOL * se))
            gain = cost - ct
            v, r, cost, lam = trial, rt, ct, max(lam * 0.1, 1e-12)
            if gain < COST_TOL * cost / dof and np.all(np.abs(step) < 10 * STEP_TOL * se):
                return v, True
        return v, False
