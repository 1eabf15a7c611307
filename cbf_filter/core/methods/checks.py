"""Declared value checks for configuration records: :class:`Number` (a range,
optionally integer, optionally with an "off" value 0) and :class:`Choice`
(one of a set of strings), and :func:`first_violation` over a table of them.

A record declares its table once (field name -> check, in the order the
fields are checked) and its ``validate`` reports the first field that fails,
as ``"<field>: must be <what>, got <value>"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Union


@dataclass(frozen=True)
class Number:
    """A finite real (``integer``: an ``int``) in the range from ``lo`` to
    ``hi`` (None: unbounded), each end open or closed; ``zero`` also accepts
    0 (a field whose 0 means "off" or "automatic"). ``bool`` is never a number."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False
    zero: bool = False

    def accepts(self, v: Any) -> bool:
        if isinstance(v, bool) or not isinstance(v, int if self.integer else (int, float)):
            return False
        if not math.isfinite(v):
            return False
        if self.zero and v == 0:
            return True
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        return not (self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi))

    def describe(self) -> str:
        """What the value must be, e.g. ``'a finite number in (0, 1]'``."""
        what = "an integer" if self.integer else "a finite number"
        if self.lo is not None and self.hi is not None:
            rng = f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"
            text = f"{what} in {rng}"
        elif self.lo is not None:
            text = f"{what} {'>' if self.lo_open else '>='} {self.lo:g}"
        elif self.hi is not None:
            text = f"{what} {'<' if self.hi_open else '<='} {self.hi:g}"
        else:
            text = what
        return f"0 or {text}" if self.zero else text


@dataclass(frozen=True)
class Choice:
    """One of ``options`` (strings)."""

    options: tuple[str, ...]

    def accepts(self, v: Any) -> bool:
        return isinstance(v, str) and v in self.options

    def describe(self) -> str:
        return f"one of {', '.join(self.options)}"


Check = Union[Number, Choice]


def first_violation(record: Any, table: Mapping[str, Check]) -> ValueError | None:
    """The error for the first field of ``table`` (in its order) whose value on
    ``record`` the check refuses, or None when every field passes."""
    for name, check in table.items():
        value = getattr(record, name)
        if not check.accepts(value):
            return ValueError(f"{name}: must be {check.describe()}, got {value!r}")
    return None
