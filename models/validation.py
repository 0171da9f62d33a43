"""Validation of configuration fields: one place for the checks every frozen config repeats.

`require_number(owner, name, value, ...)` raises ValueError("Owner.name must be ...") naming the field
(never assert: asserts vanish under python -O).
"""

from __future__ import annotations

import math


def require_number(owner: str, name: str, value: object, *, minimum: float | None = None,
                   strict: bool = False, maximum: float | None = None) -> float:
    """A finite real (bool is not a number) within [minimum, maximum] ((minimum, ...] when strict) -> value."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be a finite number, got {value!r}")
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        raise ValueError(f"{owner}.{name} must be {'>' if strict else '>='} {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{owner}.{name} must be <= {maximum}, got {value!r}")
    return float(value)
