"""Flat rows of a session fit: one per joint, units in the column names (CSV, Parquet)."""

from __future__ import annotations

import math
from typing import Any


_STDERR_UNITS = {"B": "rad", "C": "rad", "Ci": "rad", "omega": "rad_s", "t_shift": "s",
                 "sat_low": "rad", "sat_high": "rad"}
_CPM_KEYS = ("rom_min_deg", "rom_max_deg", "rom_span_deg", "speed_deg_min", "pause_low_s",
             "pause_high_s", "warm_up_s", "cycles_per_min")


def _moving_row(j: dict[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {
        "form": j.get("form"), "B_rad": j["B"], "C_rad": j["C"], "Ci_rad": j["Ci"],
        "omega_rad_s": j["omega"], "period_s": 2 * math.pi / j["omega"] if j["omega"] else None,
        "t_shift_s": j["t_shift"], "sat_low_rad": j["sat_low"], "sat_high_rad": j["sat_high"],
    }
    for name, unit in _STDERR_UNITS.items():
        row[f"stderr_{name}_{unit}"] = j.get("stderr", {}).get(name)
    row.update({"rmse_rad": j["rmse"], "r2": j["r2"], "aic": j["aic"], "bic": j["bic"],
                "n": j["n"], "converged": j["converged"],
                "verdict": j.get("verdict"), "variance_explained": j.get("model_fit", {}).get("variance_explained")})
    cons = j["cycles"]["consistency"]
    row.update({
        "n_cycles": j["cycles"]["n_cycles"],
        "period_mean_s": cons["period_s"]["mean"], "period_cv": cons["period_s"]["cv"],
        "amplitude_mean_rad": cons["amplitude_rad"]["mean"], "amplitude_cv": cons["amplitude_rad"]["cv"],
        "hold_low_mean_s": cons["hold_low_s"]["mean"], "hold_high_mean_s": cons["hold_high_s"]["mean"],
    })
    row.update({f"cpm_{k}": j["cpm"][k] for k in _CPM_KEYS})
    cmp_ = j["comparison"]
    models = cmp_["models"]
    row.update({
        "noise_floor_rad": cmp_["noise_floor_rad"], "best_model": cmp_["best"],
        "delta_bic_best": cmp_["delta_bic_best"], "paper_window_rmse_rad": models["paper"]["rmse"],
        "fourier_K": models["fourier"]["K"], "fourier_rmse_rad": models["fourier"]["rmse"],
        "template_rmse_rad": models.get("template", {}).get("rmse"),
        "template_scaled_rmse_rad": models.get("template_scaled", {}).get("rmse"),
        "cycle_gain_cv": models.get("template_scaled", {}).get("gain_cv"),
    })
    return row


def flat_rows(session: dict[str, Any]) -> list[dict[str, Any]]:
    """One flat row per joint of a :meth:`SessionFit.to_dict` result (units in column names)."""
    head = {k: session.get(k) for k in ("source", "session_id", "patient_id", "exercise", "synthetic")}
    head["time_origin_s"] = session.get("time_origin_s")
    rows = []
    for name, j in session["joints"].items():
        row = {**head, "joint": name, "static": bool(j.get("static"))}
        if j.get("static"):
            row.update({"mean_rad": j["mean"], "std_rad": j["std"]})
        else:
            row.update(_moving_row(j))
        rows.append(row)
    return rows
