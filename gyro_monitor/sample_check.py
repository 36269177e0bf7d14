"""One incoming sample checked: its stamp and two angles parsed and finite, its stamp in order (pure).

Every estimator and the data-only prediction refuse bad data the same way: :func:`read_sample`
parses, :func:`stamp_order` places a stamp against the previous one.  Each caller counts the
refusals under its own counter names.
"""

from __future__ import annotations

import math
from typing import Any, Optional, Sequence, Tuple, Union

__all__ = ["BadSample", "INVALID", "NOT_FINITE", "read_sample", "stamp_order",
           "FIRST", "NEXT", "DUPLICATE", "OUT_OF_ORDER", "RESET"]

#: why :func:`read_sample` refused a sample: it does not parse, or a value is NaN or infinite
INVALID, NOT_FINITE = "invalid", "not_finite"
#: where :func:`stamp_order` places a stamp
FIRST, NEXT, DUPLICATE, OUT_OF_ORDER, RESET = "first", "next", "duplicate", "out_of_order", "reset"


class BadSample(ValueError):
    """A refused sample; ``reason`` is :data:`INVALID` or :data:`NOT_FINITE`."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def read_sample(stamp: Any, positions: Sequence[Any], *, stamp_ns: bool) -> Tuple[Union[int, float], float, float]:
    """``(stamp, angle1, angle2)`` parsed; raises :class:`BadSample`.

    ``stamp_ns``: the stamp is sim time in integer ns (a bool or a non-integral value is
    :data:`INVALID`); otherwise a float (tau) that must be finite.
    """
    try:
        if stamp_ns:
            if isinstance(stamp, bool):
                raise TypeError("bool stamp")
            t: Union[int, float] = int(stamp)
            if t != stamp:
                raise ValueError("stamp is not an integer number of ns")
        else:
            t = float(stamp)
        a1, a2 = float(positions[0]), float(positions[1])
    except (TypeError, ValueError, IndexError, OverflowError):
        raise BadSample(INVALID) from None
    if not (math.isfinite(t) and math.isfinite(a1) and math.isfinite(a2)):
        raise BadSample(NOT_FINITE)
    return t, a1, a2


def stamp_order(last: Optional[float], t: float, reset_after: float) -> str:
    """A stamp against the previous one: :data:`FIRST`, :data:`NEXT` (later), :data:`DUPLICATE`,
    :data:`OUT_OF_ORDER` (earlier by at most ``reset_after``) or :data:`RESET` (earlier by more:
    time jumped back, a replay restarted or the simulation was reset)."""
    if last is None:
        return FIRST
    if t > last:
        return NEXT
    if t == last:
        return DUPLICATE
    return RESET if last - t > reset_after else OUT_OF_ORDER
