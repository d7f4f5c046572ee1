"""The per-session report: self-contained HTML that parses, every figure embedded and on disk."""

import base64
import json
from html.parser import HTMLParser

import numpy as np
import pytest

from elltio.capture.demonstration import generate
from elltio.capture.session import Recording, read_recording, write_session
from elltio.pipeline import figures as F
from elltio.pipeline.report import SessionReport, render, write_session_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DATA_URI = "data:image/png;base64,"


class Page(HTMLParser):
    """Collects the images, links and text of a page; fails on tags left open."""

    VOID = {"meta", "img", "br", "hr", "link", "input"}

    def __init__(self):
        super().__init__()
        self.images, self.links, self.text, self.stack = [], [], [], []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs.get("src", ""))
        if tag == "a":
            self.links.append(attrs.get("href", ""))
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes {self.stack[-1:]}"
        self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def parse(html_text: str) -> Page:
    page = Page()
    page.feed(html_text)
    page.close()
    assert page.stack == [], f"unclosed tags {page.stack}"
    return page


def embedded_pngs(page: Page) -> list[bytes]:
    pngs = [base64.b64decode(src[len(DATA_URI):]) for src in page.images if src.startswith(DATA_URI)]
    assert all(p.startswith(PNG_MAGIC) for p in pngs)
    return pngs


FAST_CLINIC = "[verification.scenarios.monte_carlo]\npatients = 2\n"
ALL_FIGURES = {"demonstration", "residuals", "cycles", "comparison", "link", "routine", "tracking", "error",
               "estimates"}


@pytest.fixture(scope="module")
def clinic_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clinic")
    (folder / "fast.toml").write_text(FAST_CLINIC)
    (folder / "tight.toml").write_text(FAST_CLINIC + "[verification]\nrms_max_deg = 1e-9\n")
    return folder


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    t, angles = generate("exercise1", duration_s=140.0, seed=1, preroll_s=3.0)
    meta = {"patient_id": "P-042", "session_id": "S-1", "exercise": "exercise1", "synthetic": True,
            "start_utc": "2026-01-05T10:00:00Z",
            "gaps": [{"t_s": 12.5, "samples_missing": 5, "note": "<script>alert(1)</script>"}]}
    return write_session(tmp_path_factory.mktemp("rep") / "s", Recording("x", t, angles), meta)


@pytest.fixture(scope="module")
def processed(session, tmp_path_factory, clinic_files):
    from elltio.pipeline.run import process_session

    return process_session(session, tmp_path_factory.mktemp("out") / "S1", config_file=clinic_files / "fast.toml",
                           prescription=(2, 2, 10.0))


def test_full_report_parses_and_embeds_every_figure_also_written_as_png(processed):
    page = parse(processed.report.read_text(encoding="utf-8"))
    pngs = embedded_pngs(page)
    files = sorted((processed.out_dir / "figures").glob("*.png"))
    names = {f.stem for f in files}
    assert names == ALL_FIGURES
    assert len(pngs) == len(files) == len(ALL_FIGURES)
    assert sorted(pngs) == sorted(f.read_bytes() for f in files)
    text = " ".join(page.text)
    for heading in ("Figure 7", "Residuals", "Repetitions", "Model comparison", "CPM", "Link quality",
                    "Exported routine", "Figures 8 and 9", "Verdict"):
        assert heading in text
    assert processed.passed, processed.reasons
    assert "PASS" in text and "FAIL" not in text
    assert "(deg)" in text
    assert "src='http" not in processed.report.read_text() and "<link" not in processed.report.read_text()


def test_report_escapes_every_text_from_the_data(processed):
    raw = processed.report.read_text(encoding="utf-8")
    assert "<script>" not in raw
    assert "&lt;script&gt;" in raw
    assert "S-1" in raw  # names cannot hold markup (the one name rule); free text is escaped


def test_outputs_beside_the_report(processed):
    fit = json.loads((processed.out_dir / "fit.json").read_text())
    assert fit["sessions"][0]["joints"]["knee"]["omega"] > 0
    verification = json.loads((processed.out_dir / "verification.json").read_text())
    assert verification["pass"] is processed.passed
    assert {p.name for p in (processed.out_dir / "export").iterdir()} >= {
        "trajectory.h", "trajectory.c", "trajectory.bin", "trajectory.json"}


def test_a_refused_export_still_reports_every_figure_and_why(session, tmp_path, clinic_files):
    from elltio.pipeline.run import process_session

    res = process_session(session, tmp_path / "tight", config_file=clinic_files / "tight.toml", prescription=(2, 1, 30.0))
    assert not res.passed and res.export_dir is None and not (tmp_path / "tight" / "export").exists()
    page = parse(res.report.read_text(encoding="utf-8"))
    text = " ".join(page.text)
    assert "FAIL" in text and "export refused, nothing written: the routine fails the safety gate" in text
    assert "closed loop: knee: RMS error" in text  # the verdict's line, and the recording beside the fit
    assert "the recording" in text and "one repetition every (s)" in text
    assert {f.stem for f in (tmp_path / "tight" / "figures").glob("*.png")} == ALL_FIGURES
    assert len(embedded_pngs(page)) == len(ALL_FIGURES)


def test_fitted_curve_follows_the_recording(session):
    from elltio.pipeline.run import fit_session

    rec = read_recording(session)
    fit = fit_session(rec)
    q = F.fitted_curve(rec, fit, "knee")
    ok = np.isfinite(q)
    assert ok.mean() > 0.9
    rms = float(np.sqrt(np.mean((q[ok] - rec.angles["knee"][ok]) ** 2)))
    assert rms == pytest.approx(fit["joints"]["knee"]["rmse"], rel=0.25)


def test_a_report_without_verification_says_fail_and_why(session, tmp_path):
    from elltio.pipeline.run import fit_session

    rec = read_recording(session)
    report = SessionReport(rec, fit_session(rec), passed=False, reasons=["closed loop not run <here>"])
    path = write_session_report(tmp_path, report)
    page = parse(path.read_text(encoding="utf-8"))
    text = " ".join(page.text)
    assert "FAIL" in text and "closed loop not run <here>" in text and "not verified" in text
    assert len(embedded_pngs(page)) == len(list((tmp_path / "figures").glob("*.png"))) == 5


def test_render_of_a_static_only_fit_has_no_trajectory_figures(session):
    rec = read_recording(session)
    fit = {"joints": {"hip": {"static": True, "mean": 0.01, "std": 0.001}}}
    page = parse(render(SessionReport(rec, fit), {}))
    assert page.images == []
    assert F.demonstration_figure(rec, fit) is None and F.cycles_figure(fit) is None


def test_the_verdict_notes_the_exporters_changes_and_a_distant_fit():
    from types import SimpleNamespace

    from elltio.pipeline.report import adjustments, warnings

    export = {"routine_summary": {"routine": {"adjustments": ["knee swings to 60.8 deg with no fitted hold: held"]}}}
    fit = {"joints": {"knee": {"rmse": 0.1, "comparison": {"paper_rmse_over_noise": 9.5}},
                      "ankle": {"rmse": 0.011, "comparison": {"paper_rmse_over_noise": 1.0}},
                      "hip": {"static": True}}}
    assert adjustments(export) == ["knee swings to 60.8 deg with no fitted hold: held"]
    notes = warnings(SimpleNamespace(export=export, fit=fit))
    assert len(notes) == 2 and "differs from the fit" in notes[0]
    assert notes[1].startswith("knee: the paper's model leaves 5.73 deg RMS, 9.5x the noise floor")
    assert warnings(SimpleNamespace(export=None, fit={})) == []
