"""Exceptions of the export stage (they also subclass ``ValueError``)."""

from __future__ import annotations


class ExportError(ValueError):
    """Base class of every export-stage error."""


class InputError(ExportError):
    """A fit, table or configuration that cannot be used as given."""


class RoughReference(InputError):
    """A reference the closed loop cannot follow: impulsive or inconsistent derivatives.

    ``joint``, ``quantity`` ("acceleration", "jerk", "q_d", "qd_d"), ``value`` and ``limit``
    (degrees, deg/s^2, deg/s^3) say what was found.
    """

    def __init__(self, message: str, joint: str, quantity: str, value: float, limit: float) -> None:
        super().__init__(message)
        self.joint, self.quantity, self.value, self.limit = joint, quantity, value, limit


class CheckFailure(ExportError):
    """A check failed: the export is refused with a verdict, nothing is written (exit status 1)."""


class SafetyError(CheckFailure):
    """A routine or table that leaves the safety envelope; nothing is written."""


class ModelMismatch(CheckFailure):
    """A demonstration the paper's model does not describe; nothing is written.

    ``lines`` says why, one line per joint or reason (the message joins them).
    """

    def __init__(self, *lines: str) -> None:
        super().__init__("; ".join(lines))
        self.lines = list(lines)


class TableFormatError(ExportError):
    """A damaged or unknown firmware table file (bad magic, version or CRC)."""


class IntegrityError(ExportError):
    """An exported table directory whose files disagree with one another or with their
    recorded hashes: ``elltio verify`` fails it (exit status 1), it is never played."""

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.reasons = list(reasons)
