"""The synthetic therapist."""

import math

import numpy as np
import pytest

from elltio.capture.demonstration import LSB_RAD, generate


def test_exercise1_is_quantised_clipped_and_seeded():
    t, a = generate("exercise1", seed=3)
    assert t.size == 50000 and t[1] - t[0] == pytest.approx(0.01)
    steps = a["knee"] / LSB_RAD
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    t2, b = generate("exercise1", seed=3)
    np.testing.assert_array_equal(a["knee"], b["knee"])
    noise_free = generate("exercise1", seed=3, noise_rad=0.0, lsb_rad=0.0)[1]
    assert noise_free["knee"].max() == pytest.approx(math.radians(60))
    held = np.mean(noise_free["knee"] >= math.radians(60) - 1e-12)
    assert 0.25 < held < 0.45  # about 16 s of each 44 s cycle


def test_drift_stays_within_the_human_bounds():
    t, a = generate("exercise2", seed=1, noise_rad=0.0, lsb_rad=0.0, clip=False)
    q = a["knee"][t > 20]
    crossings = np.flatnonzero(np.diff(np.sign(q - 0.65)) > 0)
    periods = np.diff(t[t > 20][crossings])
    assert np.all(np.abs(periods / 6.155 - 1) < 0.06)
    assert np.ptp(periods) > 0.01  # it does drift


def test_preroll_is_still_at_the_reference_pose():
    t, a = generate("exercise1", preroll_s=3.0, noise_rad=0.0)
    assert np.all(a["knee"][t < 3.0] == 0.0)


def test_unknown_exercise():
    with pytest.raises(ValueError, match="exercise"):
        generate("exercise9")
