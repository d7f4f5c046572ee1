"""elltio.export: from a fit to firmware tables that passed the safety gate.

Four rooms, imported one way (``control -> firmware -> routine -> plant``; the
top level may use all of them):

- :mod:`elltio.export.plant`: the 2-DOF knee/ankle dynamics, the regressor, body parameters;
- :mod:`elltio.export.control`: the PD + adaptive controller, the closed loop, scenarios,
  verification and its report;
- :mod:`elltio.export.routine`: the fit as input, motion limits, fades, holds, the routine;
- :mod:`elltio.export.firmware`: fixed-point tables, ``trajectory.bin``, the C sources.

At the top: the safety envelope, the gate and the exporter. The public surface is below.
"""

from __future__ import annotations

import importlib
from typing import Any

# name -> module; loaded on first use (PEP 562), so that importing elltio.export.errors
# (as the command line does for its exit codes) does not load numba and the kernels.
_PUBLIC = {
    "ExportError": "elltio.export.errors",
    "InputError": "elltio.export.errors",
    "SafetyError": "elltio.export.errors",
    "TableFormatError": "elltio.export.errors",
    "check_envelope": "elltio.export.envelope",
    "ExportResult": "elltio.export.exporter",
    "check_table_dir": "elltio.export.exporter",
    "export_fit": "elltio.export.exporter",
    "export_routine": "elltio.export.exporter",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str) -> Any:
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'elltio.export' has no attribute {name!r}")
