"""Export of the paper's exercises: memory, quantisation bound, motion peaks, gate timing.

Prints one table comparing, for each exercise and prescription, the compact storage
(approach + warm-up + one period + stop with a repetition count) against the
baseline of storing every sample of the routine, with the measured error against the
continuous routine next to the stated bound.

    python benchmarks/bench_export.py
"""

from __future__ import annotations

import math

import numpy as np

from elltio.capture.config import load_config
from elltio.export.exporter import plan
from elltio.export.routine.motion import motion_limits
from elltio.export.firmware.tables import quantisation_bound, reference
from elltio.fitting.model import PAPER_EXERCISES

PRESCRIPTIONS = {"exercise1": [(15, 3, 30.0)], "exercise2": [(15, 3, 30.0), (20, 1, 0.0)]}


def main() -> None:
    config = load_config()
    limits = motion_limits(config)
    print(f"{'exercise':10} {'reps x sets':>11} {'rate':>5} {'dur s':>7} {'stored B':>9} {'all-samples B':>13} "
          f"{'bound q deg':>11} {'meas q deg':>10} {'knee v/a/j peak':>22} {'limits+eval s':>13} {'verify s':>8} {'pass':>5}")
    for name, prescriptions in PRESCRIPTIONS.items():
        for reps, sets, rest in prescriptions:
            routine, report, tables = plan(PAPER_EXERCISES[name], limits, repetitions=reps, sets=sets, rest_s=rest,
                                           config=config)
            bound = quantisation_bound(routine, tables)
            t, q, _, _ = reference(tables)
            cont = routine.continuous(t)
            meas = max(np.max(np.abs(q[:, k] - cont[j][0])) for k, j in enumerate(tables.joints))
            full = (tables.total_ticks // tables.decimation + 1) * 2 * 3 * 2
            c = report.checks["knee"]
            peaks = f"{c['peak_velocity_deg_s']:.1f}/{c['peak_acceleration_deg_s2']:.1f}/{c['peak_jerk_deg_s3']:.0f}"
            print(f"{name:10} {f'{reps} x {sets}':>11} {tables.table_rate_hz:>5} {routine.duration_s:>7.1f} "
                  f"{tables.memory_bytes()['total']:>9} {full:>13} {max(b['q_deg'] for b in bound.values()):>11.5f} "
                  f"{math.degrees(meas):>10.5f} {peaks:>22} {report.timing_s.get('limits', 0):>13.2f} "
                  f"{report.timing_s.get('verification', 0):>8.2f} {str(report.passed):>5}")
            if not report.passed:
                print("   ", "; ".join(report.failures))


if __name__ == "__main__":
    main()
