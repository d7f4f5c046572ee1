"""Monte-Carlo accuracy of fit_joint against the Cramer-Rao bound (and two naive baselines).

For each of the paper's exercises (exercise 1: 500 s, exercise 2: 100 s, 100 Hz)
and each moving joint (knee, ankle), ``--trials`` recordings are simulated:
the hard-clipped trajectory (elltio.fitting.model.PAPER_EXERCISES, recording from the
onset) + white noise sigma = 0.01 rad, quantised to 2 pi / 512 rad. Each is
fitted by ``elltio.fitting.fit.fit_joint``. Reported for omega and C: bias, standard
deviation, and std / sqrt(CRLB) against two bounds:

* ``plain``: a real sinusoid of amplitude C in white noise, unknown phase,
  ``var(omega) >= 24 s^2 / (C^2 Ts^2 N (N^2 - 1))``, ``var(C) >= 2 s^2 / N``,
  with ``s^2 = sigma^2 + LSB^2 / 12``. It ignores the holds: held samples carry
  no information on omega or C, so this bound is not attainable for a clipped
  joint (the ratio to it exceeds 1 by the lost information).
* ``clip``: the exact CRLB of the model that is fitted: the inverse of the
  Fisher information ``J^T J / s^2`` of the clipped model at the truth, for the
  parameters fit_joint estimates (Ci left out when it is not identifiable).
  **The targets (std/sqrt(CRLB) <= 1.1, |bias| < 0.2 std) are measured against
  this one.**

Baselines on the same recordings, from the same start (fit_joint's result):
``ignore`` fits the unclipped model to every sample; ``mask`` fits it to the
samples whose data are not within 3 s of a hold level (the usual way to mask a
plateau in noisy data; masking exactly the samples the clipped fit calls held
would give the clipped fit's own estimate).

Run: ``python benchmarks/bench_fit_accuracy.py [--trials 300] [--workers 2]``
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from elltio.fitting.clipmodel import ClippedModel  # noqa: E402
from elltio.fitting.fit import fit_joint  # noqa: E402
from elltio.fitting.model import EXERCISE_DURATION_S, PAPER_EXERCISES, TrajectoryParams, clipped  # noqa: E402

SIGMA = 0.01
LSB = 2 * np.pi / 512
FS = 100.0
S2 = SIGMA**2 + LSB**2 / 12
CASES = [(ex, joint) for ex in ("exercise1", "exercise2") for joint in ("knee", "ankle")]


def _truth(ex: str, joint: str) -> tuple[np.ndarray, TrajectoryParams]:
    t = np.arange(0.0, EXERCISE_DURATION_S[ex], 1.0 / FS)
    return t, PAPER_EXERCISES[ex][joint]


def _values(p: TrajectoryParams) -> dict[str, float | None]:
    return {k: getattr(p, k) for k in ("B", "C", "Ci", "omega", "t_shift", "sat_high", "sat_low")}


def _refit(t: np.ndarray, q: np.ndarray, p: TrajectoryParams, names: list[str]) -> dict[str, float | None]:
    m = ClippedModel(t, q, p.form, p.ramp_a, p.ramp_b)
    v = _values(p)
    v["sat_high"] = v["sat_low"] = None
    v, _ = m.gauss_newton(v, names, max_iter=100)
    return v


def _trial(args: tuple[str, str, int]) -> tuple[bool, float, float, float, float, float, float, float, float]:
    ex, joint, seed = args
    t, p = _truth(ex, joint)
    rng = np.random.default_rng(seed)
    q = np.round((clipped(t, p) + rng.normal(0.0, SIGMA, t.size)) / LSB) * LSB
    fit = fit_joint(t, q, joint=joint)
    f = fit.params
    names = ["B", "C", "omega", "t_shift"] + (["Ci"] if fit.stderr["Ci"] is not None else [])
    ign = _refit(t, q, f, names)
    keep = np.ones(t.size, dtype=bool)  # drop the data within 3 s of a hold level, or beyond
    if f.sat_high is not None:
        keep &= q < f.sat_high - 3 * np.sqrt(S2)
    if f.sat_low is not None:
        keep &= q > f.sat_low + 3 * np.sqrt(S2)
    msk = _refit(t[keep], q[keep], f, names)
    return (fit.converged, f.omega, f.C, fit.stderr["omega"] or np.nan, fit.stderr["C"] or np.nan,
            ign["omega"], ign["C"], msk["omega"], msk["C"])


def crlb(ex: str, joint: str) -> dict[str, float]:
    """Plain and exact (clipped-model) Cramer-Rao variances of omega and C."""
    t, p = _truth(ex, joint)
    n, ts = t.size, 1.0 / FS
    out = {"plain_omega": 24 * S2 / (p.C**2 * ts**2 * n * (n**2 - 1)), "plain_C": 2 * S2 / n}
    m = ClippedModel(t, clipped(t, p), p.form, p.ramp_a, p.ramp_b)
    names = ["B", "C", "Ci", "omega", "t_shift"] + [k for k in ("sat_high", "sat_low") if getattr(p, k) is not None]
    cov = np.linalg.pinv(m.jacobian(_values(p), names) @ m.jacobian(_values(p), names).T / S2)
    if np.sqrt(abs(cov[2, 2])) > 0.25:  # Ci not identifiable: fit_joint fixes it, so does the bound
        names.remove("Ci")
        J = m.jacobian(_values(p), names)
        cov = np.linalg.inv(J @ J.T / S2)
    out["clip_omega"] = cov[names.index("omega"), names.index("omega")]
    out["clip_C"] = cov[names.index("C"), names.index("C")]
    out["ci_in_bound"] = float("Ci" in names)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    t0 = time.perf_counter()
    jobs = [(ex, joint, 1000 * i + s) for i, (ex, joint) in enumerate(CASES) for s in range(args.trials)]
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(_trial, jobs, chunksize=8))
    print(f"fit_joint Monte-Carlo: {args.trials} trials per case, sigma = {SIGMA} rad, LSB = 2pi/512 rad, "
          f"{FS:.0f} Hz, s^2 = sigma^2 + LSB^2/12; {time.perf_counter() - t0:.0f} s on {args.workers} workers")
    hdr = (f"{'case':17s} {'par':5s} {'method':7s} {'conv%':>6s} {'bias':>10s} {'std':>10s} {'|b|/std':>7s} "
           f"{'sqrtCRLBplain':>13s} {'sqrtCRLBclip':>12s} {'std/plain':>9s} {'std/clip':>8s} {'mean se/std':>11s}")
    print(hdr)
    print("-" * len(hdr))
    for i, (ex, joint) in enumerate(CASES):
        rows = np.array(results[i * args.trials:(i + 1) * args.trials], dtype=float)
        _, p = _truth(ex, joint)
        bound = crlb(ex, joint)
        conv = 100.0 * rows[:, 0].mean()
        for par, col, se_col, alt in (("omega", 1, 3, (5, 7)), ("C", 2, 4, (6, 8))):
            true = getattr(p, par)
            cp, cc = np.sqrt(bound[f"plain_{par}"]), np.sqrt(bound[f"clip_{par}"])
            for method, c in (("ours", col), ("ignore", alt[0]), ("mask", alt[1])):
                x = rows[:, c]
                bias, std = x.mean() - true, x.std(ddof=1)
                se = f"{np.nanmean(rows[:, se_col]) / std:11.3f}" if method == "ours" else " " * 11
                cv = f"{conv:6.1f}" if method == "ours" else " " * 6
                print(f"{ex + ' ' + joint:17s} {par:5s} {method:7s} {cv} {bias:10.3e} {std:10.3e} "
                      f"{abs(bias) / std:7.3f} {cp:13.3e} {cc:12.3e} {std / cp:9.3f} {std / cc:8.3f} {se}")
        ci = "with Ci" if bound["ci_in_bound"] else "Ci fixed (not identifiable: onset hidden by the hold)"
        print(f"{'':17s} clip bound: {ci}")
    print("targets (ours, against the clip bound): std/clip <= 1.1, |b|/std < 0.2, conv% = 100")


if __name__ == "__main__":
    main()
