"""End-to-end capture through a pseudo-terminal at 115200 baud: loss at the line rate, and CPU.

The brace simulator runs in a child process (so that its CPU is not counted),
writes to a real pty paced by the baud rate (10 bits a byte), and reports what
it sent. This process captures through pyserial, either with our capture
(reader thread + decoder + writer thread + session files) or with
python-xbee's threaded reader (``xbee.ZigBee(ser, callback=..., escaped=True)``,
the baseline the issue names), and measures:

1. line rate: the simulator unpaced by brace time (speed 1e6), one sample per
   ``0x90`` frame, so frames leave as fast as 115200 baud allows; frames
   received against frames sent, clean and with 2 % truncated frames;
2. CPU: 100 Hz x 3 joints in real time (speed 1, 5 samples a frame), CPU time
   of this whole process (``resource.getrusage``) over wall time.

Run: ``.venv/bin/python benchmarks/bench_capture.py [--seconds 25]``
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SIM = r"""
import json, sys
from elltio.capture.simulator import BraceSimulator, Faults
opts = json.loads(sys.argv[1])
faults = Faults(**opts.pop("faults"))
sim = BraceSimulator.from_exercise("exercise2", opts.pop("duration"), faults=faults, **opts)
print(sim.port, flush=True)
sys.stdin.readline()               # the capture has opened the port
t = __import__("time").monotonic()
sim.start(); sim.join()
wall = __import__("time").monotonic() - t
print(json.dumps({"sent": sim.sent, "injected": sim.injected, "wall": wall, "samples": len(sim.counts)}), flush=True)
sys.stdin.readline()
sim.stop()
"""


class Child:
    """The simulator in a child process."""

    def __init__(self, **opts):
        self.proc = subprocess.Popen(
            [sys.executable, "-c", SIM, json.dumps(opts)], cwd=ROOT, text=True,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        )
        self.port = self.proc.stdout.readline().strip()
        self.report = None
        self.done = threading.Event()

    def go(self):
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()
        threading.Thread(target=self._wait, daemon=True).start()

    def _wait(self):
        self.report = json.loads(self.proc.stdout.readline())
        self.done.set()

    def close(self):
        try:
            self.proc.stdin.write("bye\n")
            self.proc.stdin.close()
        except OSError:
            pass
        self.proc.wait(10)


def cpu_now() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run_ours(child: Child, tmp: Path) -> dict:
    from elltio.capture.capture import capture_session

    done_at = []

    def stop():
        if child.done.is_set() and not done_at:
            done_at.append(time.monotonic())
        return bool(done_at) and time.monotonic() - done_at[0] > 0.5  # let the last bytes drain

    c0, t0 = cpu_now(), time.monotonic()
    summary = capture_session(child.port, tmp / "s", live=False, on_started=child.go, stop=stop)
    wall, cpu = time.monotonic() - t0, cpu_now() - c0
    meta = json.loads((tmp / "s" / "session.json").read_text())
    frames = meta["link_stats"]["decoder"]["rx_frames"]
    return {"frames": frames, "samples": summary.samples, "cpu": cpu, "wall": wall}


def run_python_xbee(child: Child, tmp: Path) -> dict:
    import serial
    from xbee import ZigBee

    got = {"frames": 0}

    def on_frame(frame):
        if frame.get("id") == "rx":
            got["frames"] += 1

    ser = serial.Serial(child.port, 115200, timeout=0.1)
    c0, t0 = cpu_now(), time.monotonic()
    xb = ZigBee(ser, callback=on_frame, escaped=True, error_callback=lambda e: None)
    child.go()
    child.done.wait()
    time.sleep(0.5)
    wall, cpu = time.monotonic() - t0, cpu_now() - c0
    halted = threading.Thread(target=xb.halt, daemon=True)
    halted.start()
    halted.join(2.0)  # its halt() can hang after a corrupt length (the finding)
    ser.close()
    return {"frames": got["frames"], "samples": None, "cpu": cpu, "wall": wall}


def one(kind: str, tmp: Path, **opts) -> dict:
    child = Child(**opts)
    try:
        res = (run_ours if kind == "ours" else run_python_xbee)(child, tmp)
        child.done.wait(30)
    finally:
        child.close()
    rep = child.report
    res["sent_frames"] = rep["sent"]["frames"] - rep["injected"]["truncated_frames"] - rep["injected"]["corrupted_frames"]
    res["sim_wall"] = rep["wall"]
    res["sent_bytes"] = rep["sent"]["bytes"]
    return res


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=25.0, help="length of the real-time CPU run")
    parser.add_argument("--line-frames", type=int, default=3000, help="frames of each line-rate run")
    args = parser.parse_args()
    line = dict(speed=1e6, baud=115200, samples_per_packet=1, preroll_s=2.5, seed=1)
    line_dur = args.line_frames / 100.0 - 2.5
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for name, faults in (("clean", {}), ("2% truncated", {"truncate": 0.02})):
            for kind in ("ours", "python-xbee"):
                tmp = Path(d) / f"{kind}-{len(rows)}"
                tmp.mkdir()
                r = one(kind, tmp, duration=line_dur, faults=faults, **line)
                rows.append((f"line rate, {name}", kind, r))
        for kind in ("ours", "python-xbee"):
            tmp = Path(d) / f"{kind}-fast"
            tmp.mkdir()
            r = one(kind, tmp, duration=args.line_frames / 100.0 - 2.5, faults={}, **{**line, "baud": 0})
            rows.append(("unpaced (beyond the line)", kind, r))
        for kind in ("ours", "python-xbee"):
            tmp = Path(d) / f"{kind}-cpu"
            tmp.mkdir()
            r = one(kind, tmp, duration=args.seconds - 3.0, faults={}, speed=1.0, baud=115200, seed=2)
            rows.append(("100 Hz x 3 real time", kind, r))
    print(f"{'run':26} {'reader':12} {'good sent':>9} {'received':>9} {'lost':>6} {'frames/s':>9} {'line use':>8} {'CPU %':>7}")
    for name, kind, r in rows:
        rate = r["sent_frames"] / r["sim_wall"]
        use = r["sent_bytes"] * 10 / 115200 / r["sim_wall"]
        cpu = 100 * r["cpu"] / r["wall"]
        print(f"{name:26} {kind:12} {r['sent_frames']:9d} {r['frames']:9d} {r['sent_frames'] - r['frames']:6d} "
              f"{rate:9.1f} {100 * use:7.0f}% {cpu:6.2f}%")
    ours = [r for name, kind, r in rows if kind == "ours"]
    lost = sum(r["sent_frames"] - r["frames"] for r in ours)
    cpu_rt = [100 * r["cpu"] / r["wall"] for name, kind, r in rows if kind == "ours" and name.startswith("100 Hz")][0]
    print(f"targets: no loss at the line rate -> ours lost {lost} frame(s) in all runs: {'MET' if lost == 0 else 'NOT MET'}; "
          f"<= 5 % of one core at 100 Hz x 3 -> {cpu_rt:.2f} %: {'MET' if cpu_rt <= 5 else 'NOT MET'}")
    print("line use: bytes sent x 10 bits / 115200 baud / time; a 1-sample 0x90 frame is 41+ bytes, so the")
    print("line carries at most ~280 such frames/s at 10 bits a byte. 'unpaced': no baud pacing, as fast as the pty goes.")
    print("CPU %: CPU time of the whole capturing process (all its threads) over wall time, one core = 100 %.")
    print("ours also writes the session (samples.csv, raw.bin, session.json, fsync every 0.5 s).")


if __name__ == "__main__":
    main()
