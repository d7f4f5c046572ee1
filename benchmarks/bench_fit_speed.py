"""Speed of fit_joint against a plain lmfit fit of the same model, and batch throughput.

A session is the paper's exercise 1 as the brace records it: 500 s at 100 Hz
(50 000 samples), hip static (0.3 rad + noise), knee and ankle moving
(elltio.fitting.model.PAPER_EXERCISES, held at 60 deg / 2 deg), white noise
sigma = 0.01 rad, quantised to 2 pi / 512 rad.

* ``ours``: ``fit_joint`` on each joint (spectral start, 1-D omega search,
  start values, Gauss-Newton on numba-fused normal equations to MINPACK's
  gradient test or a step below 1 % of each standard error, lmfit's
  ``least_squares`` only as the last resort; standard errors from the same
  normal equations); the static hip is refused in its first check ("joint does
  not move") and counted in the session's time. Only the fitter: the session
  fit of the product (elltio.fitting.session_fit) adds cycles, model comparison and
  the CPM terms on top.
* ``plain lmfit``: ``lmfit.minimize(method="leastsq")`` with finite-difference
  derivatives on the same hard-clipped model (elltio.fitting.model.clipped), from the
  same FFT start (elltio.fitting.spectral.spectral_peak: omega, amplitude, phase,
  offset; Ci from the first sample; and the hold levels fit_joint finds, so
  that both fit the same model). The hip is skipped for it (no cost).

Times are wall clock and thread CPU time per session (best and median of
``--sessions`` sessions; on a shared machine CPU time is the steadier one).
Cold start: numba's JIT compiles the fitter's kernels on the first call of a
process; with ``cache=True`` later processes load them from disk. Both are timed
in fresh interpreters (an empty ``NUMBA_CACHE_DIR``, then the project's cache).

Then a batch of ``--batch`` sessions on ``--workers`` processes
(ProcessPoolExecutor over fit_joint, BLAS limited to one thread per worker via
elltio.fitting.batch.limit_blas_threads when that module exists), in sessions/s.

First and foremost, the whole command: ``elltio fit --json --workers 1`` on 8 and on 24
session files (bare CSVs of the sessions above, written once), each run in a fresh process;
the cost per session is the slope ``(T(24) - T(8)) / 16`` (start-up and imports cancel),
wall clock and CPU time (the children's rusage), the median over ``--repeats`` paired runs
(8 then 24 sessions, back to back; the slope of the best runs beside it). It includes
reading the CSVs, the fundamental check, the fit, the cycles, the model comparison, the
verdict and the JSON. Beside it, in the same run, the plain lmfit fit of the same model from
the FFT start on the moving joints of the same sessions (per session, median).

Run: ``python benchmarks/bench_fit_speed.py [--repeats 7] [--sessions 10] [--batch 500] [--workers 2] [--command-only]``
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import lmfit  # noqa: E402
import numpy as np  # noqa: E402

from elltio.fitting.errors import InputError  # noqa: E402
from elltio.fitting.fit import fit_joint  # noqa: E402
from elltio.fitting.model import PAPER_EXERCISES, TrajectoryParams, clipped  # noqa: E402
from elltio.fitting.spectral import spectral_peak  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SIGMA = 0.01
LSB = 2 * np.pi / 512
T = np.arange(0.0, 500.0, 0.01)
MOVING = ("knee", "ankle")


def session(seed: int) -> dict[str, np.ndarray]:
    """One synthetic exercise-1 session: joint -> angles (rad) on :data:`T`."""
    rng = np.random.default_rng(seed)
    out = {"hip": np.full(T.size, 0.3)}
    for j in MOVING:
        out[j] = clipped(T, PAPER_EXERCISES["exercise1"][j])
    return {j: np.round((q + rng.normal(0.0, SIGMA, T.size)) / LSB) * LSB for j, q in out.items()}


def fit_session_ours(angles: dict[str, np.ndarray]) -> dict[str, object]:
    """fit_joint on every joint; a static one is reported as such."""
    out: dict[str, object] = {}
    for j, q in angles.items():
        try:
            out[j] = fit_joint(T, q, joint=j)
        except InputError as exc:
            out[j] = str(exc)
    return out


def _plain_residual(p: lmfit.Parameters, t: np.ndarray, q: np.ndarray) -> np.ndarray:
    v = p.valuesdict()
    tp = TrajectoryParams(B=v["B"], C=v["C"], Ci=v["Ci"], omega=v["omega"], t_shift=v["t_shift"],
                          sat_high=v.get("sat_high"), sat_low=v.get("sat_low"))
    return clipped(t, tp) - q


def fit_plain(t: np.ndarray, q: np.ndarray, sat_high: float | None, sat_low: float | None):
    """The baseline: plain lmfit (numerical Jacobian) from the FFT start."""
    peak = spectral_peak(t, q)
    p = lmfit.Parameters()
    p.add("B", value=peak.offset)
    p.add("C", value=peak.amplitude)
    p.add("Ci", value=float(q[0]))
    p.add("omega", value=peak.omega)
    p.add("t_shift", value=(peak.phase % (2 * np.pi)) / peak.omega)
    if sat_high is not None:
        p.add("sat_high", value=sat_high)
    if sat_low is not None:
        p.add("sat_low", value=sat_low)
    return lmfit.minimize(_plain_residual, p, args=(t, q), method="leastsq")


def _timed(fn, *args):
    w0, c0 = time.perf_counter(), time.thread_time()
    out = fn(*args)
    return out, time.perf_counter() - w0, time.thread_time() - c0


def per_session(n: int) -> None:
    rows = {"ours": [], "plain lmfit": []}
    good = {"ours": 0, "plain lmfit": 0}
    total = 0
    fit_session_ours(session(10_000))  # warm-up (imports, caches)
    for s in range(n):
        angles = session(s)
        ours, w, c = _timed(fit_session_ours, angles)
        rows["ours"].append((w, c))
        wp = cp = 0.0
        for j in MOVING:
            f = ours[j]
            truth = PAPER_EXERCISES["exercise1"][j]
            res, w1, c1 = _timed(fit_plain, T, angles[j], f.params.sat_high, f.params.sat_low)
            wp, cp = wp + w1, cp + c1
            se = f.stderr["omega"]
            total += 1
            good["ours"] += int(f.converged and abs(f.params.omega - truth.omega) < 5 * se)
            good["plain lmfit"] += int(res.success and abs(res.params["omega"].value - truth.omega) < 5 * se)
        rows["plain lmfit"].append((wp, cp))
    print(f"per session: exercise 1, 500 s at 100 Hz, 3 joints (hip static), {n} sessions")
    hdr = f"{'fitter':12s} {'wall best':>10s} {'wall med':>9s} {'cpu best':>9s} {'cpu med':>8s}  {'omega within 5 se':>17s}"
    print(hdr)
    print("-" * len(hdr))
    med = {}
    for name, r in rows.items():
        a = np.array(r) * 1e3
        med[name] = np.median(a, axis=0)
        print(f"{name:12s} {a[:, 0].min():8.1f}ms {np.median(a[:, 0]):7.1f}ms {a[:, 1].min():7.1f}ms "
              f"{np.median(a[:, 1]):6.1f}ms  {good[name]:>8d}/{total}")
    ratio = med["plain lmfit"] / med["ours"]
    print(f"{'ratio':12s} {'':>10s} {ratio[0]:8.1f}x {'':>9s} {ratio[1]:7.1f}x   (plain / ours, medians)")
    print("targets: ours <= 25 ms per session, >= 4x faster than plain lmfit")


def _worker_init() -> None:
    try:
        from elltio.fitting.batch import limit_blas_threads
    except ImportError:
        return
    limit_blas_threads(1)


def _batch_chunk(seeds: list[int]) -> tuple[int, float, float]:
    data = [session(s) for s in seeds]
    w0, c0 = time.perf_counter(), time.thread_time()
    ok = 0
    for angles in data:
        out = fit_session_ours(angles)
        ok += all(getattr(out[j], "converged", False) for j in MOVING)
    return ok, time.perf_counter() - w0, time.thread_time() - c0


def batch(n: int, workers: int) -> None:
    seeds = list(range(100_000, 100_000 + n))
    chunks = [seeds[i:i + 10] for i in range(0, n, 10)]
    w0 = time.perf_counter()
    with ProcessPoolExecutor(workers, initializer=_worker_init) as pool:
        parts = list(pool.map(_batch_chunk, chunks))
    wall = time.perf_counter() - w0
    ok = sum(p[0] for p in parts)
    fit_wall = sum(p[1] for p in parts)
    fit_cpu = sum(p[2] for p in parts)
    print(f"\nbatch: {n} sessions on {workers} processes (ProcessPoolExecutor over fit_joint)")
    print(f"  {n / wall:7.1f} sessions/s overall (includes simulating each session in its worker, "
          f"{wall:.1f} s wall)")
    print(f"  {n / (fit_wall / workers):7.1f} sessions/s fitting only "
          f"({1e3 * fit_wall / n:.1f} ms wall, {1e3 * fit_cpu / n:.1f} ms CPU per session in a worker)")
    print(f"  {ok}/{n} sessions with every moving joint converged")


def cold_start(cache_dir: str | None) -> tuple[float, float, float]:
    """A fresh interpreter: (import s, first session s, second session s).

    With ``cache_dir`` None numba's on-disk cache (``__pycache__`` next to the
    kernels) is used as it is; with a fresh empty directory (``NUMBA_CACHE_DIR``)
    the kernels are compiled from scratch, as in the very first process.
    """
    code = (
        "import time, sys; t0 = time.perf_counter(); sys.path.insert(0, %r); sys.path.insert(0, %r);"
        "import bench_fit_speed as b; a, c = b.session(1), b.session(2); t1 = time.perf_counter();"
        "b.fit_session_ours(a); t2 = time.perf_counter(); b.fit_session_ours(c); t3 = time.perf_counter();"
        "print(t1 - t0, t2 - t1, t3 - t2)" % (str(ROOT), str(ROOT / "benchmarks"))
    )
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT, env=env)
    imp, first, second = (float(x) for x in out.stdout.split())
    return imp, first, second


def cold(n_runs: int = 2) -> None:
    print("\ncold start: a fresh interpreter fitting one session, then a second one")
    print(f"  {'numba cache':26s} {'import':>8s} {'1st session':>12s} {'2nd session':>12s}")
    with tempfile.TemporaryDirectory() as empty:
        imp, first, second = cold_start(empty)
    print(f"  {'empty (compile all)':26s} {imp:7.2f}s {first:11.2f}s {1e3 * second:10.1f}ms")
    cold_start(None)  # make sure the project's cache is filled
    for _ in range(n_runs):
        imp, first, second = cold_start(None)
        print(f"  {'on disk (cache=True)':26s} {imp:7.2f}s {1e3 * first:10.1f}ms {1e3 * second:10.1f}ms")


def _write_sessions(folder: Path, n: int) -> list[str]:
    import pandas as pd

    paths = []
    for s in range(n):
        angles = session(200_000 + s)
        path = folder / f"session{s:02d}.csv"
        frame = pd.DataFrame({"t_s": T, **{f"{j}_rad": angles[j] for j in ("hip", "knee", "ankle")}})
        path.write_text(frame.to_csv(index=False, float_format="%.9g"))
        paths.append(str(path))
    return paths


def _run_command(paths: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of one ``elltio fit --json --workers 1`` process on ``paths``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "elltio", "fit", "--json", "--workers", "1", *paths],
                         capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - w0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode != 0:
        raise SystemExit(f"elltio fit failed (exit {out.returncode}): {out.stderr[-400:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def command(repeats: int) -> None:
    """The whole command's cost per session (slope 8 -> 24 sessions) beside plain lmfit."""
    with tempfile.TemporaryDirectory() as tmp:
        paths = _write_sessions(Path(tmp), 24)
        _run_command(paths[:2])  # warm the numba cache and the file cache
        runs = {8: [], 24: []}
        for _ in range(repeats):
            for n in (8, 24):
                runs[n].append(_run_command(paths[:n]))
    # Each repeat runs 8 then 24 sessions back to back: the median of these paired slopes is
    # the estimate (start-up varies by a few hundred ms between processes on a shared machine,
    # as much as 16 sessions now cost; the slope of the best runs is shown beside it).
    pairs = (np.array(runs[24]) - np.array(runs[8])) / 16.0
    slope_wall, slope_cpu = np.median(pairs, axis=0)
    best = {n: np.min(np.array(r), axis=0) for n, r in runs.items()}
    best_wall, best_cpu = (best[24] - best[8]) / 16.0
    plain_wall, plain_cpu = [], []
    for s in range(8):
        angles = session(200_000 + s)
        fits = fit_session_ours(angles)
        w = c = 0.0
        for j in MOVING:
            f = fits[j]
            _, w1, c1 = _timed(fit_plain, T, angles[j], f.params.sat_high, f.params.sat_low)
            w, c = w + w1, c + c1
        plain_wall.append(w)
        plain_cpu.append(c)
    pw, pc = float(np.median(plain_wall)), float(np.median(plain_cpu))
    print("whole command: elltio fit --json --workers 1, exercise 1 sessions (500 s at 100 Hz, 3 joints), "
          f"slope between 8 and 24 sessions, median of {repeats} paired runs")
    hdr = f"{'':34s} {'wall / session':>15s} {'CPU / session':>14s}"
    print(hdr)
    print("-" * len(hdr))
    print(f"{'ours: the whole command':34s} {1e3 * slope_wall:13.1f}ms {1e3 * slope_cpu:12.1f}ms")
    print(f"{'  (slope of the best runs)':34s} {1e3 * best_wall:13.1f}ms {1e3 * best_cpu:12.1f}ms")
    print(f"{'plain lmfit: the fit alone':34s} {1e3 * pw:13.1f}ms {1e3 * pc:12.1f}ms")
    print(f"{'ratio plain / ours':34s} {pw / slope_wall:13.1f}x  {pc / slope_cpu:12.1f}x")
    print(f"  runs (wall s, CPU s): 8 sessions {[tuple(round(x, 2) for x in r) for r in runs[8]]}, "
          f"24 sessions {[tuple(round(x, 2) for x in r) for r in runs[24]]}")
    print("targets: ours <= 25 ms per session for the whole command, >= 4x faster than plain lmfit\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--sessions", type=int, default=10)
    ap.add_argument("--batch", type=int, default=500)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--command-only", action="store_true", help="only the whole-command table")
    args = ap.parse_args()
    command(args.repeats)
    if args.command_only:
        return
    per_session(args.sessions)
    cold()
    batch(args.batch, args.workers)
    load = os.getloadavg()
    x = np.linspace(0.0, 70.0, 50_000)
    ref = min(_timed(np.sin, x)[2] for _ in range(50))
    print(f"\nload average at the end: {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} on {os.cpu_count()} CPUs; "
          f"machine reference: np.sin of 50 000 float64 = {ref * 1e3:.2f} ms CPU (best of 50)")


if __name__ == "__main__":
    main()
