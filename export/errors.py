"""Exceptions of the export stage (they also subclass ``ValueError``)."""

from __future__ import annotations


class ExportError(ValueError):
    """Base class of every export-stage error."""


class InputError(ExportError):
    """A fit, table or configuration that cannot be used as given."""


class SafetyError(ExportError):
    """A routine or table that leaves the safety envelope; nothing is written."""


class TableFormatError(ExportError):
    """A damaged or unknown firmware table file (bad magic, version or CRC)."""


class IntegrityError(ExportError):
    """An exported table directory whose files disagree with one another or with their
    recorded hashes: ``elltio verify`` fails it (exit status 1), it is never played."""

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.reasons = list(reasons)
