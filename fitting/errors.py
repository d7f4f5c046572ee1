"""Exceptions of the fitting stage (they also subclass ``ValueError``)."""

from __future__ import annotations


class FittingError(ValueError):
    """Base class of every fitting-stage error."""


class InputError(FittingError):
    """Recorded data that cannot be fitted: NaN, too few cycles, constant signal..."""


class ConvergenceError(FittingError):
    """A fit that did not converge (should not happen: reported, never hidden)."""
