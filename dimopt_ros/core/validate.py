"""Small validators shared by every constructor: each names the field and its value."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .errors import InvalidParameterError


def finite(field: str, value: float) -> float:
    """Return ``value`` as float; raise unless it is a finite real number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(field, value, 'must be a real number') from None
    if not math.isfinite(v):
        raise InvalidParameterError(field, value, 'must be finite')
    return v


def positive(field: str, value: float) -> float:
    """Return ``value`` as float; raise unless finite and > 0."""
    v = finite(field, value)
    if v <= 0.0:
        raise InvalidParameterError(field, value, 'must be > 0')
    return v


def non_negative(field: str, value: float) -> float:
    """Return ``value`` as float; raise unless finite and >= 0."""
    v = finite(field, value)
    if v < 0.0:
        raise InvalidParameterError(field, value, 'must be >= 0')
    return v


def vector3(field: str, value: Sequence[float]) -> tuple[float, float, float]:
    """Return a finite 3-vector as a tuple."""
    arr = np.asarray(value, dtype=float) if _is_numeric(value) else None
    if arr is None or arr.shape != (3,):
        raise InvalidParameterError(field, value, 'must be 3 real numbers')
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(field, list(value), 'must be finite')
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def choice(field: str, value: str, options: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``options``."""
    if value not in options:
        raise InvalidParameterError(field, value, f'must be one of {", ".join(options)}')
    return value


def integer(field: str, value: int, lo: int, hi: int) -> int:
    """Return ``value`` as int within [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidParameterError(field, value, 'must be an integer')
    if not lo <= int(value) <= hi:
        raise InvalidParameterError(field, value, f'must be in [{lo}, {hi}]')
    return int(value)


def _is_numeric(value: object) -> bool:
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True
