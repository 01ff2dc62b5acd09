"""Argument validators shared by the package: each returns the value or raises ``InvalidArgumentError``.

``InvalidArgumentError`` is both a ``ValueError`` and a ``TypeError`` (``errors.py``), so a wrong type
and a value out of range are caught by either clause.  The messages name the argument and the
allowed range; tests match them.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

from .errors import InvalidArgumentError

#: Most digits of an integer quoted in a message; a longer one is described by its number of digits (its
#: ``repr`` would fill the message, or be refused by Python's limit on ``int`` to ``str`` conversions).
MAX_SHOWN_DIGITS = 40


def shown(value: Any) -> str:
    """``repr(value)`` for a message, or ``"an integer of 401 digits"`` for a huge integer."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        n = abs(int(value))
        if n >= 10**MAX_SHOWN_DIGITS:
            digits = math.floor(math.log10(n)) + 1
            return f"{'a negative' if value < 0 else 'an'} integer of {digits} digits"
    return repr(value)


def check_real(name: str, value: Any, low: float, high: float, *, low_open: bool) -> float:
    """Return ``value`` as float, or raise ``ValueError`` naming ``name`` and the range (a real number
    too large for a float, such as ``10**400``, is out of range too)."""
    bracket = "(" if low_open else "["
    allowed = f"{name} must be a finite real number in {bracket}{low:g}, {high:g}]"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidArgumentError(f"{allowed}; got {shown(value)} of type {type(value).__name__}")
    try:
        value = float(value)
    except OverflowError:
        raise InvalidArgumentError(f"{allowed}; got {shown(value)}") from None
    if not math.isfinite(value):
        raise InvalidArgumentError(f"{allowed}; got {value!r}")
    if value < low or (low_open and value == low) or value > high:
        raise InvalidArgumentError(f"{allowed}; got {value!r}")
    return value


def check_int(name: str, value: Any, low: int, high: int) -> int:
    """Return ``value`` as int, or raise ``ValueError`` naming ``name`` and the range."""
    allowed = f"{name} must be an integer in [{low}, {high}]"
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InvalidArgumentError(f"{allowed}; got {value!r} of type {type(value).__name__}")
    value = int(value)
    if not low <= value <= high:
        raise InvalidArgumentError(f"{allowed}; got {shown(value)}")
    return value


def check_range(name: str, value: Any, low: float, high: float, *, open_low: bool) -> tuple[float, float]:
    """Return a pair ``(lo, hi)`` of reals in the range with ``lo <= hi``, or raise ``ValueError``."""
    if (not isinstance(value, (tuple, list)) or len(value) != 2
            or not all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in value)):
        raise InvalidArgumentError(f"{name} must be a pair (low, high) of real numbers; got {value!r}")
    lo = check_real(f"{name}[0]", value[0], low, high, low_open=open_low)
    hi = check_real(f"{name}[1]", value[1], low, high, low_open=open_low)
    if not lo <= hi:
        raise InvalidArgumentError(f"{name} must satisfy low <= high; got {value!r}")
    return (lo, hi)
