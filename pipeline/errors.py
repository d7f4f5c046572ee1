"""Exceptions of the pipeline and the exit codes of the ``elltio`` command."""

from __future__ import annotations

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_DEVICE = 3
EXIT_INTERNAL = 70  # a bug (EX_SOFTWARE): never confused with a failed check


class PipelineError(ValueError):
    """Base class of pipeline errors (bad usage, inconsistent inputs)."""


class CheckFailed(PipelineError):
    """A verification or safety check failed: exit status 1.

    Raised by the commands (``verify``, ``export``, ``run``, ``demo``, ``batch``) once the
    result is printed, with one line saying what failed; the stages themselves return a
    failed check as a result. Sorted out before the rest of the PipelineError family (2).
    """
