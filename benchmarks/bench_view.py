"""Latency of the live web view: from a packet's arrival on the serial port to the page showing it.

A brace simulator streams 100 Hz x 3 joints in real time (5 samples a packet, 115200
baud) through a real pty; the capture records it through pyserial and feeds the web
view (:class:`elltio.pipeline.webview.TeeView`); headless Chromium shows the page.
The simulator stamps the wall-clock time at which each packet's bytes go onto the
port; the page records, for every frame it draws, the wall-clock time and the sample
count it shows (``window.elltio.renders``). A packet's latency is the time from its
bytes on the port to the first drawn frame that includes its last sample (the
browser's clock is matched to this process's with a DevTools round trip).

The page can only be as fresh as the capture's snapshots: the capture's watcher
(``elltio.capture.capture.REFRESH_S``) hands one to the view every REFRESH_S seconds.
The table shows the watcher as shipped, at 10 Hz and at 20 Hz side by side, against the
issue's figure (99th percentile under 200 ms, updates at 10 Hz or more).

Run: ``.venv/bin/python benchmarks/bench_view.py [--seconds 15]`` (needs Debian's chromium).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import threading
import time
from io import StringIO
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from headless_chromium import Chromium  # noqa: E402

import elltio.capture.capture as capture_module  # noqa: E402
from elltio.capture.capture import capture_simulated  # noqa: E402
from elltio.capture.config import load_config  # noqa: E402
from elltio.capture.simulator import BraceSimulator  # noqa: E402
from elltio.pipeline.webserver import ViewServer  # noqa: E402
from elltio.pipeline.webview import TeeView, make_view  # noqa: E402

LSB = 2 * math.pi / 512
PREROLL_S = 2.5


class StampedSimulator(BraceSimulator):
    """The simulator, noting when each packet's bytes go onto the port (and how many samples so far)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.stamps: list[tuple[float, int]] = []

    def _packet_bytes(self, pkt):  # noqa: ANN001, ANN202 - the parent's signature
        out = super()._packet_bytes(pkt)
        self.stamps.append((time.time(), pkt.first + pkt.n))  # written in the same loop turn
        return out


def _demonstration(seconds: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """100 Hz; the hip counts samples (one encoder step each, modulo 200): the angle names the sample."""
    t = np.arange(int(seconds * 100)) * 0.01
    i = np.arange(t.size)
    knee = 0.5 * (1 - np.cos(2 * np.pi * t / 6.0))
    return t, {"hip": (i % 200) * LSB, "knee": knee, "ankle": -0.1 * np.sin(2 * np.pi * t / 6.0)}


def _clock_offset(browser: Chromium) -> float:
    """Browser wall clock minus this process's (s), from the tightest of a few round trips."""
    best = None
    for _ in range(10):
        t0 = time.time()
        b = browser.evaluate("performance.timeOrigin + performance.now()") / 1000.0
        t1 = time.time()
        if best is None or t1 - t0 < best[0]:
            best = (t1 - t0, b - (t0 + t1) / 2)
    return best[1]


def one_run(browser: Chromium, refresh_s: float, seconds: float) -> dict[str, float]:
    """Capture ``seconds`` of motion with the watcher at ``refresh_s``; latency figures."""
    capture_module.REFRESH_S = refresh_s
    t, angles = _demonstration(seconds)
    sim = StampedSimulator(t, angles, speed=1.0, baud=115200, preroll_s=PREROLL_S, seed=3)
    n_pre = int(round(PREROLL_S / 0.01))
    web = make_view(load_config(), title="latency benchmark")
    with tempfile.TemporaryDirectory() as tmp, ViewServer(web) as server:
        browser.navigate(server.url)
        offset = _clock_offset(browser)
        thread = threading.Thread(target=capture_simulated, args=(Path(tmp) / "s",),
                                  kwargs={"simulator": sim, "live": TeeView(web, out=StringIO(), interactive=False)})
        thread.start()
        thread.join()
        browser.wait_for("document.body.dataset.state === 'ended'", 10)
        renders = browser.evaluate("window.elltio.renders")
    shown = np.array([(ms / 1000.0 - offset, n if n is not None else -1, hip if hip is not None else np.nan)
                      for ms, n, hip, state in renders if state == "recording"])
    # consistency: the hip angle names the sample the count says is the latest
    moving = shown[shown[:, 1] > n_pre]  # (the still pre-roll holds the hip at 0)
    consistent = float(np.mean(np.rint(moving[:, 2] / LSB) % 200 == (moving[:, 1] - 1 - n_pre) % 200))
    lat = []
    first_rec = shown[0, 1]
    for stamp, count in sim.stamps:
        if count <= first_rec:
            continue
        k = np.searchsorted(shown[:, 1], count)  # first frame showing this packet's last sample
        if k < len(shown) and shown[k, 0] >= stamp - 0.05:
            lat.append(shown[k, 0] - stamp)
    lat_ms = np.array(lat) * 1000.0
    span = shown[-1, 0] - shown[0, 0]
    changes = np.count_nonzero(np.diff(shown[:, 1]) > 0)
    return {"packets": len(lat), "p50": float(np.percentile(lat_ms, 50)), "p99": float(np.percentile(lat_ms, 99)),
            "max": float(lat_ms.max()), "frames_per_s": len(shown) / span, "new_data_per_s": changes / span,
            "consistent": consistent}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="seconds of motion per run")
    args = parser.parse_args()
    shipped = capture_module.REFRESH_S
    with tempfile.TemporaryDirectory() as profile:
        browser = Chromium(Path(profile))
        try:
            rows = [(f"watcher as shipped (REFRESH_S {shipped:g} s)", one_run(browser, shipped, args.seconds))]
            rows += [(f"watcher at {1 / r:g} Hz (REFRESH_S {r:g} s)", one_run(browser, r, args.seconds))
                     for r in (0.1, 0.05) if r != shipped]
        finally:
            browser.close()
            capture_module.REFRESH_S = shipped
    print("Live view latency: packet bytes on the serial port -> headless Chromium draws them "
          f"({args.seconds:g} s at 100 Hz, 5 samples a packet, 115200 baud)")
    head = f"{'configuration':42s} {'packets':>7s} {'p50 ms':>7s} {'p99 ms':>7s} {'max ms':>7s} " \
           f"{'frames/s':>8s} {'new data/s':>10s} {'hip=count':>9s}  {'p99 < 200 ms':>12s} {'new data >= 10/s':>16s}"
    print(head)
    print("-" * len(head))
    for name, r in rows:
        fast, often = r["p99"] < 200.0, r["new_data_per_s"] >= 10.0
        print(f"{name:42s} {r['packets']:7d} {r['p50']:7.1f} {r['p99']:7.1f} {r['max']:7.1f} "
              f"{r['frames_per_s']:8.1f} {r['new_data_per_s']:10.1f} {r['consistent']:9.0%}  "
              f"{'meets' if fast else 'MISSES':>12s} {'meets' if often else 'MISSES':>16s}")
    print("frames/s: frames the page drew (it redraws the link state at 20 Hz); new data/s: frames with "
          "new samples; hip=count: the drawn hip angle names the sample the count says (a check)")


if __name__ == "__main__":
    main()
