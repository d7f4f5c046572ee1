"""The live web view without a browser: who may read it, its event stream, its link state, and the
capture never waiting for it (stalled clients at the line rate, every sample on disk)."""

import http.client
import json
import math
import socket
import subprocess
import sys
import threading
import time
from io import StringIO
from pathlib import Path

import pytest
from typer.testing import CliRunner

import elltio.capture.capture as capture_module
from elltio.capture.capture import capture_simulated
from elltio.capture.config import load_config
from elltio.capture.session import read_recording
from elltio.capture.simulator import BraceSimulator
from elltio.pipeline.cli import app
from elltio.pipeline.webserver import ViewServer
from elltio.pipeline.webview import NO_DATA_S, TeeView, WebView, link_state, make_view

ROOT = Path(__file__).resolve().parent.parent


def _get(server, path, host=None):
    port = int(server.url.split(":")[2].split("/")[0])
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    conn.request("GET", path, headers={"Host": host or f"127.0.0.1:{port}"})
    resp = conn.getresponse()
    return resp.status, resp.read(), dict(resp.getheaders())


def _token(server):
    return server.url.split("token=")[1]


def test_loopback_only_and_the_token_is_required():
    with ViewServer(WebView()) as server:
        assert server.url.startswith("http://127.0.0.1:")
        token = _token(server)
        assert len(token) >= 32
        assert _get(server, "/")[0] == 403
        assert _get(server, "/?token=wrong")[0] == 403
        assert _get(server, "/state?token=" + token[:-1])[0] == 403
        assert _get(server, f"/?token={token}", host="evil.example:80")[0] == 403  # DNS rebinding
        status, body, headers = _get(server, f"/?token={token}")
        assert status == 200 and b"<svg" in body
        csp = headers["Content-Security-Policy"]
        assert "default-src 'none'" in csp and "connect-src 'self'" in csp
        assert b"http://" not in body and b"https://" not in body  # nothing fetched from elsewhere
        assert _get(server, f"/nope?token={token}")[0] == 404


def test_event_stream_sends_the_config_then_the_state():
    web = make_view(load_config(), title="patient P1")
    web.update({"elapsed_s": 1.0, "samples": 10, "frames": 2, "lost_samples": 0, "bad_frames": 0,
                "angles_rad": [0.0, 0.5, -0.1]})
    with ViewServer(web) as server:
        port = int(server.url.split(":")[2].split("/")[0])
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        conn.request("GET", f"/events?token={_token(server)}")
        resp = conn.getresponse()
        assert resp.status == 200 and resp.getheader("Content-Type") == "text/event-stream"
        events = []
        while len(events) < 2:
            line = resp.fp.readline().decode()
            if line.startswith("data: "):
                events.append(json.loads(line[6:]))
        conn.close()
    config, state = events
    assert config["comfort"]["knee"] == pytest.approx([0.0, math.radians(60.0)])
    assert config["lsb"]["knee"] == pytest.approx(2 * math.pi / 512)
    assert state["angles_rad"] == [0.0, 0.5, -0.1] and state["points"] == [[1.0, 0.0, 0.5, -0.1]]
    assert state["reset"] is True


def _snap(samples, angles=(0.0, 0.1, 0.0), **extra):
    return {"elapsed_s": samples / 100.0, "samples": samples, "frames": samples // 5, "lost_samples": 0,
            "bad_frames": 0, "angles_rad": list(angles) if angles is not None else None, **extra}


def test_link_state_from_the_last_packet_when_the_snapshot_gives_it():
    assert link_state(_snap(50, last_packet_s=10.0), 10.1, None, None, False)["state"] == "recording"
    late = link_state(_snap(50, last_packet_s=10.0), 10.0 + NO_DATA_S + 0.01, None, None, False)
    assert late["state"] == "no_data" and late["since_packet_s"] == pytest.approx(NO_DATA_S + 0.01)
    assert link_state(_snap(50, last_packet_s=None), 1.0, None, None, False)["state"] == "no_data"
    # the snapshot's own state is shown while packets come; a stale "no_data" is cleared by a fresh packet
    assert link_state(_snap(50, state="recalibrating", last_packet_s=5.0), 5.1, None, None, False)["state"] == "recalibrating"
    assert link_state(_snap(50, state="no_data", last_packet_s=5.0), 5.05, None, None, False)["state"] == "recording"
    assert link_state(_snap(50), 5.0, 4.0, 0.25, True)["state"] == "ended"


def test_without_last_packet_no_data_comes_from_when_the_counts_last_changed():
    clock = [100.0]
    web = WebView(clock=lambda: clock[0])
    assert web.message()[0]["state"] == "no_data"  # nothing received yet
    web.update(_snap(10, angles=None), 100.0)
    assert web.message()[0]["state"] == "calibrating"
    for k in range(1, 5):
        web.update(_snap(10 + 25 * k), 100.0 + 0.25 * k)
    clock[0] = 101.2
    msg = web.message()[0]
    assert msg["state"] == "recording" and msg["samples_per_s"] == pytest.approx(100.0)
    web.update(_snap(110), 101.25)  # the counts stop changing: the link is silent since 101.0
    clock[0] = 101.0 + NO_DATA_S + 0.25 + 0.01
    msg = web.message()[0]
    assert msg["state"] == "no_data" and msg["no_data_basis"] == "sample_count"
    assert msg["loss_pct_session"] == 0.0 and msg["loss_pct_10s"] == 0.0


def test_bounded_ring_and_cursor():
    web = WebView()
    for k in range(20_000):
        web.update(_snap(k + 1), float(k))
    msg, cursor = web.message()
    assert len(msg["points"]) <= 12_000 and cursor == 20_000
    web.update(_snap(20_001), 20_000.0)
    msg2, _ = web.message(cursor)
    assert len(msg2["points"]) == 1 and msg2["reset"] is False


def test_a_bad_snapshot_never_raises_into_the_capture():
    web = WebView()
    web.update({"samples": "many", "angles_rad": 3})
    assert web.errors == 1 and "ValueError" in web.last_error


def _stall(server, n):
    """Open ``n`` event streams that never read (a frozen browser tab), with tiny receive buffers."""
    port = int(server.url.split(":")[2].split("/")[0])
    socks = []
    for _ in range(n):
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
        s.connect(("127.0.0.1", port))
        s.sendall(f"GET /events?token={_token(server)} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode())
        socks.append(s)
    return socks


def test_stalled_clients_at_the_line_rate_cost_the_recording_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(capture_module, "REFRESH_S", 0.02)  # many snapshots: the streams fill fast
    sim = BraceSimulator.from_exercise("exercise1", 10.0, seed=8, speed=1e6, baud=115200,
                                       samples_per_packet=1, preroll_s=2.5)
    web = make_view(load_config())
    # 30 s of samples already in the plots: each new stream starts with about 1 MB, more than
    # the loopback's socket buffers hold, so a stream that is not read blocks at once
    web.update({"samples": 0, "recent_samples": [[k * 0.0025, 0.1, 0.2, -0.1] for k in range(12_000)]}, 0.0)
    with ViewServer(web) as server:
        socks = _stall(server, 4)
        summary = capture_simulated(tmp_path / "s", simulator=sim,
                                    live=TeeView(web, out=StringIO(), interactive=False))
        written = server.messages_written()
        for s in socks:
            s.close()
    rec = read_recording(tmp_path / "s")
    assert sim.lost_samples == 0
    assert summary.samples == rec.t.size == sim.sent["samples"] == len(sim.counts)
    assert summary.samples_lost == 0 and summary.bad_frames == 0
    assert len(written) == 4 and web.version > 100
    # each stalled stream is stuck in its first message, while the view went on
    assert written == [0, 0, 0, 0], (written, web.version)


def test_the_capture_does_not_import_the_view():
    code = ("import sys, elltio.capture.capture, elltio.capture.recorder, elltio.capture.link; "
            "print([m for m in sys.modules if m.startswith('elltio.pipeline')])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr


def test_cli_capture_view_prints_the_url_and_view_refuses_bad_input(tmp_path, monkeypatch):
    monkeypatch.setenv("BROWSER", "true")  # the default browser is a no-op here
    runner = CliRunner()
    res = runner.invoke(app, ["capture", "--simulate", "--exercise", "exercise2", "--speed", "20",
                              "--duration", "2", "--view", "--out", str(tmp_path / "s")])
    assert res.exit_code == 0, res.output
    assert "live view: http://127.0.0.1:" in res.output and "token=" in res.output
    assert (tmp_path / "s" / "samples.csv").exists()
    bad = runner.invoke(app, ["view", str(tmp_path / "s"), "--speed", "0"])
    assert bad.exit_code == 2 and "--speed" in bad.output
    missing = runner.invoke(app, ["view", str(tmp_path / "nothing"), "--exit"])
    assert missing.exit_code == 2
    res = runner.invoke(app, ["run", "--session", str(tmp_path / "s"), "--view"])
    assert res.exit_code == 2 and "--view" in res.output


def test_elltio_view_replays_a_session_and_exits(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "elltio", "view", str(ROOT / "data" / "examples" / "exercise2"),
                           "--speed", "400", "--exit"], capture_output=True, text=True, timeout=120,
                          env={"BROWSER": "true", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert "live view: http://127.0.0.1:" in proc.stdout and "replayed 10" in proc.stdout


def test_elltio_view_replays_the_left_leg_of_an_opensim_file():
    squats = ROOT / "data" / "real" / "opencap_squats.mot"
    proc = subprocess.run([sys.executable, "-m", "elltio", "view", str(squats), "--side", "l", "--speed", "400",
                           "--exit"], capture_output=True, text=True, timeout=120,
                          env={"BROWSER": "true", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert f"replayed {len(read_recording(squats, side='l').t)} samples" in proc.stdout


def test_run_port_with_a_view_shows_the_fit_then_the_verdict(tmp_path):
    from elltio.pipeline.run import run_port

    sim = BraceSimulator.from_exercise("exercise2", 30.0, seed=9, speed=20.0, baud=20 * 115200)
    web = make_view(load_config())
    order = []
    stage = web.stage
    web.stage = lambda name, payload: (order.append(name), stage(name, payload))
    sim.start_when_opened(timeout=30)
    try:
        res = run_port(sim.port, tmp_path / "run", duration_s=3.0, view=web,
                       capture_options={"live": TeeView(web, out=StringIO(), interactive=False)})
    finally:
        sim.stop()
    stages = web.stages()
    assert order.index("fit") < order.index("verdict")
    assert sorted(stages["fit"]["joints"]) == ["ankle", "knee"]
    fit = stages["fit"]["joints"]["knee"]
    assert len(fit["t"]) == len(fit["recorded"]) == len(fit["fitted"]) > 100
    assert stages["verdict"]["passed"] == res.passed
    assert web.message()[0]["state"] == "ended" and web.message()[0]["samples"] > 1000


def test_tee_forwards_with_or_without_the_watchers_clock():
    web = WebView()
    tee = TeeView(web, out=StringIO(), interactive=False)
    tee.update(_snap(5))
    tee.update(_snap(10), time.monotonic())
    out = StringIO()
    TeeView(web, out=out, interactive=False).close("session: done")
    msg = web.message()[0]
    assert msg["samples"] == 10 and msg["summary"] == "session: done" and "session: done" in out.getvalue()


def test_a_browser_behind_the_ring_starts_afresh():
    web = WebView()
    web.update(_snap(1), 0.0)
    _, cursor = web.message()
    for k in range(2, 13_000):
        web.update(_snap(k), float(k))
    msg, _ = web.message(cursor)
    assert msg["reset"] is True and len(msg["points"]) == 12_000
