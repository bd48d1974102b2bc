"""Identifiers that become file names or are copied into every message: run ids and path
ids. One safe name component: letters, digits, ``_``, ``-`` and ``.``, not starting with
``.`` or ``-``, 1 to :data:`MAX_ID` characters. ROS-free.
"""
from __future__ import annotations

import re

from ..core.errors import InvalidParameterError

MAX_ID = 64
_ID = re.compile(r'[A-Za-z0-9_][A-Za-z0-9_.-]*')
ID_RULE = (f"1 to {MAX_ID} characters of letters, digits, '_', '-' and '.', not starting "
           "with '.' or '-'")


def is_safe_id(text: object) -> bool:
    return (isinstance(text, str) and 0 < len(text) <= MAX_ID
            and _ID.fullmatch(text) is not None)


def safe_id(field: str, text: object) -> str:
    """``text`` if it is a safe identifier; else InvalidParameterError naming ``field``
    (the value shown cut to 80 characters)."""
    if is_safe_id(text):
        return text          # type: ignore[return-value]
    shown = text if not isinstance(text, str) or len(text) <= 80 else \
        text[:77] + f'... ({len(text)} characters)'
    raise InvalidParameterError(field, shown, f'must be {ID_RULE}')
