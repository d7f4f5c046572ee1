"""Configuration defaults and clinic overrides."""

import math

import pytest

from elltio.capture.config import comfort_limits, load_config
from elltio.capture.errors import ConfigError


def test_paper_comfort_limits_are_the_defaults():
    limits = comfort_limits()
    assert limits["knee"] == pytest.approx((0.0, math.radians(60)))
    assert limits["ankle"] == pytest.approx((math.radians(-14), math.radians(2)))
    assert limits["hip"] is None


def test_clinic_file_overrides_one_value(tmp_path):
    clinic = tmp_path / "clinic.toml"
    clinic.write_text("[limits.comfort.knee]\nmax_deg = 45.0\n")
    config = load_config(clinic)
    assert comfort_limits(config["limits"])["knee"] == pytest.approx((0.0, math.radians(45)))
    assert config["brace"]["link"]["baud"] == 115200  # untouched defaults survive


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("[nonsense]\na = 1\n", "unknown section"),
        ("[limits\n", "not valid TOML"),
        ("limits = 3\n", "must be a table"),
    ],
)
def test_bad_clinic_files(tmp_path, text, pattern):
    clinic = tmp_path / "clinic.toml"
    clinic.write_text(text)
    with pytest.raises(ConfigError, match=pattern):
        load_config(clinic)


def test_inverted_range_is_refused():
    with pytest.raises(ConfigError, match="must be below"):
        comfort_limits({"comfort": {"knee": {"min_deg": 10, "max_deg": 5}}})


def test_missing_clinic_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "absent.toml")
