"""Target profiles of the exported C: memory budget, largest object, placement of the tables.

=============  ==========  ===========  =====================================================
target         budget      largest      tables placed and read
=============  ==========  ===========  =====================================================
``portable``   64 KiB      32,767 B     in flash on AVR (``PROGMEM``, ``pgm_read_*_far``),
(default)                               plain ``const`` elsewhere: one text for every compiler
``avr``        64 KiB      32,767 B     always ``PROGMEM`` with ``pgm_read_*_far`` (avr-libc)
``cortex-m0``  64 KiB      no limit     ``const`` (the linker keeps ``.rodata`` in flash)
``cortex-m4``  256 KiB     no limit     ``const``
``host``       16 MiB      no limit     ``const``
=============  ==========  ===========  =====================================================

The default is ``portable``: C89 that honours the 8-bit, 16-bit-``int`` limits of the
paper's class of hardware (no object above 32,767 bytes, flash placement on AVR) and
compiles unchanged everywhere else. The far reads take a 32-bit flash address, so the
tables may lie anywhere in an ATmega2560's 256 KiB (two exports in one firmware
exceed the 64 KiB a plain ``pgm_read_word`` reaches). The budget used is the smaller
of the target's and the configuration's ``[firmware] memory_budget_kib``.
"""

from __future__ import annotations

from dataclasses import dataclass

from elltio.export.errors import InputError

#: Largest object a 16-bit ``size_t`` target accepts (avr-gcc: ``size of array is too large``).
OBJECT_MAX_16BIT = 32767


@dataclass(frozen=True)
class Target:
    """One target profile.

    Attributes
    ----------
    name
        The ``--target`` name.
    memory_budget_bytes
        Flash the tables, program and weights may take.
    max_object_bytes
        Largest single array (None: no limit beyond the budget).
    placement
        ``"flash-avr"`` (always ``PROGMEM``), ``"portable"`` (``PROGMEM`` when
        ``__AVR__`` is defined) or ``"const"``.
    description
        One line for the header comment and ``--help``.
    """

    name: str
    memory_budget_bytes: int
    max_object_bytes: int | None
    placement: str
    description: str


TARGETS: dict[str, Target] = {t.name: t for t in (
    Target("portable", 64 * 1024, OBJECT_MAX_16BIT, "portable",
           "any C89 compiler; tables in flash (PROGMEM, far reads) when built for AVR"),
    Target("avr", 64 * 1024, OBJECT_MAX_16BIT, "flash-avr",
           "8-bit AVR (avr-gcc, avr-libc), 16-bit int, tables in flash (PROGMEM, far reads)"),
    Target("cortex-m0", 64 * 1024, None, "const", "ARM Cortex-M0/M0+, const tables in flash"),
    Target("cortex-m4", 256 * 1024, None, "const", "ARM Cortex-M4, const tables in flash"),
    Target("host", 16 * 1024 * 1024, None, "const", "a PC or a simulator, const tables"),
)}
DEFAULT_TARGET = "portable"


def get_target(name: str | None) -> Target:
    """The profile called ``name`` (default: :data:`DEFAULT_TARGET`); :class:`InputError` if unknown."""
    key = DEFAULT_TARGET if name is None else str(name)
    try:
        return TARGETS[key]
    except KeyError:
        raise InputError(f"--target: unknown target {key!r}, expected one of {', '.join(TARGETS)}") from None


def check_prefix(prefix: str) -> str:
    """A C prefix: a lower-case C identifier (``[a-z][a-z0-9_]*``, at most 24 characters)."""
    ok = (0 < len(prefix) <= 24 and prefix[0].isascii() and prefix[0].islower()
          and all(c.isascii() and (c.islower() or c.isdigit() or c == "_") for c in prefix))
    if not ok or prefix.endswith("_"):
        raise InputError(f"--c-prefix: {prefix!r} is not a C prefix (expected [a-z][a-z0-9_]*, "
                         "at most 24 characters, not ending in '_')")
    return prefix
