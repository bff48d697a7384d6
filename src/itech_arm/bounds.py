"""The allowed range of a number (:class:`Range`), in plain Python: the command line builds its parser from these
ranges without importing numpy (``itech-arm --help`` starts in a few tens of milliseconds)."""

from __future__ import annotations

import math
from dataclasses import dataclass


def _g(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class Range:
    """An allowed range of one number, with its unit, checked the same way by the layer that owns the number
    and by the command line that phrases it as a flag.

    >>> force = Range(0.0, 30.0, "N", lo_open=True)
    >>> force.describe()
    'above 0 and at most 30 N'
    >>> force.check(-1.0, "the press force")
    Traceback (most recent call last):
    ...
    ValueError: the press force must be above 0 and at most 30 N, got -1 N
    >>> Range(1, math.inf, "", integer=True).check(2.5, "the count")
    Traceback (most recent call last):
    ...
    ValueError: the count must be a whole number of at least 1, got 2.5
    """

    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def __contains__(self, x: object) -> bool:
        if not isinstance(x, int | float) or not math.isfinite(x):
            return False
        if self.integer and x != int(x):
            return False
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return above and below

    def describe(self) -> str:
        """The range in words, with its unit (finite values only, always)."""
        parts = []
        if math.isfinite(self.lo):
            parts.append(("above " if self.lo_open else "at least ") + _g(self.lo))
        if math.isfinite(self.hi):
            parts.append(("below " if self.hi_open else "at most ") + _g(self.hi))
        if len(parts) == 2 and not self.lo_open and not self.hi_open:
            parts = [f"{_g(self.lo)}-{_g(self.hi)}" if self.lo >= 0 else f"within {_g(self.lo)}..{_g(self.hi)}"]
        text = " and ".join(parts) if parts else "finite"
        if self.integer:
            text = "a whole number of " + text
        return f"{text} {self.unit}".rstrip()

    def check(self, x: float, name: str) -> float:
        """``x`` if it is in the range, else a one-line ValueError naming ``name``, the range and the value."""
        if x not in self:
            got = f"{x:g} {self.unit}".rstrip() if isinstance(x, int | float) else repr(x)
            raise ValueError(f"{name} must be {self.describe()}, got {got}")
        return x
