"""The fit in continuous-passive-motion terms: ROM, speed, pauses, warm-up, cycles per minute."""

import math

import numpy as np
import pytest

from elltio.capture.demonstration import LSB_RAD, generate
from elltio.fitting.cpm import cpm_summary, settled_center, warm_up_s
from elltio.fitting.cycles import analyse_cycles
from elltio.fitting.model import PAPER_EXERCISES, TrajectoryParams


def test_exercise1_knee_in_cpm_terms():
    p = PAPER_EXERCISES["exercise1"]["knee"]  # 0.8 +- 0.6 rad clipped at 60 deg, period 44 s
    s = cpm_summary(p)
    assert s["rom_min_deg"] == pytest.approx(math.degrees(0.2))
    assert s["rom_max_deg"] == pytest.approx(60.0)
    assert s["rom_span_deg"] == pytest.approx(60.0 - math.degrees(0.2))
    # the paper's "extend the leg and hold it for 15 seconds": about 16 s of each 44 s cycle
    hold = (math.pi - 2 * math.asin((math.radians(60) - 0.8) / 0.6)) / p.omega
    assert s["pause_high_s"] == pytest.approx(hold) and 15.0 < hold < 17.0
    assert s["pause_low_s"] == 0.0
    assert s["speed_deg_min"] == pytest.approx(2 * s["rom_span_deg"] / (44.0 - hold) * 60.0)
    assert s["cycles_per_min"] == pytest.approx(60.0 / 44.0)
    assert s["period_s"] == pytest.approx(44.0)
    # offset ramp |A| exp(-0.02 t^2) below one LSB
    assert s["warm_up_s"] == pytest.approx(math.sqrt(math.log(0.8 / LSB_RAD) / 0.02))
    assert s["measured"]["period_s"] is None  # no cycles given


def test_measured_values_agree_with_the_model_on_a_steady_demonstration():
    p = PAPER_EXERCISES["exercise2"]["ankle"]  # 0.05 +- 0.25 rad clipped at 2 deg
    t, angles = generate("exercise2", seed=21, freq_drift=0.0, amp_drift=0.0)
    cycles = analyse_cycles(t, angles["ankle"], sat_high=p.sat_high)  # centre: mid-range
    s = cpm_summary(p, cycles)
    m = s["measured"]
    assert m["period_s"] == pytest.approx(s["period_s"], rel=0.01)
    assert m["cycles_per_min"] == pytest.approx(s["cycles_per_min"], rel=0.01)
    assert m["pause_high_s"] == pytest.approx(s["pause_high_s"], abs=0.5)
    assert m["rom_max_deg"] == pytest.approx(s["rom_max_deg"], abs=0.5)
    assert m["rom_min_deg"] == pytest.approx(s["rom_min_deg"], abs=1.0)
    assert m["speed_deg_min"] == pytest.approx(s["speed_deg_min"], rel=0.15)


def test_warm_up_and_the_printed_reading():
    still = TrajectoryParams(B=0.005, C=0.005, Ci=0.0, omega=1.0)
    assert warm_up_s(still) == 0.0  # nothing ramps by more than one LSB
    amp_only = TrajectoryParams(B=0.0, C=0.5, Ci=0.0, omega=1.0)
    assert warm_up_s(amp_only) == pytest.approx((math.log(0.5 / LSB_RAD) / 2.0) ** (1 / 3))
    printed = TrajectoryParams(B=0.8, C=0.2, Ci=0.3, omega=1.0, form="paper")
    assert settled_center(printed) == pytest.approx(0.5 * 1.3)  # A (1 + Ci), the misprint
    intended = printed.with_(form="intended")
    assert settled_center(intended) == pytest.approx(0.8)
    s = cpm_summary(intended)
    assert s["rom_min_deg"] == pytest.approx(math.degrees(0.6))
    assert s["rom_max_deg"] == pytest.approx(math.degrees(1.0))
    assert np.isfinite(s["speed_deg_min"]) and s["pause_high_s"] == 0.0
