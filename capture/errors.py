"""Exceptions of the capture stage.

Each one also subclasses the matching built-in, so callers that only know
``ValueError`` or ``OSError`` still catch them.
"""

from __future__ import annotations


class CaptureError(Exception):
    """Base class of every capture-stage error."""


class ProtocolError(CaptureError, ValueError):
    """Bytes or a payload that do not follow the brace radio protocol."""


class SessionError(CaptureError, ValueError):
    """A session directory or samples file that cannot be read as the contract says."""


class CalibrationError(CaptureError, ValueError):
    """A calibration that cannot be trusted (the leg moved, too few samples...)."""


class ConfigError(CaptureError, ValueError):
    """A configuration file or value that is missing, malformed or out of range."""


class WriteError(CaptureError, OSError):
    """A file of the user's that cannot be written (permission denied, read-only or full
    disk, a directory in the way...): bad input at the command line, not a device error."""


class LinkError(CaptureError, OSError):
    """The serial link failed: the port vanished, cannot be opened, or nothing answers."""


class BraceConflictError(ConfigError):
    """More than one brace sends samples and the session was not told which one to record."""
