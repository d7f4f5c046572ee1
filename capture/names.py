"""The one rule for the names elltio reads and may put in a file name: patient IDs,
session IDs and exercise names.

Wherever such a name is read (``session.json``, a fit document, a CSV, the command
line), it goes through :func:`validate_name` before it is used: a name is a token of
letters, digits, ``_`` and ``-`` that starts with a letter, 1 to 64 characters. So a
name can never be a path (no ``/``, ``\\``, ``..``), a markup string (``<script>``),
a spreadsheet formula (no leading ``=``, ``+``, ``-``, ``@``) or a number a spreadsheet
would rewrite (``0042`` -> 42; a JSON integer is refused as well). A name written as one
token ("JohnSmith") cannot be told from a pseudonym by its form: the clinic's
pseudonymisation is trusted.

:func:`csv_cell` guards every text cell elltio writes into a CSV table anyway.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from elltio.capture.errors import SessionError

#: A name: a letter, then letters, digits, ``_`` or ``-``; 1 to 64 characters.
NAME_RULE = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,63}")
RULE_TEXT = "letters, digits, '_' or '-', starting with a letter, 1 to 64 characters"
#: The names ``session.json`` and a fit document's sessions may carry, and what each is.
NAME_FIELDS = {"patient_id": "patient ID", "session_id": "session ID", "exercise": "exercise name"}
_EXAMPLES = {"patient ID": "P0042", "session ID": "S0001", "exercise name": "exercise1"}
#: A cell starting with one of these is read as a formula by spreadsheets.
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def validate_name(value: Any, what: str = "patient ID", where: str = "") -> str:
    """Check a name against the one rule (:data:`NAME_RULE`) and return it.

    Parameters
    ----------
    value
        The name as read (a JSON value, a CSV cell, a command-line argument).
    what
        What the name is, for the message ("patient ID", "exercise name", ...).
    where
        The file and field it was read from, or the option (``"--patient"``).

    Raises
    ------
    SessionError
        When ``value`` is not a string or does not follow the rule.
    """
    if isinstance(value, str) and NAME_RULE.fullmatch(value):
        return value
    shown = repr(value) if isinstance(value, str) else f"{type(value).__name__} {value!r}"
    if len(shown) > 80:
        shown = shown[:77] + "..."
    prefix = f"{where}: " if where else ""
    extra = ", never a name" if what == "patient ID" else ""
    raise SessionError(
        f"{prefix}{what} {shown}: expected a pseudonymous token of {RULE_TEXT} "
        f"(no spaces, e.g. {_EXAMPLES.get(what, 'P0042')}){extra}"
    )


def validate_patient_id(patient_id: Any, where: str = "") -> str:
    """:func:`validate_name` for a patient ID."""
    return validate_name(patient_id, "patient ID", where)


def validate_exercise(exercise: Any, where: str = "") -> str:
    """:func:`validate_name` for an exercise name."""
    return validate_name(exercise, "exercise name", where)


def check_names(meta: Mapping[str, Any], source: str) -> None:
    """Check the names a ``session.json`` or a fit document's session carries.

    Absent or ``null`` names are allowed (a session without a patient ID); any other
    value must follow the rule. ``source`` is the file, for the message.

    Raises
    ------
    SessionError
        Naming the file, the field, the rule and the value found.
    """
    for key, what in NAME_FIELDS.items():
        value = meta.get(key)
        if value is not None:
            validate_name(value, what, f"{source}: field {key!r}")


def csv_cell(value: Any) -> Any:
    """A value safe in a CSV cell: text a spreadsheet would run as a formula is quoted.

    Text starting with ``=``, ``+``, ``-``, ``@`` (or a tab / carriage return) gets a
    leading apostrophe, the spreadsheets' own "this is text" mark (OWASP's advice);
    numbers, ``None`` and other text are returned unchanged. With valid names this never
    triggers: it guards paths and free text (reasons) in the same tables.
    """
    if isinstance(value, str) and value.startswith(FORMULA_START):
        return "'" + value
    return value


def csv_text(frame: Any, **kwargs: Any) -> str:
    """``frame.to_csv(index=False, **kwargs)`` with every text cell through :func:`csv_cell`.

    ``frame`` is a :class:`pandas.DataFrame`; column names are guarded as well.
    """
    from pandas.api.types import is_object_dtype, is_string_dtype

    safe = frame.copy()
    for column in safe.columns:
        if is_object_dtype(safe[column].dtype) or is_string_dtype(safe[column].dtype):
            safe[column] = safe[column].map(csv_cell)
    safe.columns = [csv_cell(str(c)) for c in safe.columns]
    return safe.to_csv(index=False, **kwargs)
