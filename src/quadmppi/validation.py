"""Checks for parameter fields: a bad value is a ValueError naming the field, the value and what is allowed."""
from __future__ import annotations

import math
import numbers


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and type(value).__name__ != "bool_"


def finite(name: str, value, lo: float = -math.inf, hi: float = math.inf, strict: bool = False,
           unit: str = "") -> float:
    """`value` as a float if it is a finite number in [lo, hi] (lo excluded when `strict`)."""
    ok = _is_number(value) and math.isfinite(value) and value <= hi and (value > lo if strict else value >= lo)
    if not ok:
        parts = []
        if math.isfinite(lo):
            parts.append(f"{'>' if strict else '>='} {lo:g}")
        if math.isfinite(hi):
            parts.append(f"<= {hi:g}")
        bound = (" " + " and ".join(parts)) if parts else ""
        raise ValueError(f"{name} = {value!r}: must be a finite number{bound}{' ' + unit if unit else ''}")
    return float(value)


def vector(name: str, value, n: int, lo: float = -math.inf, hi: float = math.inf, strict: bool = False,
           unit: str = "") -> tuple[float, ...]:
    """`value` as a tuple of n floats, each checked as `finite(f"{name}[i]", …)`."""
    try:
        vals = tuple(value)
    except TypeError:
        vals = None
    if vals is None or len(vals) != n or isinstance(value, (str, bytes)):
        raise ValueError(f"{name} = {value!r}: must be {n} numbers{' [' + unit + ']' if unit else ''}")
    return tuple(finite(f"{name}[{i}]", v, lo, hi, strict, unit) for i, v in enumerate(vals))


def flag(name: str, value) -> bool:
    """`value` if it is a bool."""
    if not isinstance(value, bool):
        raise ValueError(f"{name} = {value!r}: must be true or false")
    return value
