"""Patient body parameters plus exoskeleton links -> :class:`LegParameters` and torque limits.

Body parameters are the paper's Table 1 fields (metres and kilograms):
``height_m, mass_kg, knee_height_m, foot_length_m`` (and, unused by the model,
``waist_diameter_m, hip_height_m, foot_width_m``). Missing fields take the
Table 1 values (the paper's 14-year-old volunteer).

Segment model (Winter, *Biomechanics and Motor Control of Human Movement*, table 4.1):

- shank mass 4.6 % and foot mass 1.4 % of the body mass (the paper's ref. [9]);
- shank length ``l1 = knee_height - ankle_height`` with the ankle height 0.039 of
  the body height (Winter's figure 4.1); for Table 1 that is 0.490 - 0.062 = 0.428 m;
- shank centre of mass 0.433 of its length from the knee, radius of gyration
  0.302 of its length about the centre of mass;
- foot: the paper's foot link of length ``foot_length``; centre of mass 0.50 of it
  from the ankle, radius of gyration 0.475 about the centre of mass.

Each model link combines the body segment and the exoskeleton link
(``data/exoskeleton.toml``): masses add, the centre of mass is the mass-weighted
mean, and the inertia about the combined centre of mass follows from the
parallel-axis theorem.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from elltio.capture.body import check_fields
from elltio.capture.config import load_config
from elltio.capture.errors import SessionError
from elltio.capture.session import TABLE1_BODY
from elltio.export.plant.dynamics import GRAVITY, LegParameters
from elltio.export.envelope import config_number
from elltio.export.errors import InputError

WINTER = {
    "shank_mass_fraction": 0.046,
    "foot_mass_fraction": 0.014,
    "ankle_height_fraction": 0.039,
    "shank_com_fraction": 0.433,
    "shank_gyration_fraction": 0.302,
    "foot_com_fraction": 0.50,
    "foot_gyration_fraction": 0.475,
}


def body_parameters(body: Mapping[str, Any] | None = None, source: str = "body") -> dict[str, float]:
    """Table 1 values overridden by ``body``, checked for plausibility.

    Raises
    ------
    InputError
        An unknown field, or one that is not a finite number in its plausible range
        (:data:`elltio.capture.body.PLAUSIBLE`).
    """
    try:
        out = {**TABLE1_BODY, **check_fields(dict(body or {}), source)}
    except SessionError as exc:
        raise InputError(str(exc)) from None
    ankle = WINTER["ankle_height_fraction"] * out["height_m"]
    if out["knee_height_m"] <= ankle + 0.1:
        raise InputError(f"{source}: knee_height_m = {out['knee_height_m']} is too small for the height")
    return out


def _number(table: Mapping[str, Any], key: str, where: str) -> float:
    return config_number(table, key, f"exoskeleton: [{where}]", at_least=0.0)


def _combine(m_a: float, c_a: float, i_a: float, m_b: float, c_b: float, i_b: float):
    m = m_a + m_b
    c = (m_a * c_a + m_b * c_b) / m
    inertia = i_a + m_a * (c_a - c) ** 2 + i_b + m_b * (c_b - c) ** 2
    return m, c, inertia


def leg_parameters(
    body: Mapping[str, Any] | None = None,
    exoskeleton: Mapping[str, Any] | None = None,
    g: float = GRAVITY,
) -> LegParameters:
    """The model's two links for one patient wearing the exoskeleton.

    Parameters
    ----------
    body
        Table 1 fields (defaults: Table 1).
    exoskeleton
        The ``exoskeleton`` configuration section (default: ``data/exoskeleton.toml``).
    """
    if exoskeleton is None:
        exoskeleton = load_config()["exoskeleton"]
    b = body_parameters(body)
    links = exoskeleton.get("links", {})
    shank, foot = links.get("shank", {}), links.get("foot", {})
    l1 = b["knee_height_m"] - WINTER["ankle_height_fraction"] * b["height_m"]
    lf = b["foot_length_m"]
    ms_b = WINTER["shank_mass_fraction"] * b["mass_kg"]
    mf_b = WINTER["foot_mass_fraction"] * b["mass_kg"]
    shank_body = (ms_b, WINTER["shank_com_fraction"] * l1, ms_b * (WINTER["shank_gyration_fraction"] * l1) ** 2)
    foot_body = (mf_b, WINTER["foot_com_fraction"] * lf, mf_b * (WINTER["foot_gyration_fraction"] * lf) ** 2)
    ms_e = _number(shank, "mass_kg", "links.shank")
    mf_e = _number(foot, "mass_kg", "links.foot")
    shank_exo = (
        ms_e,
        _number(shank, "com_fraction", "links.shank") * l1,
        ms_e * (_number(shank, "gyration_fraction", "links.shank") * l1) ** 2,
    )
    foot_exo = (
        mf_e,
        _number(foot, "com_fraction", "links.foot") * lf,
        mf_e * (_number(foot, "gyration_fraction", "links.foot") * lf) ** 2,
    )
    m1, lc1, i1 = _combine(*shank_body, *shank_exo)
    m2, lc2, i2 = _combine(*foot_body, *foot_exo)
    return LegParameters(m1=m1, m2=m2, l1=l1, lc1=lc1, lc2=lc2, I1=i1, I2=i2, g=g)


def torque_limits(leg: LegParameters, exoskeleton: Mapping[str, Any] | None = None) -> tuple[float, float]:
    """Peak joint torques (knee, ankle) in N m from the SEA reduced model (eqs. 12-13).

    ``fa = fm ml / (ml + mn)`` with ``ml`` the link's mass (the paper: ml1 = m1,
    ml2 = m2), ``tau1 = fa OA cos(beta)``, ``tau2 = fa d1``.
    """
    if exoskeleton is None:
        exoskeleton = load_config()["exoskeleton"]
    sea = exoskeleton.get("sea", {})
    knee, ankle = sea.get("knee", {}), sea.get("ankle", {})
    fa1 = _number(knee, "max_motor_force_n", "sea.knee") * leg.m1 / (leg.m1 + _number(knee, "nut_mass_kg", "sea.knee"))
    fa2 = _number(ankle, "max_motor_force_n", "sea.ankle") * leg.m2 / (leg.m2 + _number(ankle, "nut_mass_kg", "sea.ankle"))
    beta = math.radians(_number(knee, "beta_deg", "sea.knee"))
    return (
        fa1 * _number(knee, "lever_oa_m", "sea.knee") * math.cos(beta),
        fa2 * _number(ankle, "lever_d1_m", "sea.ankle"),
    )
