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
paper's a) and e2 once tau > (40 / b)^(1/3), so they are computed before that only.
The passes over the samples are the numba kernels of :mod:`elltio.fitting.kernels`.
"""

from __future__ import annotations

import numpy as np

from elltio.fitting import kernels
from elltio.fitting.model import Form

RAW = ("B", "C", "Ci", "omega", "t_shift")
NAMES = RAW + ("sat_high", "sat_low")
_INDEX = {k: i for i, k in enumerate(NAMES)}
_EXP_CUT = 40.0
STEP_TOL = 0.01  # Gauss-Newton stops when every step is below this fraction of its standard error
COST_TOL = 1e-3  # ... or when the cost changes by less than this many noise variances


class ClippedModel:
    """Residual ``clip(m(t)) - q`` and its Jacobian for a set of varying parameters.

    Every evaluation is one pass of a :mod:`elltio.fitting.kernels` kernel over the
    samples; :meth:`residual` and :meth:`jacobian` return fresh arrays.

    Parameters
    ----------
    t, q
        Samples (s, rad), t strictly increasing.
    form
        ``"intended"`` or ``"paper"``.
    ramp_a, ramp_b
        The ramp constants (fixed).
    """

    def __init__(self, t: np.ndarray, q: np.ndarray, form: Form, ramp_a: float, ramp_b: float,
                 uniform: bool | None = None) -> None:
        self.t = np.ascontiguousarray(t, dtype=float)
        self.q = np.ascontiguousarray(q, dtype=float)
        self.form = form
        self.a, self.b = float(ramp_a), float(ramp_b)
        self.cut1 = float(np.sqrt(_EXP_CUT / ramp_a))
        self.cut2 = float((_EXP_CUT / ramp_b) ** (1.0 / 3.0))
        self._paper = form == "paper"
        self._key: tuple | None = None
        self._jac_key: tuple | None = None
        self._jac = np.empty((0, 0))
        self._raw = self.model = np.empty(0)
        self._levels: tuple[float | None, float | None] = (None, None)
        self.nfev = 0
        self._decimated: dict[int, ClippedModel] = {}
        self._ne: tuple[tuple, tuple[float, np.ndarray, np.ndarray]] | None = None
        n = len(self.t)
        self.dt = float(self.t[-1] - self.t[0]) / (n - 1)
        if uniform is None:
            grid = self.t[0] + self.dt * np.arange(n)
            uniform = bool(np.max(np.abs(self.t - grid)) <= 1e-9 * self.dt)
        self.uniform = uniform

    def decimated(self, stride: int) -> ClippedModel:
        """The same model on every ``stride``-th sample (made once per stride, then reused).

        A copy of its own even for ``stride = 1``, so that its evaluations never
        replace this model's cached one. An even grid stays even.
        """
        if stride not in self._decimated:
            self._decimated[stride] = ClippedModel(self.t[::stride], self.q[::stride], self.form,
                                                   self.a, self.b, self.uniform or None)
        return self._decimated[stride]

    def _args(self, v: dict[str, float | None]) -> tuple:
        hi, lo = v.get("sat_high"), v.get("sat_low")
        p = np.array([float(v[k]) for k in RAW] + [hi if hi is not None else 0.0,  # type: ignore[arg-type]
                                                    lo if lo is not None else 0.0])
        return (p, hi is not None, lo is not None, self._paper, self.uniform, self.dt,
                self.a, self.b, self.cut1, self.cut2)

    def _core(self, v: dict[str, float | None]) -> None:
        key = tuple(v.get(k) for k in NAMES)
        if key == self._key:
            return
        n = len(self.t)
        raw, mc, r = np.empty(n), np.empty(n), np.empty(n)
        self.sse = kernels.evaluate(self.t, self.q, *self._args(v), raw, mc, r)
        self.nfev += 1
        self._key = key
        self._raw, self.model, self._r = raw, mc, r  # the clipped model and its residual
        self._levels = (v.get("sat_high"), v.get("sat_low"))

    @property
    def held_hi(self) -> np.ndarray | None:
        """Samples held at ``sat_high`` at the last evaluation (None without that level)."""
        hi = self._levels[0]
        return None if hi is None else self._raw > hi

    @property
    def held_lo(self) -> np.ndarray | None:
        """Samples held at ``sat_low`` at the last evaluation (None without that level)."""
        lo = self._levels[1]
        return None if lo is None else self._raw < lo

    def residual(self, v: dict[str, float | None]) -> np.ndarray:
        """``clip(m) - q`` at the parameter values ``v``."""
        self._core(v)
        return self._r

    def normal_equations(self, v: dict[str, float | None]) -> tuple[float, np.ndarray, np.ndarray]:
        """``(cost, J^T J, J^T r)`` over all of :data:`NAMES` (7 x 7, 7), the Jacobian never stored.

        The last point's are kept: asked again at the same values (the solvers' stages
        meet at the point where one stopped), they are returned without a pass. The
        arrays are read-only.
        """
        key = tuple(v.get(k) for k in NAMES)
        if self._ne is not None and self._ne[0] == key:  # the same point asked again (read-only arrays)
            return self._ne[1]
        H, g = np.empty((7, 7)), np.empty(7)
        sse = kernels.normal_equations(self.t, self.q, *self._args(v), H, g)
        self.nfev += 1
        H.flags.writeable = g.flags.writeable = False
        self._ne = (key, (float(sse), H, g))
        return self._ne[1]

    def jacobian(
        self, v: dict[str, float | None], names: list[str], scale: np.ndarray | None = None,
        rows_last: bool = False,
    ) -> np.ndarray:
        """Jacobian ``d residual / d name``, each column times ``scale`` (default 1).

        Shape ``(len(names), n)`` (col_deriv layout), or ``(n, len(names))`` with
        ``rows_last`` (scipy's least_squares layout), C-contiguous either way. Cached
        for the last arguments (the solvers ask twice at the start).
        """
        sc = np.ones(len(names)) if scale is None else np.ascontiguousarray(scale, dtype=float)
        key = (tuple(v.get(k) for k in NAMES), tuple(names), tuple(sc), rows_last)
        if self._jac_key == key:
            return self._jac
        cols = np.array([_INDEX[k] for k in names], dtype=np.int64)
        if rows_last:
            J = np.empty((len(self.t), len(names)))
            kernels.jacobian(self.t, *self._args(v), cols, sc, J.T)
        else:
            J = np.empty((len(names), len(self.t)))
            kernels.jacobian(self.t, *self._args(v), cols, sc, J)
        self._jac_key, self._jac = key, J
        return J

    def gauss_newton(
        self, v: dict[str, float | None], names: list[str], max_iter: int = 20
    ) -> tuple[dict[str, float | None], bool]:
        """Damped Gauss-Newton (Levenberg-Marquardt on the normal equations).

        Cheap iterations (one fused pass over the samples gives the cost,
        ``J^T J`` and ``J^T r``) that bring the start to the optimum, so that the
        final lmfit pass needs a single step. Stops when the next step is below
        :data:`STEP_TOL` of every parameter's standard error (from the diagonal
        of ``J^T J``, i.e. ignoring correlations), or when an accepted step below
        10 times that lowers the cost by less than :data:`COST_TOL` noise
        variances (the hard clip makes the cost piecewise smooth: Gauss-Newton
        can wobble at that level).

        Returns
        -------
        values, converged
        """
        v = dict(v)
        idx = np.array([_INDEX[k] for k in names], dtype=np.int64)
        cost, H7, g7 = self.normal_equations(v)
        dof = max(len(self.t) - len(names), 1)
        lam = 1e-4
        for _ in range(max_iter):
            s2 = cost / dof  # the step scale: uncorrelated standard errors sqrt(s2 / H_jj)
            while True:
                step, ok, small, small10 = kernels.damped_step(H7, g7, idx, lam, s2, STEP_TOL)
                if not ok:
                    return v, False
                if small:
                    return v, True
                trial = dict(v)
                for k, name in enumerate(names):
                    trial[name] = float(v[name]) + float(step[k])  # type: ignore[arg-type]
                ct, Ht, gt = self.normal_equations(trial)
                if ct < cost:
                    break
                lam *= 10.0
                if lam > 1e10:
                    return v, small10
            gain = cost - ct
            v, cost, H7, g7, lam = trial, ct, Ht, gt, max(lam * 0.1, 1e-12)
            if gain < COST_TOL * cost / dof and small10:
                return v, True
        return v, False

    def polish(
        self, v: dict[str, float | None], names: list[str], gtol: float, max_iter: int = 4
    ) -> dict[str, float | None]:
        """Gauss-Newton steps until MINPACK's gradient test would pass at ``v``.

        The test of ``lmder`` (``gtol``): every Jacobian column's cosine with the
        residual, ``|J_j^T r| / (|J_j| |r|)``, at most ``gtol``. A weak, correlated
        parameter (Ci of a held joint) can leave the step test of
        :meth:`gauss_newton` satisfied and this one not; a few more passes here are
        far cheaper than the iterations (each a QR of the full Jacobian) the final
        lmfit pass would otherwise make. Steps are kept only when they lower the cost.
        """
        idx = np.array([_INDEX[k] for k in names], dtype=np.int64)
        cost, H, g = self.normal_equations(v)
        dof = max(len(self.t) - len(names), 1)
        for _ in range(max_iter):
            d = np.sqrt(np.maximum(np.diag(H)[idx], 1e-300))
            if np.all(np.abs(g[idx]) <= gtol * d * np.sqrt(cost)):
                break
            step, ok, _, _ = kernels.damped_step(H, g, idx, 1e-9, cost / dof, STEP_TOL)
            if not ok:
                break
            trial = dict(v)
            for k, name in enumerate(names):
                trial[name] = float(v[name]) + float(step[k])  # type: ignore[arg-type]
            ct, Ht, gt = self.normal_equations(trial)
            if not ct < cost:
                break
            v, cost, H, g = trial, ct, Ht, gt
        return v
