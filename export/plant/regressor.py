"""Linearity in the parameters: ``Y(q, qd, u, v) theta = M(q) u + C(q, qd) v + g(q)``.

Two parameterisations (``l1`` and ``g`` are known in both):

``"base"`` (default): the four combinations that the dynamics actually depend on,

    theta = [I1 + m1 lc1^2 + m2 l1^2,  I2 + m2 lc2^2,  m2 lc2,  m1 lc1 + m2 l1].

With ``s2 = sin q2, c2 = cos q2, s1 = sin q1, s12 = sin(q1+q2)`` (from
:mod:`elltio.export.plant.dynamics`: M11 = th1 + th2 + 2 l1 c2 th3, M12 = th2 + l1 c2 th3,
M22 = th2, h = l1 s2 th3, g1 = th4 g s1 + th3 g s12, g2 = th3 g s12):

    Y = [[u1, u1 + u2, l1 c2 (2 u1 + u2) - l1 s2 (qd2 v1 + (qd1 + qd2) v2) + g s12, g s1],
         [0,  u1 + u2, l1 c2 u1 + l1 s2 qd1 v1 + g s12,                             0   ]].

These four are identifiable: the stacked regressor over a trajectory has rank 4.

``"paper"``: the paper's seven parameters (eq. 15) with its misprints corrected,

    theta = [m2, m1 lc1, m2 lc2, m1 lc1^2, m2 lc2^2, I1, I2].

Collecting the coefficient of each parameter in M u + C v + g gives phi11 =
l1^2 u1 + l1 g s1, phi12 = g s1, phi13 = 2 l1 c2 u1 + l1 c2 u2 - l1 s2 qd2 v1
- l1 s2 (qd1+qd2) v2 + g s12, phi14 = phi16 = u1, phi15 = phi17 = u1 + u2,
phi23 = l1 c2 u1 + l1 s2 qd1 v1 + g s12, phi25 = phi27 = u1 + u2, the other
phi2j = 0. The paper prints phi13's first term as ``2 l1 cos(q2) u2`` (the
coefficient of m2 lc2 in M11 u1 is 2 l1 c2 u1) and names theta6, theta7
``l1, l2`` (they multiply u1 and u1 + u2 exactly as I1 and I2 do in M). The
identity test in ``tests/test_regressor.py`` (independent random u, v) shows
the corrected form. Only four combinations of these seven are identifiable:
three directions of theta are never changed by the adaptation law, so the
individual masses of this set are not "estimated", only its base combinations.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from elltio.export.errors import InputError
from elltio.export.plant.dynamics import LegParameters

Kind = Literal["base", "paper"]
PARAMETER_NAMES: dict[str, tuple[str, ...]] = {
    "base": ("I1+m1*lc1^2+m2*l1^2", "I2+m2*lc2^2", "m2*lc2", "m1*lc1+m2*l1"),
    "paper": ("m2", "m1*lc1", "m2*lc2", "m1*lc1^2", "m2*lc2^2", "I1", "I2"),
}
PARAMETER_UNITS: dict[str, tuple[str, ...]] = {
    "base": ("kg m^2", "kg m^2", "kg m", "kg m"),
    "paper": ("kg", "kg m", "kg m", "kg m^2", "kg m^2", "kg m^2", "kg m^2"),
}
KIND_CODE = {"base": 0, "paper": 1}


def check_kind(kind: str) -> int:
    """Numeric code of a parameterisation name (raises :class:`~elltio.export.errors.InputError` on an unknown one)."""
    if kind not in KIND_CODE:
        raise InputError(f"regressor kind: expected one of {sorted(KIND_CODE)}, got {kind!r}")
    return KIND_CODE[kind]


def theta_base(p: LegParameters) -> np.ndarray:
    """The four identifiable parameters of a leg."""
    return np.array(
        [
            p.I1 + p.m1 * p.lc1**2 + p.m2 * p.l1**2,
            p.I2 + p.m2 * p.lc2**2,
            p.m2 * p.lc2,
            p.m1 * p.lc1 + p.m2 * p.l1,
        ]
    )


def theta_paper(p: LegParameters) -> np.ndarray:
    """The paper's seven parameters (theta6, theta7 = I1, I2)."""
    return np.array([p.m2, p.m1 * p.lc1, p.m2 * p.lc2, p.m1 * p.lc1**2, p.m2 * p.lc2**2, p.I1, p.I2])


def theta_of(p: LegParameters, kind: Kind = "base") -> np.ndarray:
    """Parameter vector of a leg in the chosen parameterisation."""
    return theta_base(p) if check_kind(kind) == 0 else theta_paper(p)


def paper_to_base(theta7: np.ndarray, l1: float) -> np.ndarray:
    """Map the paper's seven parameters to the four identifiable ones."""
    m2, m1lc1, m2lc2, m1lc1sq, m2lc2sq, i1, i2 = (float(x) for x in theta7)
    return np.array([i1 + m1lc1sq + m2 * l1**2, i2 + m2lc2sq, m2lc2, m1lc1 + m2 * l1])


def _common(q: np.ndarray, qd: np.ndarray, u: np.ndarray, v: np.ndarray, l1: float, g: float):
    s1, s2, c2 = math.sin(q[0]), math.sin(q[1]), math.cos(q[1])
    s12 = math.sin(q[0] + q[1])
    y13 = l1 * c2 * (2.0 * u[0] + u[1]) - l1 * s2 * (qd[1] * v[0] + (qd[0] + qd[1]) * v[1]) + g * s12
    y23 = l1 * c2 * u[0] + l1 * s2 * qd[0] * v[0] + g * s12
    return s1, y13, y23


def regressor_base(q, qd, u, v, l1: float, g: float) -> np.ndarray:
    """Base regressor, shape (2, 4) (see module docstring)."""
    q, qd, u, v = (np.asarray(x, dtype=float) for x in (q, qd, u, v))
    s1, y13, y23 = _common(q, qd, u, v, l1, g)
    uu = u[0] + u[1]
    return np.array([[u[0], uu, y13, g * s1], [0.0, uu, y23, 0.0]])


def regressor_paper(q, qd, u, v, l1: float, g: float) -> np.ndarray:
    """The paper's regressor Phi (eq. 15), misprints corrected, shape (2, 7)."""
    q, qd, u, v = (np.asarray(x, dtype=float) for x in (q, qd, u, v))
    s1, y13, y23 = _common(q, qd, u, v, l1, g)
    uu = u[0] + u[1]
    row1 = [l1 * l1 * u[0] + l1 * g * s1, g * s1, y13, u[0], uu, u[0], uu]
    row2 = [0.0, 0.0, y23, 0.0, uu, 0.0, uu]
    return np.array([row1, row2])


def regressor(q, qd, u, v, l1: float, g: float = 9.81, kind: Kind = "base") -> np.ndarray:
    """``Y(q, qd, u, v)`` of the chosen parameterisation, shape (2, 4) or (2, 7)."""
    if check_kind(kind) == 0:
        return regressor_base(q, qd, u, v, l1, g)
    return regressor_paper(q, qd, u, v, l1, g)
