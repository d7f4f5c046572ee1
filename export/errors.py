"""Exceptions of the export stage (they also subclass ``ValueError``)."""

from __future__ import annotations


class ExportError(ValueError):
    """Base class of every export-stage error."""


class InputError(ExportError):
    """A fit, table or configuration that cannot be used as given."""


class CheckFailure(ExportError):
    """A check failed: the export is refused with a verdict, nothing is written (exit status 1)."""


class SafetyError(CheckFailure):
    """A routine or table that leaves the safety envelope; nothing is written."""


class ModelMismatch(CheckFailure):
    """A demonstration the paper's model does not describe; nothing is written."""


class TableFormatError(ExportError):
    """A damaged or unknown firmware table file (bad magic, version or CRC)."""
