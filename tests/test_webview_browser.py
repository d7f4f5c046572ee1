"""The live view in a real browser: headless Chromium watches a simulated capture through a real pty.

The page is read back from its DOM (the stick figure's geometry and data attributes)
and compared with what the capture wrote to ``samples.csv``; the page's own record
of when it showed each link state is compared with the simulator's packet times. A
screenshot of the page goes into the test run's output.
"""

import math
import threading
import time
from io import StringIO

import numpy as np
import pytest
from headless_chromium import Chromium

import elltio.capture.capture as capture_module
from elltio.capture.capture import capture_simulated
from elltio.capture.config import load_config
from elltio.capture.session import read_recording
from elltio.capture.simulator import BraceSimulator
from elltio.pipeline.run import fit_session
from elltio.pipeline.webreplay import fit_payload, replay, verdict_payload
from elltio.pipeline.webserver import ViewServer
from elltio.pipeline.webview import TeeView, make_view, session_title

LSB = 2 * math.pi / 512

READ = """(() => {
  const svg = document.getElementById('leg'), d = svg.dataset;
  const xy = (id) => ['x1', 'y1', 'x2', 'y2'].map((a) => parseFloat(document.getElementById(id).getAttribute(a)));
  return {state: document.body.dataset.state || null, samples: d.samples ? parseInt(d.samples) : null,
          rad: d.kneeRad === undefined ? null : [d.hipRad, d.kneeRad, d.ankleRad].map(parseFloat),
          shank: xy('shank'), foot: xy('foot'),
          deg: ['hip', 'knee', 'ankle'].map((j) => document.getElementById('deg-' + j).textContent)};
})()"""


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    chrome = Chromium(tmp_path_factory.mktemp("chromium-profile"))
    yield chrome
    chrome.close()


def _capture_in_thread(web, out, sim, **kw):
    result = {}

    def run():
        result["summary"] = capture_simulated(out, simulator=sim, live=TeeView(web, out=StringIO(), interactive=False),
                                              **kw)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, result


def _recorded_row(rows, reading, after):
    """The samples.csv row the page shows: the latest of the ``samples`` received, which is row
    ``samples - 1`` when every sample received is written; else the first row from ``after`` on
    whose three angles all match within one step (the page never goes back in time)."""
    k = reading["samples"] - 1
    shown = np.array(reading["rad"])
    if k < len(rows) and np.abs(rows[k, 1:] - shown).max() <= LSB / 2:
        return k
    match = np.flatnonzero(np.abs(rows[after:, 1:] - shown).max(axis=1) <= LSB / 2)
    assert match.size, f"the page shows angles that are in no row of samples.csv from row {after}: {shown}"
    return after + int(match[0])


def _drawn_angles(reading):
    """q1 and q2 back from the stick figure's lines (thigh horizontal, shank from the vertical)."""
    x1, y1, x2, y2 = reading["shank"]
    q1 = math.atan2(x2 - x1, y2 - y1)
    fx1, fy1, fx2, fy2 = reading["foot"]
    return q1, math.atan2(-(fy2 - fy1), fx2 - fx1) - q1


def test_page_shows_the_recorded_angles_within_one_step(browser, tmp_path):
    sim = BraceSimulator.from_exercise("exercise2", 6.0, seed=5, speed=4.0, baud=4 * 115200, preroll_s=2.5)
    web = make_view(load_config(), title=session_title("P0042", "exercise2"))
    readings, shot = [], None
    with ViewServer(web) as server:
        browser.navigate(server.url)
        thread, result = _capture_in_thread(web, tmp_path / "s", sim, exercise="exercise2", patient_id="P0042")
        while thread.is_alive():
            reading = browser.evaluate(READ)
            readings.append(reading)
            if shot is None and reading["state"] == "recording" and (reading["samples"] or 0) > 650:
                shot = browser.screenshot(tmp_path / "live-view.png")
            time.sleep(0.08)
        thread.join()
        browser.wait_for("document.body.dataset.state === 'ended'", 5)
    rec = read_recording(tmp_path / "s")
    rows = np.column_stack([rec.t, rec.angles["hip"], rec.angles["knee"], rec.angles["ankle"]])
    checked, last = 0, 0
    for reading in readings:
        if reading["state"] != "recording" or not reading["samples"] or reading["rad"] is None:
            continue
        k = _recorded_row(rows, reading, last)
        row, last = rows[k], k
        assert np.abs(np.array(reading["rad"]) - row[1:]).max() <= LSB
        q1, q2 = _drawn_angles(reading)
        assert abs(q1 - row[2]) <= LSB and abs(q2 - row[3]) <= LSB
        shown = [float(text.rstrip("°")) for text in reading["deg"]]
        assert np.abs(np.radians(shown) - row[1:]).max() <= LSB
        checked += 1
    assert checked >= 10, f"only {checked} readings while recording"
    assert result["summary"].samples == len(rows)
    assert shot is not None and shot.stat().st_size > 10_000
    print(f"screenshot of the live page: {shot}")


def _frame_times(sim, stop):
    """Wall-clock times at which the simulator sent a frame (polled every 2 ms)."""
    times, last = [], sim.sent["frames"]
    while not stop.is_set():
        now = sim.sent["frames"]
        if now != last:
            times.append(time.time())
            last = now
        time.sleep(0.002)
    return times


def test_no_data_within_half_a_second_of_an_outage_and_gone_when_the_link_returns(browser, tmp_path, monkeypatch):
    # The page is only as fresh as the capture's snapshots: without ``last_packet_s`` in them,
    # NO DATA comes from when the counts last changed, so the watcher must refresh at 20 Hz.
    monkeypatch.setattr(capture_module, "REFRESH_S", min(capture_module.REFRESH_S, 0.05))
    sim = BraceSimulator.from_exercise("exercise2", 5.0, seed=6, speed=1.0, baud=115200, preroll_s=2.2)
    web = make_view(load_config(), title="outage")
    stop, times = threading.Event(), []
    monitor = threading.Thread(target=lambda: times.extend(_frame_times(sim, stop)), daemon=True)
    with ViewServer(web) as server:
        browser.navigate(server.url)
        monitor.start()
        thread, _ = _capture_in_thread(web, tmp_path / "s", sim)
        browser.wait_for("document.body.dataset.state === 'recording'", 10)
        time.sleep(0.6)
        sim.options.faults.drop = 1.0  # the radio goes silent: every packet from now on is lost
        cut = time.time()
        time.sleep(1.5)
        sim.options.faults.drop = 0.0
        back = time.time()
        thread.join()
        stop.set()
        monitor.join()
        browser.wait_for("document.body.dataset.state === 'ended'", 5)
        states = browser.evaluate("window.elltio.states")
    states = [(ms / 1000.0, s) for ms, s in states]
    after = [(t, s) for t, s in states if t > cut - 0.3]
    assert [s for _, s in after] == ["no_data", "recording", "ended"], states
    last_packet = max(t for t in times if t < back)
    first_back = min(t for t in times if t >= back)
    assert last_packet <= cut + 0.05 and first_back < back + 0.2
    shown_no_data, shown_back = after[0][0], after[1][0]
    assert 0 < shown_no_data - last_packet <= 0.5, (shown_no_data - last_packet)
    assert 0 < shown_back - first_back <= 0.5, (shown_back - first_back)
    print(f"NO DATA shown {shown_no_data - last_packet:.3f} s after the last packet, "
          f"cleared {shown_back - first_back:.3f} s after the link returned")


def test_replay_with_the_fit_and_the_verdict(browser, tmp_path):
    from pathlib import Path

    session = Path(__file__).resolve().parent.parent / "data" / "examples" / "exercise2"
    rec = read_recording(session)
    web = make_view(load_config(), title="replay", mode="replay", speed=200.0)
    with ViewServer(web) as server:
        browser.navigate(server.url)
        shown = replay(web, rec, speed=200.0)
        web.close("replayed")
        final = browser.wait_for(f"(() => {{ const r = {READ}; return r.state === 'ended' && r; }})()", 5)
        fit = fit_session(rec)
        web.stage("fit", fit_payload(rec, fit))
        web.stage("verdict", verdict_payload(False, ["knee: a test reason"], {"joints": {"knee": {"rms_deg": 0.25}}}))
        browser.wait_for("document.getElementById('verdict').dataset.verdict === 'fail'", 5)
        drawn = browser.evaluate("[...document.querySelectorAll('#fit canvas')].map((c) => c.id)")
        reasons = browser.evaluate("document.getElementById('reasons').textContent")
        browser.screenshot(tmp_path / "replay-fit.png")
    assert shown == rec.t.size == final["samples"]
    last = [rec.angles[j][-1] for j in ("hip", "knee", "ankle")]
    assert np.abs(np.array(final["rad"]) - last).max() <= LSB
    assert drawn == ["fit-knee", "fit-ankle"] and "a test reason" in reasons
    print(f"screenshot of the replay with its fit: {tmp_path / 'replay-fit.png'}")
