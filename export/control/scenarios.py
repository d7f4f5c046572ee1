"""The simulated patients of the verification: nominal, mass change, Monte-Carlo.

- ``nominal``: the session's patient (its body parameters, the default exoskeleton).
- ``mass_change``: the paper's experiment; the lower leg's mass changes mid-run
  by each ``delta_kg`` (the mass is added or removed at the shank's centre of
  mass, so lc1 and I1 about it are unchanged). The controller is not told.
- ``monte_carlo``: ``patients`` patients drawn with a seeded generator: body mass
  the patient's times a factor uniform in ``body_mass_scale`` (default 0.65 to 1.6:
  the paper's 38 kg volunteer gives 25 to 61 kg, the population this drew for every
  patient before, which left a 120 kg patient's robustness checked on children); height, knee height and foot length scaled together
  by ``height_scale``; each exoskeleton link's mass by ``exo_mass_scale`` and its
  centre-of-mass and gyration fractions by ``exo_com_scale``.
"""

from __future__ import annotations

import copy
from typing import Any, Mapping

import numpy as np

from elltio.capture.body import PLAUSIBLE
from elltio.export.control.closedloop import Plant
from elltio.export.plant.dynamics import LegParameters
from elltio.export.errors import InputError
from elltio.export.plant.params import body_parameters, leg_parameters, torque_limits


def nominal_plant(leg: LegParameters, exoskeleton: Mapping[str, Any]) -> Plant:
    """The patient with the SEA torque limits of its link masses."""
    return Plant.constant(leg, torque_limits(leg, exoskeleton))


def mass_change_plants(
    leg: LegParameters, exoskeleton: Mapping[str, Any], duration_s: float, cfg: Mapping[str, Any]
) -> dict[str, Plant]:
    """One plant per mass change, keyed like ``"+1kg"``; the change happens at ``at_fraction``."""
    deltas = [float(d) for d in cfg.get("delta_kg", [1.0, -1.0])]
    at = float(cfg.get("at_fraction", 0.5)) * duration_s
    tau = torque_limits(leg, exoskeleton)
    out: dict[str, Plant] = {}
    for d in deltas:
        if leg.m1 + d <= 0.1:
            raise InputError(
                f"verification: [scenarios.mass_change] delta_kg {d} leaves the lower leg with "
                f"{leg.m1 + d:.3g} kg"
            )
        out[f"{d:+g}kg"] = Plant(((0.0, leg), (at, leg.with_(m1=leg.m1 + d))), tau)
    return out


def _uniform(rng: np.random.Generator, cfg: Mapping[str, Any], key: str, default: list[float]) -> float:
    lo, hi = (float(x) for x in cfg.get(key, default))
    if lo > hi:
        raise InputError(f"verification: [scenarios.monte_carlo] {key} must be [low, high], got {[lo, hi]}")
    return float(rng.uniform(lo, hi))


#: The default spread of the Monte-Carlo's body mass, a factor on the patient's.
BODY_MASS_SCALE = (0.65, 1.6)


def _plausible(key: str, value: float) -> float:
    """A drawn value held inside the plausible range the body check applies (a 240 kg patient's
    population goes up to 250 kg, not to a value the check would refuse as a unit mistake)."""
    lo, hi = PLAUSIBLE[key]
    return min(max(value, lo), hi)


def monte_carlo_patients(
    body: Mapping[str, Any] | None, exoskeleton: Mapping[str, Any], cfg: Mapping[str, Any]
) -> tuple[list[Plant], list[dict[str, float]]]:
    """Seeded random patients: their plants and what was drawn for each."""
    n = int(cfg.get("patients", 20))
    if n < 0:
        raise InputError(f"verification: [scenarios.monte_carlo] patients must be >= 0, got {n}")
    rng = np.random.default_rng(int(cfg.get("seed", 2017)))
    base = body_parameters(body)
    plants: list[Plant] = []
    drawn: list[dict[str, float]] = []
    for _ in range(n):
        scale = _uniform(rng, cfg, "height_scale", [0.9, 1.1])
        b = dict(base)
        b["mass_kg"] = _plausible("mass_kg", float(base["mass_kg"]) * _uniform(rng, cfg, "body_mass_scale",
                                                                              list(BODY_MASS_SCALE)))
        for key in ("height_m", "knee_height_m", "foot_length_m"):
            b[key] = _plausible(key, base[key] * scale)
        exo = copy.deepcopy(dict(exoskeleton))
        for link in ("shank", "foot"):
            table = exo.setdefault("links", {}).setdefault(link, {})
            table["mass_kg"] = float(table.get("mass_kg", 0.0)) * _uniform(rng, cfg, "exo_mass_scale", [0.8, 1.2])
            c = _uniform(rng, cfg, "exo_com_scale", [0.9, 1.1])
            table["com_fraction"] = float(table.get("com_fraction", 0.5)) * c
            table["gyration_fraction"] = float(table.get("gyration_fraction", 0.3)) * c
        leg = leg_parameters(b, exo, g=9.81)
        plants.append(Plant.constant(leg, torque_limits(leg, exo)))
        drawn.append({"body_mass_kg": b["mass_kg"], "height_m": b["height_m"], "m1": leg.m1, "m2": leg.m2})
    return plants, drawn
