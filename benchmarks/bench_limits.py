"""Hostile sizes: what each command does now, beside what the issue measured before.

Runs each case as a subprocess (the installed ``elltio``) and prints exit status, wall time
and peak memory of the child, beside the issue's baseline (measured on the code before the
limits; repeating it would take over 13 minutes and 9 GB)::

    .venv/bin/python benchmarks/bench_limits.py [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from elltio.fitting.model import PAPER_EXERCISES

#: The issue's measurements of the same cases before the limits.
BASELINE = {
    "export --repetitions 3000": "212 s, 4.2 GB, no output",
    "export --repetitions 100000000": "exit 70 (MemoryError, 4.48 TiB)",
    "export --repetitions 1160 (2 h, the limit)": "(not measured)",
    "fit of a 10 M-row CSV": "> 600 s, 4.7 GB, silent",
    "verify of JSON nested 200 000 levels": "exit 70 (RecursionError)",
}


def _fit_file(folder: Path) -> Path:
    ex = PAPER_EXERCISES["exercise2"]
    joints = {j: {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "t_shift": 0.0, "sat_low": p.sat_low,
                  "sat_high": p.sat_high, "form": "intended"} for j, p in ex.items() if j in ("knee", "ankle")}
    path = folder / "fit.json"
    path.write_text(json.dumps({"sessions": [{"session_id": "S01", "source": "none", "joints": joints}]}))
    return path


def _big_csv(folder: Path, rows: int = 10_000_000) -> Path:
    path = folder / "ten_million.csv"
    t = np.arange(rows) * 0.01
    with open(path, "w") as fh:
        fh.write("t_s,knee_rad\n")
        for k in range(0, rows, 1_000_000):
            part = t[k:k + 1_000_000]
            fh.write("".join(f"{a:.2f},{b:.4f}\n" for a, b in zip(part, 0.5 * np.sin(0.2 * part))))
    return path


def _run(args: list[str], folder: Path) -> tuple[int, float, float, str]:
    """(exit status, wall s, peak RSS MB, last stderr line) of ``elltio ARGS``."""
    err_path = folder / "stderr.txt"
    with open(err_path, "wb") as err:
        start = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "elltio", *args], stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)  # the child's own peak memory (Linux: KiB)
        wall = time.perf_counter() - start
    lines = err_path.read_text(errors="replace").strip().splitlines()
    return os.waitstatus_to_exitcode(status), wall, usage.ru_maxrss / 1024, (lines[-1] if lines else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--keep", type=Path, help="Work in this folder (kept) instead of a temporary one.")
    opts = parser.parse_args()
    folder = opts.keep or Path(tempfile.mkdtemp(prefix="elltio-limits-"))
    folder.mkdir(parents=True, exist_ok=True)
    fit = _fit_file(folder)
    deep = folder / "deep.json"
    deep.write_text("[" * 200_000 + "]" * 200_000)
    cases = {
        "export --repetitions 3000": ["export", str(fit), "--out", str(folder / "a"), "--repetitions", "3000"],
        "export --repetitions 100000000": ["export", str(fit), "--out", str(folder / "b"),
                                           "--repetitions", "100000000"],
        "export --repetitions 1160 (2 h, the limit)": ["export", str(fit), "--out", str(folder / "c"),
                                                       "--repetitions", "1160"],
        "fit of a 10 M-row CSV": ["fit", str(_big_csv(folder))],
        "verify of JSON nested 200 000 levels": ["verify", str(deep)],
    }
    print(f"{'case':44} {'baseline (the issue)':34} {'now: exit, wall, peak RSS'}")
    for name, args in cases.items():
        code, wall, rss, line = _run(args, folder)
        print(f"{name:44} {BASELINE[name]:34} exit {code}, {wall:6.1f} s, {rss:7.0f} MB")
        if line:
            print(f"{'':44} {'':34} {line[:160]}")


if __name__ == "__main__":
    main()
