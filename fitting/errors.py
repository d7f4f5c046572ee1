"""Exceptions of the fitting stage (they also subclass ``ValueError``)."""

from __future__ import annotations


class FittingError(ValueError):
    """Base class of every fitting-stage error."""


class InputError(FittingError):
    """Recorded data that cannot be fitted: NaN, too few cycles, constant signal..."""


class ConvergenceError(FittingError):
    """A fit that did not converge (should not happen: reported, never hidden)."""


class NotFittable(FittingError):
    """A well-formed recording the paper's model cannot be fitted to: fewer than two cycles,
    a motion that does not repeat. Not bad input: the command reports it as a failed check.

    ``period_s`` is the period the recording was found to need, when one was found.
    """

    def __init__(self, message: str, period_s: float | None = None) -> None:
        super().__init__(message)
        self.period_s = period_s
