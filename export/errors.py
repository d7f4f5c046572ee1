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
