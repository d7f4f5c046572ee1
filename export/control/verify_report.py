"""Summaries of simulation statistics: per joint, parameters, Lyapunov function, segments."""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from elltio.export.control.closedloop import BatchResult, Gains, Plant
from elltio.export.control.refcheck import JOINT_NAMES
from elltio.export.plant.regressor import PARAMETER_NAMES, paper_to_base


def _deg(x: float) -> float:
    return math.degrees(float(x))


def joint_summary(
    res: BatchResult, s: int, vcfg: Mapping[str, Any], tau_max: Sequence[float], ref_viol: Sequence[int]
) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """Per-joint figures of simulation ``s`` and the reasons it fails the thresholds."""
    st = res.stats[s]
    nafter = max(float(st["n_after"]), 1.0)
    rms_max = float(vcfg.get("rms_max_deg", 1.0))
    max_err = float(vcfg.get("max_error_deg", 3.0))
    margin_min = float(vcfg.get("torque_margin_min_nm", 0.0))
    allow_sat = bool(vcfg.get("allow_saturation", False))
    tol = float(vcfg.get("limit_tolerance_deg", 0.5))
    joints: dict[str, dict[str, Any]] = {}
    reasons: list[str] = []
    if not st["finite"]:
        reasons.append("the simulated state became non-finite (the loop diverged)")
    for j, name in enumerate(JOINT_NAMES):
        peak_raw = float(st["peak_tau_raw"][j])
        d = {
            "rms_deg": _deg(math.sqrt(st["sse"][j] / nafter)),
            "max_deg": _deg(st["max_err"][j]),
            "max_after_transient_deg": _deg(st["max_err_after"][j]),
            "peak_torque_nm": peak_raw,
            "peak_applied_torque_nm": float(st["peak_tau"][j]),
            "torque_limit_nm": float(tau_max[j]),
            "torque_margin_nm": float(tau_max[j]) - peak_raw,
            "saturated_samples": int(st["n_sat"][j]),
            "limit_violations": int(st["n_viol"][j]),
            "max_limit_excursion_deg": _deg(st["max_viol"][j]),
            "reference_limit_violations": int(ref_viol[j]),
            "peak_velocity_deg_s": _deg(st["peak_qd"][j]),
            "peak_acceleration_deg_s2": _deg(st["peak_qdd"][j]),
        }
        joints[name] = d
        if d["rms_deg"] > rms_max:
            reasons.append(f"{name}: RMS error {d['rms_deg']:.3g} deg after the transient exceeds {rms_max} deg")
        if d["max_deg"] > max_err:
            reasons.append(f"{name}: maximum error {d['max_deg']:.3g} deg exceeds {max_err} deg")
        if d["torque_margin_nm"] < margin_min:
            reasons.append(
                f"{name}: peak torque {peak_raw:.3g} N m leaves {d['torque_margin_nm']:.3g} N m to the "
                f"{tau_max[j]:.3g} N m limit (need {margin_min})"
            )
        if d["saturated_samples"] and not allow_sat:
            reasons.append(f"{name}: torque at the actuator limit for {d['saturated_samples']} samples")
        if d["limit_violations"]:
            reasons.append(
                f"{name}: simulated joint outside the comfort range by more than {tol} deg for "
                f"{d['limit_violations']} samples (up to {d['max_limit_excursion_deg']:.3g} deg)"
                + (f"; the reference itself leaves it for {ref_viol[j]} samples" if ref_viol[j] else "")
            )
    return joints, reasons


def _segment_bounds(res: BatchResult, s: int, seg: int) -> tuple[int, int]:
    sw = res.switches[s]
    start = int(sw[seg]) if seg > 0 else 0
    end = int(sw[seg + 1]) if seg + 1 < sw.size and sw[seg + 1] <= res.n else res.n
    return start, min(end, res.n)


def _converged(last: int, start: int, end: int, settle: int, dt: float) -> tuple[bool, float | None]:
    """Converged when within tolerance over the last ``settle`` samples; time from the start."""
    last = int(last)
    if last < 0:
        return True, 0.0
    if last >= end - settle:
        return False, None
    return True, (last + 1 - start) * dt


def parameter_summary(
    res: BatchResult, s: int, gains: Gains, theta0: np.ndarray, base_true: np.ndarray, l1: float, settle: int
) -> dict[str, Any]:
    """Estimates (identifiable base combinations) over the run and whether they converge."""
    logged = res.logs["theta_hat"][s]
    final = logged[-1] if logged.size else theta0
    to_base = (lambda th: np.asarray(th)) if gains.kind == "base" else (lambda th: paper_to_base(th, l1))
    start, end = _segment_bounds(res, s, 0)
    est = {}
    for j, name in enumerate(PARAMETER_NAMES["base"]):
        ok, when = _converged(res.seg_stats[s, 0]["theta_last_off"][j], start, end, settle, res.dt)
        est[name] = {
            "true": float(base_true[j]),
            "initial": float(to_base(theta0)[j]),
            "final": float(to_base(final)[j]),
            "converged": ok,
            "convergence_time_s": when,
        }
    out: dict[str, Any] = {"regressor": gains.kind, "estimated": est}
    if gains.kind == "paper":
        out["adapted_not_identifiable"] = {n: float(v) for n, v in zip(PARAMETER_NAMES["paper"], final)}
    return out


def lyapunov_summary(res: BatchResult, s: int) -> dict[str, Any]:
    """V of eq. (25): start, end, maximum and its worst one-sample increase."""
    st = res.stats[s]
    v0 = float(st["v0"])
    return {
        "V0": v0,
        "V_end": float(st["v_end"]),
        "V_max": float(st["v_max"]),
        "worst_increase": float(st["v_worst_inc"]),
        "worst_increase_relative": float(st["v_worst_inc"]) / v0 if v0 > 0 else 0.0,
        "increasing_samples": int(st["v_n_inc"]),
        "note": "sampled data (zero-order hold, Euler adaptation, torque clipping): small increases "
        "are possible; the ideal continuous-time loop has dV/dt <= 0 (tests/test_closedloop.py)",
    }


def segment_summary(
    res: BatchResult, s: int, vcfg: Mapping[str, Any], plant: Plant, settle_total: int
) -> tuple[dict[str, Any], list[str]]:
    """A mass-change run (simulation ``s``) against the nominal one (simulation 0).

    Re-converged: from some time after the change on, the tracking error differs
    from the nominal run's by at most ``reconverge_tol_deg`` (on the logged
    samples) until the end, at least over the last ``settle_fraction`` of the
    segment. The reference's own hard parts (where even the nominal error exceeds
    the tolerance) thus do not count against it.
    """
    start, end = _segment_bounds(res, s, 1)
    tol = math.radians(float(vcfg.get("reconverge_tol_deg", 0.01)))
    t_log = res.t_log
    dev = np.max(np.abs(res.logs["error"][s] - res.logs["error"][0]), axis=1) if t_log.size else np.zeros(0)
    after = t_log >= start * res.dt
    over = np.nonzero(after & (dev > tol))[0]
    settle_s = float(vcfg.get("settle_fraction", 0.1)) * (end - start) * res.dt
    log_dt = float(t_log[1] - t_log[0]) if t_log.size > 1 else res.dt
    if over.size == 0:
        ok, when = True, 0.0
    else:
        last_t = float(t_log[over[-1]]) + log_dt
        ok = last_t <= end * res.dt - settle_s
        when = last_t - start * res.dt if ok else None
    joints, why = joint_summary(res, s, vcfg, plant.tau_max, [0, 0])
    settle = max(1, int(round(settle_s / res.dt)))
    params = {}
    for j, name in enumerate(PARAMETER_NAMES["base"]):
        p_ok, p_when = _converged(res.seg_stats[s, 1]["theta_last_off"][j], start, end, settle, res.dt)
        params[name] = {"converged": p_ok, "convergence_time_s": p_when}
    summary = {
        "at_s": start * res.dt,
        "m1_kg": [plant.segments[0][1].m1, plant.segments[1][1].m1],
        "max_error_before_deg": _deg(res.seg_stats[s, 0]["max_err"]),
        "max_error_after_deg": _deg(res.seg_stats[s, 1]["max_err"]),
        "max_deviation_from_nominal_deg": _deg(float(np.max(dev[after]))) if np.any(after) else 0.0,
        "reconverged": ok,
        "reconverge_s": when,
        "reconverge_tol_deg": _deg(tol),
        "parameters": params,
        "peak_torque_nm": {n: joints[n]["peak_torque_nm"] for n in JOINT_NAMES},
        "max_deg": {n: joints[n]["max_deg"] for n in JOINT_NAMES},
    }
    keep = [w for w in why if "RMS" not in w]  # RMS spans the change; the maximum still counts
    if not ok:
        keep.append(f"tracking error does not return within {_deg(tol):.3g} deg of the nominal run's")
    summary["pass"] = not keep
    return summary, keep
