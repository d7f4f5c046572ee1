"""Rigid-body model of the knee/ankle exoskeleton with the patient's leg (the paper's eq. 2).

Conventions
-----------
The leg is the paper's planar 2R arm in the sagittal plane:

- ``q1`` is the shank's angle from the *downward* vertical (the shank hanging
  freely is ``q1 = 0``; knee extension is positive);
- ``q2`` is the foot link's angle relative to the shank (ankle).

Following the paper, the foot is modelled as a second link that continues
along the shank at ``q2 = 0`` (a planar 2R arm): its centre of mass lies
``lc2`` from the ankle along that link. (An anatomical foot is roughly
perpendicular to the shank; the paper's model, which we keep, folds that
offset into its parameters.) With the knee at the origin, x horizontal
(forward) and y up, the centres of mass are

    p1 = lc1 (sin q1, -cos q1),
    p2 = l1 (sin q1, -cos q1) + lc2 (sin(q1+q2), -cos(q1+q2)),

so the potential energy is ``U = -(m1 lc1 + m2 l1) g cos q1 - m2 g lc2 cos(q1+q2)``
(hanging is its minimum) and ``g(q) = dU/dq`` gives the paper's gravity terms
``g1 = (m1 lc1 + m2 l1) g sin q1 + m2 g lc2 sin(q1+q2)``, ``g2 = m2 g lc2 sin(q1+q2)``.

Coriolis matrix (a misprint in the paper)
-----------------------------------------
With ``h = m2 l1 lc2 sin q2`` the only configuration-dependent entries of M
are ``M11 = a + 2 b cos q2`` and ``M12 = M21 = c + b cos q2`` (``b = m2 l1 lc2``),
so dM11/dq2 = -2h, dM12/dq2 = -h and every other partial derivative is zero.
The Christoffel symbols ``c_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2``
and ``C_ij = sum_k c_ijk qd_k`` give

    C11 = c_111 qd1 + c_112 qd2 = 0 + (-2h)/2 qd2           = -h qd2
    C12 = c_121 qd1 + c_122 qd2 = (-2h)/2 qd1 + (-h - h + 0)/2 qd2
                                                           = -h (qd1 + qd2)
    C21 = c_211 qd1 + c_212 qd2 = (0 + 0 + 2h)/2 qd1 + 0    =  h qd1
    C22 = 0.

The paper prints ``C12 = -h qd1``; with it ``Mdot - 2C`` is not skew-symmetric
and the Lyapunov argument of eqs. (25)-(33) fails. ``tests/test_dynamics.py``
checks the skew-symmetry at random states and compares ``C qd + g`` with
Pinocchio.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from elltio.export.errors import InputError

GRAVITY = 9.81


@dataclass(frozen=True)
class LegParameters:
    """Inertial parameters of the two links (leg segment plus exoskeleton link).

    Attributes
    ----------
    m1, m2
        Masses of the shank link and the foot link (kg).
    l1
        Shank length, knee to ankle (m).
    lc1, lc2
        Distances of the centres of mass from the knee and from the ankle (m).
    I1, I2
        Moments of inertia about each link's centre of mass (kg m^2).
    g
        Gravitational acceleration (m/s^2).
    """

    m1: float
    m2: float
    l1: float
    lc1: float
    lc2: float
    I1: float
    I2: float
    g: float = GRAVITY

    def __post_init__(self) -> None:
        for name in ("m1", "m2", "l1", "g"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"LegParameters.{name}: expected a positive number, got {value!r}")
        for name in ("lc1", "lc2", "I1", "I2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"LegParameters.{name}: expected a number >= 0, got {value!r}")

    def as_array(self) -> np.ndarray:
        """``[m1, m2, l1, lc1, lc2, I1, I2, g]`` (the layout the numba kernel uses)."""
        return np.array([self.m1, self.m2, self.l1, self.lc1, self.lc2, self.I1, self.I2, self.g])

    def to_dict(self) -> dict[str, float]:
        """Plain dictionary (for JSON)."""
        return {k: float(v) for k, v in asdict(self).items()}

    def with_(self, **changes: float) -> "LegParameters":
        """A copy with some fields changed."""
        return replace(self, **changes)


def _coefficients(p: LegParameters) -> tuple[float, float, float]:
    a = p.I1 + p.m1 * p.lc1**2 + p.m2 * p.l1**2 + p.I2 + p.m2 * p.lc2**2
    b = p.m2 * p.l1 * p.lc2
    c = p.I2 + p.m2 * p.lc2**2
    return a, b, c


def mass_matrix(q: np.ndarray, p: LegParameters) -> np.ndarray:
    """Inertia matrix M(q), shape (2, 2), symmetric positive definite."""
    a, b, c = _coefficients(p)
    c2 = math.cos(float(q[1]))
    m12 = c + b * c2
    return np.array([[a + 2.0 * b * c2, m12], [m12, c]])


def mass_matrix_dot(q: np.ndarray, qd: np.ndarray, p: LegParameters) -> np.ndarray:
    """Time derivative of M along a motion, ``dM/dq2 * qd2``."""
    h = p.m2 * p.l1 * p.lc2 * math.sin(float(q[1]))
    qd2 = float(qd[1])
    return np.array([[-2.0 * h * qd2, -h * qd2], [-h * qd2, 0.0]])


def coriolis_matrix(q: np.ndarray, qd: np.ndarray, p: LegParameters) -> np.ndarray:
    """Coriolis/centrifugal matrix C(q, qd) from the Christoffel symbols (see module doc)."""
    h = p.m2 * p.l1 * p.lc2 * math.sin(float(q[1]))
    qd1, qd2 = float(qd[0]), float(qd[1])
    # C12 = -h (qd1 + qd2): the paper prints -h qd1 (misprint, see module docstring).
    return np.array([[-h * qd2, -h * (qd1 + qd2)], [h * qd1, 0.0]])


def gravity_vector(q: np.ndarray, p: LegParameters) -> np.ndarray:
    """Gravity torques g(q) = dU/dq, shape (2,)."""
    s1 = math.sin(float(q[0]))
    s12 = math.sin(float(q[0]) + float(q[1]))
    g2 = p.m2 * p.g * p.lc2 * s12
    return np.array([(p.m1 * p.lc1 + p.m2 * p.l1) * p.g * s1 + g2, g2])


def inverse_dynamics(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, p: LegParameters) -> np.ndarray:
    """Joint torques ``M qdd + C qd + g`` that produce ``qdd`` (no human torque, as in the paper)."""
    qd = np.asarray(qd, dtype=float)
    return mass_matrix(q, p) @ np.asarray(qdd, dtype=float) + coriolis_matrix(q, qd, p) @ qd + gravity_vector(q, p)


def forward_dynamics(q: np.ndarray, qd: np.ndarray, tau: np.ndarray, p: LegParameters) -> np.ndarray:
    """Joint accelerations ``M^-1 (tau - C qd - g)``."""
    qd = np.asarray(qd, dtype=float)
    rhs = np.asarray(tau, dtype=float) - coriolis_matrix(q, qd, p) @ qd - gravity_vector(q, p)
    return np.linalg.solve(mass_matrix(q, p), rhs)


def kinetic_energy(q: np.ndarray, qd: np.ndarray, p: LegParameters) -> float:
    """``qd^T M qd / 2`` (J)."""
    qd = np.asarray(qd, dtype=float)
    return 0.5 * float(qd @ mass_matrix(q, p) @ qd)


def potential_energy(q: np.ndarray, p: LegParameters) -> float:
    """Gravitational potential energy, zero with the knee at the origin (J)."""
    q1, q12 = float(q[0]), float(q[0]) + float(q[1])
    return -(p.m1 * p.lc1 + p.m2 * p.l1) * p.g * math.cos(q1) - p.m2 * p.g * p.lc2 * math.cos(q12)
