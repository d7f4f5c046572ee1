"""Closed-loop simulation: gains from the configuration, plants, and the numba kernels.

The controller runs at ``rate_hz`` on a reference sampled at that rate
(arrays ``q_d, qd_d, qdd_d`` of shape (N, 2), columns knee and ankle). The
controller's initial estimate is taken from the *nominal* patient (Table 1 body,
default exoskeleton) scaled by ``initial_estimate.fraction_of_nominal``: it knows
neither the patient nor a mass change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from elltio.export.control import controller as K
from elltio.export.control.continuous import run_continuous
from elltio.export.plant.dynamics import LegParameters
from elltio.export.errors import InputError
from elltio.export.plant.regressor import PARAMETER_NAMES, check_kind, theta_of


@dataclass(frozen=True)
class Gains:
    """Controller gains and sampling.

    Attributes
    ----------
    Kp, Kv
        Symmetric positive definite (2, 2) gains (N m/rad, N m s/rad).
    gamma
        Diagonal of the adaptation gain Gamma, one per parameter.
    kind
        Regressor parameterisation, ``"base"`` or ``"paper"``.
    rate_hz
        Control rate (zero-order hold between samples).
    substeps
        RK4 steps of the plant per control period.
    """

    Kp: np.ndarray
    Kv: np.ndarray
    gamma: np.ndarray
    kind: str = "base"
    rate_hz: float = 1000.0
    substeps: int = 1

    @property
    def Lam(self) -> np.ndarray:
        """``Lambda = Kv^-1 Kp`` (so that ``Kv Lambda = Kp`` exactly as the proof needs)."""
        return np.linalg.solve(self.Kv, self.Kp)

    @property
    def names(self) -> tuple[str, ...]:
        return PARAMETER_NAMES[self.kind]


def _vector(table: Mapping[str, Any], key: str, n: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(table[key], dtype=float)
    except KeyError as exc:
        raise InputError(f"controller: [{where}] needs {key!r} ({n} numbers)") from exc
    except (TypeError, ValueError) as exc:
        raise InputError(f"controller: [{where}].{key} must be numbers, got {table[key]!r}") from exc
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(f"controller: [{where}].{key} must be {n} positive numbers, got {table[key]!r}")
    return arr


def gains_from_config(controller: Mapping[str, Any]) -> Gains:
    """Build :class:`Gains` from the ``controller`` configuration section."""
    kind = str(controller.get("regressor", "base"))
    try:
        check_kind(kind)
    except ValueError as exc:
        raise InputError(f"controller: {exc}") from None
    gains = controller.get("gains", {})
    kp = _vector(gains, "kp", 2, "gains")
    kv = _vector(gains, "kv", 2, "gains")
    gamma = _vector(gains, "gamma" if kind == "base" else "gamma_paper", 4 if kind == "base" else 7, "gains")
    rate = float(controller.get("rate_hz", 1000.0))
    sub = int(controller.get("substeps", 1))
    if not (rate > 0 and sub >= 1):
        raise InputError(f"controller: rate_hz must be > 0 and substeps >= 1, got {rate!r}, {sub!r}")
    return Gains(np.diag(kp), np.diag(kv), gamma, kind, rate, sub)


def initial_estimate(nominal: LegParameters, gains: Gains, controller: Mapping[str, Any]) -> np.ndarray:
    """The controller's theta_hat(0): the nominal patient's parameters times a fraction."""
    frac = float(controller.get("initial_estimate", {}).get("fraction_of_nominal", 0.5))
    return frac * theta_of(nominal, gains.kind)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Plant:
    """One simulated patient: parameter segments and actuator limits.

    ``segments``: (start time in s, parameters), the first starting at 0.
    """

    segments: tuple[tuple[float, LegParameters], ...]
    tau_max: tuple[float, float]

    @classmethod
    def constant(cls, leg: LegParameters, tau_max: Sequence[float]) -> "Plant":
        return cls(((0.0, leg),), (float(tau_max[0]), float(tau_max[1])))


@dataclass
class BatchResult:
    """Outputs of :func:`simulate_batch` (arrays indexed by simulation first).

    ``stats`` (S,) records of :data:`elltio.export.control.tally.STATS_DTYPE` and
    ``seg_stats`` (S, K) of :data:`~elltio.export.control.tally.SEG_STATS_DTYPE`,
    read by name: ``stats[s]["sse"][joint]``, ``seg_stats[s, i]["max_err"]``.
    """

    dt: float
    n: int
    stats: np.ndarray
    seg_stats: np.ndarray
    switches: np.ndarray
    t_log: np.ndarray
    logs: dict[str, np.ndarray] = field(default_factory=dict)
    thetas_true: np.ndarray | None = None


def _pack_plants(plants: Sequence[Plant], kind: str, dt: float, n: int):
    nseg = max(len(p.segments) for p in plants)
    S = len(plants)
    P = 4 if kind == "base" else 7
    rows = np.zeros((S, nseg, 8))
    switches = np.full((S, nseg), n + 1, dtype=np.int64)
    thetas = np.zeros((S, nseg, P))
    tau = np.zeros((S, 2))
    for s, plant in enumerate(plants):
        for i, (t0, leg) in enumerate(plant.segments):
            rows[s, i] = leg.as_array()
            switches[s, i] = 0 if i == 0 else int(round(t0 / dt))
            thetas[s, i] = theta_of(leg, kind)  # type: ignore[arg-type]
        for i in range(len(plant.segments), nseg):  # pad with the last segment (never reached)
            rows[s, i], thetas[s, i] = rows[s, i - 1], thetas[s, i - 1]
        tau[s] = plant.tau_max
    return rows, switches, thetas, tau


def simulate_batch(
    q_d: np.ndarray,
    qd_d: np.ndarray,
    qdd_d: np.ndarray,
    plants: Sequence[Plant],
    gains: Gains,
    theta0: np.ndarray,
    *,
    limits: np.ndarray,
    limit_tol: float = 0.0,
    skip_s: float = 20.0,
    tol_err: float = math.radians(0.1),
    tol_theta: float = 0.05,
    log_every: int = 0,
    x0: np.ndarray | None = None,
) -> BatchResult:
    """Run the sampled-data loop for several plants on one reference (numba, parallel).

    Parameters
    ----------
    q_d, qd_d, qdd_d
        Reference at the control rate, shape (N, 2), radians.
    plants
        The simulated patients.
    theta0
        Initial estimate, shared by all simulations.
    limits
        Comfort range (2, 2) ``[[knee_lo, knee_hi], [ankle_lo, ankle_hi]]`` (rad).
    limit_tol
        Excursions beyond the comfort range up to this (rad) are not counted.
    skip_s
        Adaptation transient excluded from the RMS (s).
    tol_err, tol_theta
        Re-convergence tolerances: tracking error (rad), relative parameter error.
    log_every
        Log every this many samples (0: no signals, statistics only).
    x0
        Initial state (q1, q2, qd1, qd2); default the reference's first sample.
    """
    dt = 1.0 / gains.rate_hz
    n = q_d.shape[0]
    rows, switches, thetas, tau = _pack_plants(plants, gains.kind, dt, n)
    S, nseg, P = thetas.shape
    if x0 is None:
        x0 = np.array([q_d[0, 0], q_d[0, 1], qd_d[0, 0], qd_d[0, 1]])
    x0s = np.tile(np.asarray(x0, dtype=float), (S, 1))
    theta0s = np.tile(np.asarray(theta0, dtype=float), (S, 1))
    nlog = (n + log_every - 1) // log_every if log_every > 0 else 0
    logs = {
        "q": np.zeros((S, nlog, 2)),
        "error": np.zeros((S, nlog, 2)),
        "tau": np.zeros((S, nlog, 2)),
        "theta_hat": np.zeros((S, nlog, P)),
        "V": np.zeros((S, nlog)),
    }
    stats = np.zeros(S, dtype=K.STATS_DTYPE)
    seg_stats = np.zeros((S, nseg), dtype=K.SEG_STATS_DTYPE)
    kernel = K.run_batch if S > 1 else K.run_serial
    f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    kernel(
        K.Reference(f64(q_d), f64(qd_d), f64(qdd_d)),
        K.Law(dt, int(gains.substeps), check_kind(gains.kind), f64(gains.Kp), f64(gains.Kv), f64(gains.Lam),
              f64(gains.gamma)),
        K.Checks(f64(limits), float(limit_tol), int(round(skip_s / dt)), float(tol_err), float(tol_theta)),
        K.Patient(rows, switches, thetas, theta0s, tau, x0s),
        K.Logs(int(log_every), logs["q"], logs["error"], logs["tau"], logs["theta_hat"], logs["V"]),
        stats, seg_stats,
    )
    t_log = np.arange(nlog) * dt * log_every if log_every > 0 else np.zeros(0)
    return BatchResult(dt, n, stats, seg_stats, switches, t_log, logs, thetas)


def simulate_continuous(
    reference: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
    duration_s: float,
    dt: float,
    leg: LegParameters,
    gains: Gains,
    theta0: np.ndarray,
    x0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The ideal continuous-time closed loop (no sampling, no saturation), RK4 step ``dt``.

    ``reference(t) -> (q, qd, qdd)`` arrays (len(t), 2). Returns ``t, V, Vdot, X``
    with ``X`` the states ``(q, qd, theta_hat)`` and ``Vdot`` the analytic
    derivative of eq. (33) along the computed motion.
    """
    n = int(round(duration_s / dt))
    th = np.arange(2 * n + 1) * (dt / 2.0)
    r, rd, rdd = (np.ascontiguousarray(a, dtype=float) for a in reference(th))
    if x0 is None:
        x0 = np.array([r[0, 0], r[0, 1], rd[0, 0], rd[0, 1]])
    V, Vdot, X = run_continuous(
        r, rd, rdd, dt, check_kind(gains.kind), np.ascontiguousarray(gains.Kp, dtype=float),
        np.ascontiguousarray(gains.Kv, dtype=float), np.ascontiguousarray(gains.Lam),
        np.ascontiguousarray(gains.gamma, dtype=float), leg.as_array(),
        theta_of(leg, gains.kind), np.asarray(theta0, dtype=float), np.asarray(x0, dtype=float),  # type: ignore[arg-type]
    )
    return th[::2], V, Vdot, X
