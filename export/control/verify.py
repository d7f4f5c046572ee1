"""Closed-loop verification of a reference: does the adaptive controller track it safely?

:func:`verify_reference` takes a reference sampled at the control rate (arrays,
as the firmware tables give it), refuses one whose derivatives are inconsistent
(:mod:`elltio.export.control.refcheck`), and simulates the sampled-data loop
(:mod:`elltio.export.control.closedloop`) for the scenarios of :mod:`elltio.export.control.scenarios`.
:func:`verify_fit` builds the reference (the routine export would build) from a fit document first.

Only identifiable quantities are called *estimated*: the four base combinations
of :mod:`elltio.export.plant.regressor` (with the paper's seven-parameter set, its base
combinations are reported as the estimates and the seven as "adapted").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np

from elltio.capture.body import choose_body
from elltio.capture.config import comfort_limits, load_config
from elltio.export.control.closedloop import BatchResult, Gains, gains_from_config, initial_estimate, simulate_batch
from elltio.export.plant.dynamics import LegParameters
from elltio.export.envelope import check_envelope
from elltio.export.errors import InputError
from elltio.export.plant.params import body_parameters, leg_parameters
from elltio.export.control.refcheck import JOINT_NAMES, check_reference, check_shapes
from elltio.export.plant.regressor import PARAMETER_NAMES, paper_to_base
from elltio.export.control.scenarios import BODY_MASS_SCALE, mass_change_plants, monte_carlo_patients, nominal_plant
from elltio.export.control.verify_fit import reference_from_fit
from elltio.export.control.verify_report import joint_summary, lyapunov_summary, parameter_summary, segment_summary

SCENARIOS = ("nominal", "mass_change", "monte_carlo")


@dataclass
class VerificationResult:
    """Outcome of a verification.

    Attributes
    ----------
    passed
        Every threshold met in every scenario run.
    reasons
        Why it failed (empty when it passed), one sentence each.
    joints
        Nominal scenario, per joint (``knee``, ``ankle``): ``rms_deg``, ``max_deg``,
        ``peak_torque_nm``, ``torque_limit_nm``, ``torque_margin_nm``,
        ``limit_violations``, ``peak_velocity_deg_s``, ``peak_acceleration_deg_s2``, ...
    scenarios
        ``nominal``, ``mass_change``, ``monte_carlo`` summaries.
    signals
        Nominal time series (thinned): ``t, q, q_d, error, tau, theta_hat, V`` (radians).
    details
        Parameters, Lyapunov function, reference checks, simulation settings.
    """

    passed: bool
    reasons: list[str]
    joints: dict[str, dict[str, Any]]
    scenarios: dict[str, Any]
    signals: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    details: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """``{"pass", "joints", "scenarios", "reasons", ...details}`` (JSON-ready)."""
        return {
            "pass": bool(self.passed),
            "joints": self.joints,
            "scenarios": self.scenarios,
            "reasons": list(self.reasons),
            **self.details,
        }


def _full_config(config: Mapping[str, Any] | None) -> dict[str, Any]:
    defaults = load_config()
    if config is None:
        return defaults
    return {k: dict(config.get(k) or defaults[k]) for k in defaults}


def _limits_array(limits_cfg: Mapping[str, Any]) -> np.ndarray:
    comfort = comfort_limits(dict(limits_cfg))
    out = np.array([[-1e9, 1e9], [-1e9, 1e9]])
    for j, name in enumerate(JOINT_NAMES):
        if comfort.get(name) is not None:
            out[j] = comfort[name]
    return out


def _theta_true_base(res: BatchResult, s: int, seg: int, gains: Gains, l1: float) -> np.ndarray:
    th = res.thetas_true[s, seg]
    return th if gains.kind == "base" else paper_to_base(th, l1)


def _reference_violations(q_d: np.ndarray, limits: np.ndarray, tol: float) -> list[int]:
    return [int(np.sum((q_d[:, j] < limits[j, 0] - tol) | (q_d[:, j] > limits[j, 1] + tol))) for j in range(2)]


def transient_s(vcfg: Mapping[str, Any], duration_s: float) -> float:
    """Seconds left out of the RMS at the start of a run (the adaptation transient).

    ``transient_s``, but never more than ``max_transient_fraction`` of the run: the
    envelope caps both (:mod:`elltio.export.envelope`), so the RMS covers at least half.
    """
    return min(float(vcfg.get("transient_s", 20.0)), float(vcfg.get("max_transient_fraction", 0.5)) * duration_s)


def verify_reference(
    t: Any,
    q_d: Any,
    qd_d: Any,
    qdd_d: Any,
    *,
    leg: LegParameters | None = None,
    config: Mapping[str, Any] | None = None,
    scenarios: Sequence[str] = SCENARIOS,
    body: Mapping[str, Any] | None = None,
) -> VerificationResult:
    """Verify a reference sampled at the control rate.

    Parameters
    ----------
    t
        Sample times (s), uniform: their spacing is the control period.
    q_d, qd_d, qdd_d
        Reference (N, 2) [knee, ankle] in rad, rad/s, rad/s^2.
    leg
        The simulated patient (default: from ``body`` and the exoskeleton configuration).
    config
        The configuration in force (sections as :func:`elltio.capture.config.load_config`).
    scenarios
        Which of ``"nominal"`` (always run), ``"mass_change"``, ``"monte_carlo"``.
    body
        Table 1 body parameters of the patient (default: Table 1).

    Raises
    ------
    InputError
        Malformed arrays, or a reference with impulsive / inconsistent derivatives.
    """
    unknown = sorted(set(scenarios) - set(SCENARIOS))
    if unknown:
        raise InputError(f"verify: unknown scenario(s) {unknown}; expected some of {list(SCENARIOS)}")
    t, q_d, qd_d, qdd_d, dt = check_shapes(t, q_d, qd_d, qdd_d)
    cfg = _full_config(config)
    check_envelope(cfg)
    vcfg = cfg["verification"]
    ref_checks = check_reference(t, q_d, qd_d, qdd_d, vcfg.get("reference_checks"))
    gains = replace(gains_from_config(cfg["controller"]), rate_hz=1.0 / float(dt))
    exo = cfg["exoskeleton"]
    patient = leg if leg is not None else leg_parameters(body, exo)
    nominal_prior = leg_parameters(None, exo)
    theta0 = initial_estimate(nominal_prior, gains, cfg["controller"])
    limits = _limits_array(cfg["limits"])
    n = t.size
    duration = n * float(dt)
    skip_s = transient_s(vcfg, duration)
    common = dict(
        limits=limits,
        limit_tol=math.radians(float(vcfg.get("limit_tolerance_deg", 0.5))),
        skip_s=skip_s,
        tol_err=math.radians(float(vcfg.get("reconverge_tol_deg", 0.01))),
        tol_theta=float(vcfg.get("theta_tol_rel", 0.05)),
    )
    plants = {"nominal": nominal_plant(patient, exo)}
    if "mass_change" in scenarios:
        mc_cfg = vcfg.get("scenarios", {}).get("mass_change", {})
        plants.update(mass_change_plants(patient, exo, duration, mc_cfg))
    log_every = max(1, int(round(float(vcfg.get("log_interval_s", 0.01)) / float(dt))))
    res = simulate_batch(q_d, qd_d, qdd_d, list(plants.values()), gains, theta0, log_every=log_every, **common)
    settle = max(1, int(round(float(vcfg.get("settle_fraction", 0.1)) * n)))
    joints, reasons = joint_summary(res, 0, vcfg, plants["nominal"].tau_max, _reference_violations(q_d, limits, common["limit_tol"]))
    base_true = _theta_true_base(res, 0, 0, gains, patient.l1)
    params = parameter_summary(res, 0, gains, theta0, base_true, patient.l1, settle)
    lyap = lyapunov_summary(res, 0)
    out_scen: dict[str, Any] = {"nominal": {"pass": not reasons, "reasons": list(reasons), "lyapunov": lyap}}
    if "mass_change" in scenarios:
        out_scen["mass_change"] = {}
        for s, name in enumerate(list(plants)[1:], start=1):
            summary, why = segment_summary(res, s, vcfg, plants[name], settle)
            out_scen["mass_change"][name] = summary
            reasons += [f"mass change {name}: {w}" for w in why]
    if "monte_carlo" in scenarios:
        summary, why = _monte_carlo(q_d, qd_d, qdd_d, body, exo, vcfg, gains, theta0, common)
        out_scen["monte_carlo"] = summary
        reasons += why
    signals = _signals(res, q_d, qd_d, t, log_every, base_true)
    signals["theta_names"] = PARAMETER_NAMES[gains.kind]
    details = {
        "parameters": params,
        "lyapunov": lyap,
        "reference_checks": ref_checks,
        "simulation": {
            "control_rate_hz": gains.rate_hz,
            "duration_s": duration,
            "transient_s": skip_s,
            "regressor": gains.kind,
            "kp": np.diag(gains.Kp).tolist(),
            "kv": np.diag(gains.Kv).tolist(),
            "patient": patient.to_dict(),
            "body": body_parameters(body) if leg is None else None,
        },
    }
    return VerificationResult(not reasons, reasons, joints, out_scen, signals, details)


def _monte_carlo(q_d, qd_d, qdd_d, body, exo, vcfg, gains, theta0, common):
    mc_cfg = vcfg.get("scenarios", {}).get("monte_carlo", {})
    plants, drawn = monte_carlo_patients(body, exo, mc_cfg)
    if not plants:
        return {"patients": 0}, []
    res = simulate_batch(q_d, qd_d, qdd_d, plants, gains, theta0, log_every=0, **common)
    worst: dict[str, dict[str, float]] = {}
    failed = 0
    first_why: list[str] = []
    for s, plant in enumerate(plants):
        joints, why = joint_summary(res, s, vcfg, plant.tau_max, [0, 0])
        if why:
            failed += 1
            if not first_why:
                first_why = [f"Monte-Carlo patient {s} ({drawn[s]['body_mass_kg']:.1f} kg): {w}" for w in why]
        for name, j in joints.items():
            w = worst.setdefault(name, {"rms_deg": 0.0, "max_deg": 0.0, "peak_torque_nm": 0.0,
                                        "torque_margin_nm": math.inf, "limit_violations": 0})
            w["rms_deg"] = max(w["rms_deg"], j["rms_deg"])
            w["max_deg"] = max(w["max_deg"], j["max_deg"])
            w["peak_torque_nm"] = max(w["peak_torque_nm"], j["peak_torque_nm"])
            w["torque_margin_nm"] = min(w["torque_margin_nm"], j["torque_margin_nm"])
            w["limit_violations"] += j["limit_violations"]
    masses = [d["body_mass_kg"] for d in drawn]
    summary = {
        "patients": len(plants),
        "seed": int(mc_cfg.get("seed", 2017)),
        "body_mass_kg": [min(masses), max(masses)],
        "body_mass_drawn": "{:g} to {:g} times the patient's".format(*mc_cfg.get("body_mass_scale", BODY_MASS_SCALE)),
        "failed_patients": failed,
        "pass": failed == 0,
        "worst": worst,
    }
    reasons = []
    if failed:
        reasons.append(f"Monte-Carlo: {failed} of {len(plants)} patients fail")
        reasons += first_why
    return summary, reasons


def _signals(res: BatchResult, q_d, qd_d, t, log_every: int, base_true) -> dict[str, np.ndarray]:
    idx = np.arange(0, t.size, log_every)
    return {
        "t": t[idx],
        "q": res.logs["q"][0],
        "q_d": q_d[idx],
        "qd_d": qd_d[idx],
        "error": res.logs["error"][0],
        "tau": res.logs["tau"][0],
        "theta_hat": res.logs["theta_hat"][0],
        "theta_true_base": np.asarray(base_true),
        "V": res.logs["V"][0],
    }


def verify_fit(
    fit_json: Mapping[str, Any],
    session_index: int = 0,
    config: Mapping[str, Any] | None = None,
    scenarios: Sequence[str] = SCENARIOS,
    body: Mapping[str, Any] | None = None,
) -> VerificationResult:
    """Verify the routine one session of a fit document gives.

    The reference is the routine ``elltio export`` builds from the fit (smooth saturation,
    analytic derivatives, a joint that did not move held), continuous at the control rate; see
    :func:`elltio.export.control.verify_fit.reference_from_fit` for durations and held joints.
    The patient simulated is the session's body, else ``body`` (``--body``), else the
    paper's volunteer; ``details["body"]`` says which (:func:`elltio.capture.body.choose_body`).
    """
    cfg = _full_config(config)
    t, q_d, qd_d, qdd_d, notes, recorded = reference_from_fit(fit_json, session_index, cfg)
    chosen = choose_body(recorded, body, f"fit: sessions[{session_index}]")
    res = verify_reference(t, q_d, qd_d, qdd_d, config=cfg, scenarios=scenarios, body=chosen.values)
    res.details["notes"] = notes
    res.details["body"] = chosen.fields()
    return res
