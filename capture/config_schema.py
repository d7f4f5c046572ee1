"""The schema of the whole configuration: every key known, every value typed, finite, in range.

:class:`Configuration` describes the merged configuration (``data/*.toml`` overridden by a
clinic file) against the pydantic models below before anything runs. Nothing is coerced:
``"1.0"`` is not a number, ``1`` is not ``true``, NaN and infinity are refused, and a key
the code does not read (``rms_max`` for ``rms_max_deg``) is an error rather than a value
silently ignored. The ranges here are physical (what a value can mean); the safety
envelope, which no clinic file may widen, is :mod:`elltio.export.envelope`.
:mod:`elltio.capture.config_check` runs the check and words its messages.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field


def _interval(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    if lo is None:
        return f"<{'' if hi_open else '='} {hi:g}"
    if hi is None:
        return f">{'' if lo_open else '='} {lo:g}"
    return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def num(lo: float | None, hi: float | None, unit: str = "", *, lo_open: bool = False, hi_open: bool = False) -> Any:
    """A finite number (an integer is accepted) within stated bounds."""
    bounds = {("gt" if lo_open else "ge"): lo, ("lt" if hi_open else "le"): hi}
    text = f"a finite number {_interval(lo, hi, lo_open, hi_open)}" + (f" {unit}" if unit else "")
    return Annotated[float, Field(description=text, **{k: v for k, v in bounds.items() if v is not None})]


def whole(lo: int, hi: int, unit: str = "") -> Any:
    """A whole number within stated bounds (``2.0`` is refused: counts are counted)."""
    return Annotated[int, Field(ge=lo, le=hi, description=f"a whole number in [{lo}, {hi}]" + (f" {unit}" if unit else ""))]


def vector(n: int, lo: float, hi: float, unit: str) -> Any:
    """A list of exactly ``n`` finite numbers in ``(lo, hi]``."""
    return Annotated[list[num(lo, hi, unit, lo_open=True)], Field(  # type: ignore[misc]
        min_length=n, max_length=n, description=f"a list of {n} finite numbers in ({lo:g}, {hi:g}] {unit}")]


def pair(lo: float, hi: float, unit: str = "") -> Any:
    """``[low, high]`` with ``low <= high``, both within bounds."""
    return Annotated[list[num(lo, hi, unit)], Field(  # type: ignore[misc]
        min_length=2, max_length=2, description=f"[low, high], low <= high, each in [{lo:g}, {hi:g}]" + (f" {unit}" if unit else ""))]


FLAG = Annotated[bool, Field(description="true or false")]
ANGLE = num(-180, 180, "deg")


class Table(BaseModel):
    """A configuration table: unknown keys refused, nothing coerced, no NaN or infinity."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


# -- brace ---------------------------------------------------------------------------------------


class Link(Table):
    port: Annotated[str, Field(description="a serial port name (empty: given on the command line)")]
    baud: whole(50, 4_000_000, "baud")
    bytesize: Annotated[Literal[5, 6, 7, 8], Field(description="one of 5, 6, 7, 8")]
    parity: Annotated[Literal["N", "E", "O", "M", "S"], Field(description='one of "N", "E", "O", "M", "S"')]
    stopbits: Annotated[Literal[1, 1.5, 2], Field(description="one of 1, 1.5, 2")]
    rtscts: FLAG
    api_mode: Annotated[Literal[1, 2], Field(description="1 (unescaped) or 2 (escaped)")]
    max_frame_length: whole(8, 65535, "bytes")


class ReferencePose(Table):
    hip: ANGLE
    knee: ANGLE
    ankle: ANGLE


class Calibration(Table):
    still_seconds: num(0, 60, "s", lo_open=True)
    max_motion_deg: num(0, 45, "deg", lo_open=True)
    reference_pose_deg: ReferencePose
    smooth_seconds: Optional[num(0, 10, "s", lo_open=True)] = None


class Encoder(Table):
    counts_per_rev: whole(1, 1 << 24, "counts")
    gear_ratio: num(0, 1000, lo_open=True)
    sign: Annotated[Literal[-1, 1], Field(description="1 or -1")]
    zero_count: num(-(2.0 ** 31), 2.0 ** 31, "counts")


class Encoders(Table):
    hip: Encoder
    knee: Encoder
    ankle: Encoder


class Brace(Table):
    link: Link
    calibration: Calibration
    joints: Encoders


# -- exoskeleton ---------------------------------------------------------------------------------


class ExoLink(Table):
    mass_kg: num(0, 20, "kg")
    com_fraction: num(0, 1, "of the segment length", lo_open=True)
    gyration_fraction: num(0, 1, "of the segment length", lo_open=True)


class ExoLinks(Table):
    shank: ExoLink
    foot: ExoLink


class KneeActuator(Table):
    max_motor_force_n: num(0, 10_000, "N", lo_open=True)
    nut_mass_kg: num(0, 5, "kg")
    lever_oa_m: num(0, 0.5, "m", lo_open=True)
    beta_deg: num(0, 89, "deg")


class AnkleActuator(Table):
    max_motor_force_n: num(0, 10_000, "N", lo_open=True)
    nut_mass_kg: num(0, 5, "kg")
    lever_d1_m: num(0, 0.5, "m", lo_open=True)


class Actuators(Table):
    knee: KneeActuator
    ankle: AnkleActuator


class Exoskeleton(Table):
    links: ExoLinks
    sea: Actuators


# -- limits --------------------------------------------------------------------------------------


class Range(Table):
    min_deg: ANGLE
    max_deg: ANGLE

class Comfort(Table):
    hip: Optional[Range] = None
    knee: Range
    ankle: Range


class JointMotion(Table):
    rest_deg: ANGLE
    max_velocity_deg_s: num(0, 1000, "deg/s", lo_open=True)
    max_acceleration_deg_s2: num(0, 1e5, "deg/s^2", lo_open=True)
    max_jerk_deg_s3: num(0, 1e7, "deg/s^3", lo_open=True)


class Motion(Table):
    approach_fraction: num(0, 1, lo_open=True)
    min_approach_s: num(0, 600, "s", lo_open=True)
    rest_blend_s: num(0, 600, "s", lo_open=True)
    final_hold_s: num(0, 600, "s")
    omega_tolerance: num(0, 1)
    hold_margin_deg: num(0, 10, "deg")
    hold_snap_deg: num(0, 10, "deg")
    comfort_snap_deg: num(0, 10, "deg")
    knee: JointMotion
    ankle: JointMotion


class Firmware(Table):
    table_rate_hz: whole(1, 10_000, "Hz")
    min_table_rate_hz: whole(1, 10_000, "Hz")
    control_rate_hz: whole(1, 100_000, "Hz")
    memory_budget_kib: num(0, 1 << 20, "KiB", lo_open=True)

class Limits(Table):
    comfort: Comfort
    motion: Motion
    firmware: Firmware


# -- controller ----------------------------------------------------------------------------------


class Gains(Table):
    kp: vector(2, 0, 1e6, "N m / rad")
    kv: vector(2, 0, 1e5, "N m s / rad")
    gamma: vector(4, 0, 1e7, "(adaptation gain)")
    gamma_paper: vector(7, 0, 1e7, "(adaptation gain)")


class InitialEstimate(Table):
    fraction_of_nominal: num(0, 2, "of the nominal patient's parameters")


class Controller(Table):
    rate_hz: num(10, 100_000, "Hz")
    substeps: whole(1, 100)
    regressor: Annotated[Literal["base", "paper"], Field(description='"base" or "paper"')]
    gains: Gains
    initial_estimate: InitialEstimate


# -- verification --------------------------------------------------------------------------------


class ReferenceChecks(Table):
    max_acceleration_deg_s2: num(0, 1e7, "deg/s^2", lo_open=True)
    max_jerk_deg_s3: num(0, 1e9, "deg/s^3", lo_open=True)
    consistency_window_s: num(0, 60, "s", lo_open=True)
    consistency_tol_deg: num(0, 10, "deg", lo_open=True)


class MassChange(Table):
    delta_kg: Annotated[list[num(-20, 20, "kg")], Field(  # type: ignore[misc]
        min_length=1, max_length=10, description="a list of 1 to 10 mass changes in [-20, 20] kg")]
    at_fraction: num(0, 1, "of the run", lo_open=True, hi_open=True)


class MonteCarlo(Table):
    patients: whole(0, 1000, "patients")
    seed: whole(0, 2 ** 32 - 1)
    body_mass_scale: pair(0.2, 5)
    height_scale: pair(0.5, 1.5)
    exo_mass_scale: pair(0.1, 10)
    exo_com_scale: pair(0.5, 1.5)

class Scenarios(Table):
    mass_change: MassChange
    monte_carlo: MonteCarlo


class Verification(Table):
    transient_s: num(0, 3600, "s")
    max_transient_fraction: num(0, 1, "of the run", hi_open=True)
    duration_s: num(0, 36_000, "s (0: the exercise's)")
    log_interval_s: num(0, 1, "s", lo_open=True)
    rms_max_deg: num(0, 90, "deg", lo_open=True)
    max_error_deg: num(0, 180, "deg", lo_open=True)
    torque_margin_min_nm: num(-1000, 1000, "N m")
    limit_tolerance_deg: num(0, 90, "deg")
    allow_saturation: FLAG
    reconverge_tol_deg: num(0, 90, "deg", lo_open=True)
    theta_tol_rel: num(0, 10, lo_open=True)
    settle_fraction: num(0, 1, "of a segment", lo_open=True, hi_open=True)
    reference_checks: ReferenceChecks
    scenarios: Scenarios


class Configuration(Table):
    """The whole configuration: one table per section (``data/<section>.toml``)."""

    brace: Brace
    exoskeleton: Exoskeleton
    limits: Limits
    controller: Controller
    verification: Verification
