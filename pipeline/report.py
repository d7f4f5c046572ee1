"""Per-session report: one self-contained HTML page (figures embedded as base64 PNG) and
the same figures as PNG files beside it.

The page shows the demonstration against the fitted trajectory (the paper's Figure 7),
the residuals, the per-cycle table and its consistency, the model comparison, the fit in
continuous-passive-motion terms, the link quality and gaps, the exported routine with the
limits it was checked against, the closed-loop tracking, error and estimates (the
paper's Figures 8 and 9), and pass or fail with the reasons. Every text that comes from
data is escaped with :func:`html.escape`; angles are shown in degrees and labelled.
"""

from __future__ import annotations

import base64
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from elltio.capture.session import Recording, atomic_write_bytes, atomic_write_text
from elltio.pipeline import figures as F
from elltio.pipeline.markup import CSS, esc, fmt, kv_table, table

ANGLE_KEYS = ("B", "C", "Ci", "sat_low", "sat_high", "mean")


@dataclass
class SessionReport:
    """Everything one session's report shows (plain data, radians inside).

    Attributes
    ----------
    rec
        The recording.
    fit
        The fitting stage's JSON for this session (``SessionFit.to_dict()``).
    verification
        The verification's JSON (``VerificationResult.to_json()`` as a dict), or ``None``.
    signals
        The verification's named time series (``t``, ``q``, ``q_d``, ``error``, ...).
    export
        ``{"dir", "files", "routine": {joint: {"t", "q"}}, "limits": {joint: (lo, hi)}}``,
        or ``None`` when nothing was exported.
    passed, reasons
        The session's verdict and why (the verdict's lines: each limit broken, where and what would pass).
    headline, details
        The verdict in one sentence, and every failed check behind it.
    described
        False when the paper's model does not describe the demonstration.
    """

    rec: Recording
    fit: Mapping[str, Any]
    verification: Mapping[str, Any] | None = None
    signals: Mapping[str, Any] | None = None
    export: Mapping[str, Any] | None = None
    passed: bool = False
    reasons: list[str] = field(default_factory=list)
    headline: str = ""
    details: list[str] = field(default_factory=list)
    described: bool = True


def _deg(value: Any) -> float | None:
    return None if value is None else math.degrees(float(value))


def fit_table(fit: Mapping[str, Any]) -> str:
    """The paper's parameters per joint, angles in degrees, with standard errors."""
    rows = []
    for joint, jf in fit.get("joints", {}).items():
        if jf.get("static"):
            rows.append([joint, "static", _deg(jf.get("mean")), None, None, None, None, None, None, None, None])
            continue
        se = jf.get("stderr") or {}
        omega = float(jf["omega"])
        rows.append([
            joint, "paper's model", _deg(jf["B"]), _deg(jf["C"]), _deg(jf["Ci"]),
            f"{omega:.5g} ± {float(se.get('omega') or 0):.2g}", 2 * math.pi / omega if omega else None,
            _deg(jf.get("sat_low")), _deg(jf.get("sat_high")), _deg(jf.get("rmse")), jf.get("r2"),
        ])
    return table(["joint", "model", "B (deg)", "C (deg)", "Ci (deg)", "omega (rad/s)", "period (s)",
                  "hold low (deg)", "hold high (deg)", "RMSE (deg)", "R²"], rows)


def cycles_html(fit: Mapping[str, Any]) -> str:
    """Per-cycle table and consistency (coefficient of variation) for each moving joint."""
    parts = []
    for joint in F.moving_joints(fit):
        cycles = fit["joints"][joint].get("cycles") or {}
        per = F.per_cycle(cycles)
        parts.append(f"<h3>{esc(joint)}</h3>")
        if per:
            keys = list(dict.fromkeys(k for r in per for k in r))
            rows = [[(math.degrees(r[k]) if k.endswith("_rad") and r.get(k) is not None else r.get(k))
                     for k in keys] for r in per]
            parts.append(table([k.replace("_rad", "_deg") for k in keys], rows))
        parts.append(kv_table(cycles, skip=("per_cycle", "table") + F.PER_CYCLE_KEYS))
    return "".join(parts) or "<p>no moving joint</p>"


def comparison_html(fit: Mapping[str, Any]) -> str:
    """Which model explains the demonstration best, and by how much."""
    parts = []
    for joint in F.moving_joints(fit):
        jf = fit["joints"][joint]
        rows = [[name, math.degrees(rmse), bic] for name, rmse, bic in F.comparison_rows(jf)]
        comp = jf.get("comparison") or {}
        best = comp.get("best") if isinstance(comp, Mapping) else None
        parts.append(f"<h3>{esc(joint)}</h3>" + table(["model", "RMSE (deg)", "BIC"], rows))
        if best is not None:
            parts.append(f"<p>Best (lowest BIC): <b>{esc(best)}</b>; the paper's model stays the one exported.</p>")
        if isinstance(comp, Mapping) and comp.get("explanation"):
            parts.append(f"<p>{esc(comp['explanation'])}</p>")
    return "".join(parts) or "<p>no comparison available</p>"


def cpm_html(fit: Mapping[str, Any]) -> str:
    """The fit in continuous-passive-motion terms (range of motion, speed, pauses, warm-up)."""
    parts = [f"<h3>{esc(j)}</h3>" + kv_table(fit["joints"][j].get("cpm")) for j in F.moving_joints(fit)]
    return "".join(parts) or "<p>no moving joint</p>"


def link_html(rec: Recording) -> str:
    """Link statistics and the list of gaps, as session.json records them."""
    meta = rec.meta
    stats = meta.get("link") or meta.get("link_stats") or meta.get("link_statistics")
    gaps = [g for g in (meta.get("gaps") or []) if isinstance(g, Mapping)]
    outages = [g for g in (meta.get("link_outages") or []) if isinstance(g, Mapping)]
    dt = np.diff(rec.t)
    derived = {"samples": int(rec.t.size), "duration_s": float(rec.t[-1] - rec.t[0]),
               "median_spacing_ms": float(np.median(dt) * 1e3), "largest_spacing_ms": float(dt.max() * 1e3)}
    out = "<h3>from the samples</h3>" + kv_table(derived) + "<h3>recorded by the capture</h3>" + kv_table(stats)
    if gaps:
        keys = list(dict.fromkeys(k for g in gaps for k in g))
        out += f"<h3>gaps ({len(gaps)})</h3>" + table(keys, [[g.get(k) for k in keys] for g in gaps[:200]])
    else:
        out += "<p>no gap recorded</p>"
    if outages:
        keys = list(dict.fromkeys(k for g in outages for k in g))
        out += f"<h3>link outages ({len(outages)})</h3>" + table(keys, [[g.get(k) for k in keys] for g in outages])
    return out


def export_html(export: Mapping[str, Any] | None) -> str:
    """The exported files and the limits the routine was checked against (degrees)."""
    if not export:
        return "<p class='fail'>nothing exported</p>"
    parts = []
    if export.get("error"):
        parts.append(f"<p class='fail'>{esc(export['error'])}</p>")
    files = export.get("files") or []
    if files:
        parts.append("<p>files: " + ", ".join(f"<code>{esc(Path(f).name)}</code>" for f in files) + "</p>")
    if export.get("prescription"):
        parts.append("<h3>prescription</h3>" + kv_table(export["prescription"]))
    changes = adjustments(export)
    if changes:
        parts.append("<h3>adjustments made to the fitted trajectory</h3><ul>"
                     + "".join(f"<li>{esc(c)}</li>" for c in changes) + "</ul>")
    if export.get("routine_summary"):
        parts.append("<h3>the exported routine (trajectory.json)</h3>" + kv_table(export["routine_summary"]))
    limits = export.get("limits") or {}
    rows = [[j, _deg(v[0]), _deg(v[1])] for j, v in limits.items() if v is not None]
    parts.append("<h3>comfort range checked</h3>" + table(["joint", "min (deg)", "max (deg)"], rows))
    if export.get("motion_limits"):
        parts.append("<h3>motion limits</h3>" + kv_table(export["motion_limits"]))
    if export.get("summary"):
        parts.append("<h3>checks on the table (as the firmware evaluates it)</h3>" + kv_table(export["summary"]))
    if export.get("thresholds"):
        parts.append("<h3>closed-loop thresholds</h3>" + kv_table(export["thresholds"]))
    return "".join(parts)


def verification_html(verification: Mapping[str, Any] | None) -> str:
    """Per-joint closed-loop results and the scenarios."""
    if not verification:
        return "<p class='fail'>not verified</p>"
    on = verification.get("verified_on")
    head = f"<p>Simulated on {esc(on)}; pass: <b>{fmt(verification.get('pass'))}</b>.</p>" if on else ""
    joints = verification.get("joints") or {}
    keys = list(dict.fromkeys(k for v in joints.values() if isinstance(v, Mapping) for k, x in v.items()
                              if x is None or isinstance(x, (int, float, bool, str))))
    out = head + table(["joint"] + keys, [[j] + [v.get(k) for k in keys] for j, v in joints.items()])
    scen = verification.get("scenarios")
    if scen:
        out += "<h3>scenarios</h3>" + kv_table(scen)
    return out


def body_html(fit: Mapping[str, Any], verification: Mapping[str, Any] | None) -> str:
    """Which body was simulated, where it came from, and the leg model built from it."""
    chosen = (verification or {}).get("body") or fit
    values = chosen.get("body") or {}
    source = chosen.get("body_source") or "not recorded"
    defaults = set(chosen.get("body_defaults") or ())
    out = f"<p>Body simulated: <b>{esc(source)}</b>.</p>"
    rows = [[k, v, "Table 1 (default)" if k in defaults else source] for k, v in values.items()]
    out += table(["field", "value (SI)", "from"], rows)
    patient = ((verification or {}).get("simulation") or {}).get("patient")
    if patient:
        out += "<h3>leg model simulated (body segment + exoskeleton link)</h3>" + kv_table(patient)
    limits = {j: v.get("torque_limit_nm") for j, v in ((verification or {}).get("joints") or {}).items()
              if isinstance(v, Mapping)}
    if limits:
        out += "<h3>actuator torque limits (N m)</h3>" + kv_table(limits)
    return out


def _figure_set(report: SessionReport) -> dict[str, Any]:
    limits = (report.export or {}).get("limits") or {}
    routine = (report.export or {}).get("routine") or {}
    sig = report.signals or {}
    figs = {
        "demonstration": F.demonstration_figure(report.rec, report.fit),
        "residuals": F.residuals_figure(report.rec, report.fit),
        "cycles": F.cycles_figure(report.fit),
        "comparison": F.comparison_figure(report.fit),
        "link": F.link_figure(report.rec),
        "routine": F.routine_figure(routine, limits, refused=not (report.export or {}).get("dir")),
        "tracking": F.tracking_figure(sig),
        "error": F.error_figure(sig, rms_deg={j: v.get("rms_deg") for j, v in
                                              ((report.verification or {}).get("joints") or {}).items()
                                              if isinstance(v, Mapping)}),
        "estimates": F.estimates_figure(sig),
    }
    return {k: v for k, v in figs.items() if v is not None}


def _img(name: str, png: bytes) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f"<figure><img alt='{esc(name)}' src='data:image/png;base64,{data}'></figure>"


#: The paper's model leaving more than this many times the noise floor is worth a warning.
FIT_WARN_RATIO = 3.0


def adjustments(export: Mapping[str, Any] | None) -> list[str]:
    """What the exporter changed in the fitted trajectory (``trajectory.json`` routine adjustments)."""
    routine = ((export or {}).get("routine_summary") or {}).get("routine") or {}
    return [str(a) for a in routine.get("adjustments") or []]


def warnings(report: SessionReport) -> list[str]:
    """Facts the clinician must see beside the verdict: changes made, and how far the fit is."""
    out = [f"the exported routine differs from the fit: {a}" for a in adjustments(report.export)]
    chosen = (getattr(report, "verification", None) or {}).get("body") or report.fit
    if str(chosen.get("body_source", "")).startswith("default"):
        out.append("the recording has no body: the verification simulated the paper's volunteer (Table 1: 38 kg, "
                   "1.60 m), which may not be this patient; give the patient's body with --body")
    elif chosen.get("body_defaults"):
        out.append("the body simulated takes Table 1 values for " + ", ".join(map(str, chosen["body_defaults"])))
    for joint, entry in (report.fit.get("joints") or {}).items():
        comparison = entry.get("comparison") if isinstance(entry, Mapping) else None
        ratio = (comparison or {}).get("paper_rmse_over_noise")
        if isinstance(ratio, (int, float)) and ratio > FIT_WARN_RATIO:
            rmse = _deg(entry.get("rmse"))
            out.append(f"{joint}: the paper's model leaves {fmt(rmse)} deg RMS, {ratio:.1f}x the noise floor: "
                       "the routine is the paper's regular summary of the demonstration, not a replay of it "
                       "(see the model comparison)")
    return out


#: The demonstration against the fit, side by side: (label, key of ``cpm`` and ``cpm.measured``).
SIDE_BY_SIDE = (("lowest angle (deg)", "rom_min_deg"), ("highest angle (deg)", "rom_max_deg"),
                ("range (deg)", "rom_span_deg"), ("one repetition every (s)", "period_s"),
                ("mean speed (deg/min)", "speed_deg_min"), ("held at the top (s)", "pause_high_s"),
                ("held at the bottom (s)", "pause_low_s"))


def side_by_side(fit: Mapping[str, Any]) -> str:
    """The recording and the paper's model fitted to it, per moving joint, in a clinician's terms."""
    rows = []
    for joint in F.moving_joints(fit):
        jf = fit["joints"][joint]
        cpm = jf.get("cpm") or {}
        measured = cpm.get("measured") or {}
        for label, key in SIDE_BY_SIDE:
            if key in cpm or key in measured:
                rows.append([joint, label, measured.get(key), cpm.get(key)])
        rows.append([joint, "how far the fit is from the recording (RMS, deg)", None, _deg(jf.get("rmse"))])
        if jf.get("verdict"):
            rows.append([joint, "the fitting stage's verdict", None, f"{jf['verdict']}: {jf.get('verdict_reason', '')}"])
    return table(["joint", "", "the recording", "the paper's model fitted to it"], rows) if rows else ""


def verdict_html(report: SessionReport, notes: Sequence[str] = ()) -> str:
    """The verdict: one sentence, its lines, what to note (``notes``), then for a refusal the
    recording beside the fit and every failed check."""
    verdict = "PASS" if report.passed else "FAIL"
    head = f"<p class='{verdict.lower()}'>{verdict}</p>"
    if report.headline and not report.passed:
        head += f"<p><b>{esc(report.headline)}</b></p>"
    reasons = "".join(f"<li>{esc(r)}</li>" for r in report.reasons) or "<li>every check passed</li>"
    out = f"{head}<ul>{reasons}</ul>"
    if notes:
        out += "<p><b>to note</b></p><ul class='notes'>" + "".join(f"<li>{esc(w)}</li>" for w in notes) + "</ul>"
    if not report.passed:
        if not report.described:
            out += ("<p>The paper's model repeats one smooth sine per joint, at one frequency for both joints, "
                    "with holds at the comfort limits. This demonstration is not such a motion, so no routine is "
                    "built from it and nothing is simulated. The recording and the model fitted to it:</p>")
        else:
            out += "<p>The recording and the paper's model fitted to it:</p>"
        out += side_by_side(report.fit) + "<p>(and Figure 7 below)</p>"
        details = [d for d in report.details if d not in report.reasons]
        if details:
            out += ("<h3>details: every check that failed</h3><ul>"
                    + "".join(f"<li>{esc(d)}</li>" for d in details) + "</ul>")
    return out


def render(report: SessionReport, pngs: Mapping[str, bytes]) -> str:
    """The HTML page of one session."""
    meta, fit = report.rec.meta, report.fit
    source = Path(report.rec.source)
    folder = source.parent.name if source.name == "samples.csv" else source.stem
    ident = {"session": meta.get("session_id") or fit.get("session_id") or folder, "patient": meta.get("patient_id"),
             "exercise": meta.get("exercise") or fit.get("exercise"),
             "start": meta.get("start_utc") or meta.get("start_time"),
             "synthetic": meta.get("synthetic"), "source": report.rec.source}
    fig = lambda name: _img(name, pngs[name]) if name in pngs else ""  # noqa: E731
    sections = [
        ("Verdict", verdict_html(report, warnings(report))),
        ("Session", kv_table(ident)),
        ("Patient simulated", body_html(fit, report.verification)),
        ("Demonstration and fitted trajectory (Figure 7)", fit_table(fit) + fig("demonstration")),
        ("Residuals", fig("residuals")),
        ("Repetitions and consistency", cycles_html(fit) + fig("cycles")),
        ("Model comparison", comparison_html(fit) + fig("comparison")),
        ("Summary in CPM terms", cpm_html(fit)),
        ("Link quality and gaps", link_html(report.rec) + fig("link")),
        ("Exported routine", export_html(report.export) + fig("routine")),
        ("Closed-loop verification (Figures 8 and 9)",
         verification_html(report.verification) + fig("tracking") + fig("error") + fig("estimates")),
    ]
    body = "".join(f"<h2>{esc(title)}</h2>{content}" for title, content in sections)
    title = esc(f"elltio report: {ident['session']}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}</title>"
            f"<style>{CSS}</style></head><body><h1>{title}</h1>{body}</body></html>\n")


def write_session_report(out_dir: str | Path, report: SessionReport) -> Path:
    """Write ``report.html`` and ``figures/<name>.png`` into ``out_dir``; return the HTML path."""
    out = Path(out_dir)
    pngs = {name: F.png_bytes(figure) for name, figure in _figure_set(report).items()}
    for name, png in pngs.items():
        atomic_write_bytes(out / "figures" / f"{name}.png", png)
    path = out / "report.html"
    atomic_write_text(path, render(report, pngs))
    return path


def write_index(path: str | Path, title: str, rows: list[dict[str, Any]], notes: Sequence[str] = ()) -> Path:
    """A summary page: one row per session with its verdict and a link to its report."""
    header = list(dict.fromkeys(k for r in rows for k in r if k != "report"))
    body = []
    for r in rows:
        cells = "".join(f"<td>{fmt(r.get(k))}</td>" for k in header)
        link = f"<td><a href='{esc(r['report'])}'>report</a></td>" if r.get("report") else "<td></td>"
        body.append(f"<tr>{cells}{link}</tr>")
    head = "".join(f"<th>{esc(h)}</th>" for h in header) + "<th></th>"
    note_html = "".join(f"<p>{esc(n)}</p>" for n in notes)
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{esc(title)}</title>"
            f"<style>{CSS}</style></head><body><h1>{esc(title)}</h1>{note_html}"
            f"<table><tr>{head}</tr>{''.join(body)}</table></body></html>\n")
    atomic_write_text(path, page)
    return Path(path)
