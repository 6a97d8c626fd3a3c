"""Checks of caller-given numbers before they are encoded: each wire field has a type, and a value
that is not finite or does not fit it is refused here with a sentence naming it (InvalidArgument),
never as an OverflowError or struct.error from deep inside the encoder."""

from __future__ import annotations

import math
from typing import Any

from .errors import InvalidArgument

F32_MAX = 3.4028234663852886e38  # the largest finite float32
MAX_SECONDS = 1e7  # ~116 days: longer than any wait, far inside what a timer accepts


def finite_number(what: str, value: Any) -> float:
    """``value`` as a finite float, or InvalidArgument."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise InvalidArgument(f"{what}: {value!r} is not a number") from None
    try:
        v = float(value)
    except OverflowError:  # an int beyond float range
        raise InvalidArgument(f"{what}: {value!r} is too large") from None
    if not math.isfinite(v):
        raise InvalidArgument(f"{what}: {value!r} is not a finite number")
    return v


def finite_f32(what: str, value: Any) -> float:
    """``value`` as a finite float that a float32 wire field can carry, or InvalidArgument."""
    v = finite_number(what, value)
    if abs(v) > F32_MAX:
        raise InvalidArgument(f"{what}: {value!r} does not fit a float32 (|x| <= {F32_MAX:.4g})")
    return v


def seconds(what: str, value: Any, *, allow_zero: bool = True) -> float:
    """A duration or time limit in seconds: finite, not negative (or zero), at most MAX_SECONDS."""
    v = finite_number(what, value)
    if v < 0 or (v == 0 and not allow_zero) or v > MAX_SECONDS:
        low = "0" if allow_zero else "more than 0"
        raise InvalidArgument(f"{what} must be {low} .. {MAX_SECONDS:g} seconds, got {value!r}")
    return v
