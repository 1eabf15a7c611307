"""Parameter declaration and validation shared by the nodes.

Each node lists its parameters as :class:`Param` specs (name, default, unit,
range, choices, whether it may change at run time). :func:`declare` declares
them all with a ``ParameterDescriptor`` (type, ``FloatingPointRange`` /
``IntegerRange``, the unit in the description, ``read_only``) and validates
the start-up values; an invalid value raises :class:`StartupError` with one
line naming the parameter. :func:`check` validates one value,
:func:`dynamic_changes` a batch of run-time changes, :func:`loosens` tells
whether a run-time change goes against a parameter's ``stricter`` direction,
and :func:`markdown_table` renders the docs' tables.

The process (``main``, the zero command on exit) is in
:mod:`cbf_filter.nodes.process`; which robot and scene a node runs in
:mod:`cbf_filter.nodes.robot_config`.
"""
from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass
from typing import Any, Sequence

from cbf_filter.core.methods.checks import Check, Choice, Number

# The ROS message types are imported where a descriptor is made (Param.ptype,
# Param.descriptor): the specs, their checks and the run-time policy need no ROS.
_SCALAR_TYPES = {bool: 'bool', int: 'int', float: 'double', str: 'string'}
_ARRAY_TYPES = {str: 'string[]', float: 'double[]'}
#: type name -> (rcl_interfaces ParameterType constant, the words for an error line)
_TYPE_INFO = {
    'bool': ('PARAMETER_BOOL', 'a bool'),
    'int': ('PARAMETER_INTEGER', 'an integer'),
    'double': ('PARAMETER_DOUBLE', 'a double (write 1.0, not 1)'),
    'string': ('PARAMETER_STRING', 'a string'),
    'string[]': ('PARAMETER_STRING_ARRAY', 'a list of strings'),
    'double[]': ('PARAMETER_DOUBLE_ARRAY', 'a list of doubles'),
}


class StartupError(Exception):
    """A node cannot start; the message is one line naming the cause."""


@dataclass(frozen=True)
class Param:
    """One parameter. ``lo``/``hi`` bound numbers (``open_lo``/``open_hi``
    make the bound exclusive); ``choices`` restricts strings; ``dynamic``
    parameters may change at run time, all others are read-only.

    ``stricter`` (dynamic parameters of a safety component): the direction
    in which a change tightens it, ``'lower'`` or ``'higher'`` for numbers;
    for choices the levels from weakest to strictest, values of one level
    joined by ``'|'`` (neither is stricter than the other). See
    :func:`loosens`."""

    name: str
    default: Any
    description: str
    unit: str = ''
    lo: float | None = None
    hi: float | None = None
    _: KW_ONLY  # the flags and the rest by name: Param(..., open_lo=True), never a bare True
    open_lo: bool = False
    open_hi: bool = False
    choices: tuple[str, ...] = ()
    dynamic: bool = False
    array: type | None = None  # element type for list parameters (str or float)
    stricter: str | tuple[str, ...] = ''

    def stricter_text(self) -> str:
        """The tightening direction in words, for the docs ('' if none)."""
        if isinstance(self.stricter, tuple):
            levels = ['{' + level.replace('|', ', ') + '}' if '|' in level else level
                      for level in self.stricter]
            return ' < '.join(levels) + (' (in braces: neither is stricter)'
                                         if any('|' in lv for lv in self.stricter) else '')
        return f'{self.stricter} is stricter' if self.stricter else ''

    @property
    def type_name(self) -> str:
        """'bool', 'int', 'double', 'string', 'string[]' or 'double[]'."""
        if self.array is not None:
            return _ARRAY_TYPES[self.array]
        return _SCALAR_TYPES[type(self.default)]

    @property
    def ptype(self) -> int:
        """The ``rcl_interfaces/ParameterType`` constant."""
        from rcl_interfaces.msg import ParameterType
        return getattr(ParameterType, _TYPE_INFO[self.type_name][0])

    def range_text(self, sep: str = ' | ') -> str:
        if self.choices:
            return sep.join(self.choices)
        if self.lo is None and self.hi is None:
            return ''
        left = '(' if self.open_lo or self.lo is None else '['
        right = ')' if self.open_hi or self.hi is None else ']'
        lo = '-inf' if self.lo is None else _num(self.lo)
        hi = 'inf' if self.hi is None else _num(self.hi)
        return f'{left}{lo}, {hi}{right}'

    def descriptor(self):
        """The ``rcl_interfaces/ParameterDescriptor`` the node declares it with."""
        from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                        ParameterType)
        desc = self.description + (f' [{self.unit}]' if self.unit else '')
        d = ParameterDescriptor(name=self.name, type=self.ptype, description=desc,
                                read_only=not self.dynamic,
                                additional_constraints=self.range_text())
        # rclpy only knows closed, finite ranges; open ends are checked by check().
        if self.ptype == ParameterType.PARAMETER_DOUBLE and self.lo is not None \
                and self.hi is not None:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(self.lo), to_value=float(self.hi), step=0.0)]
        if self.ptype == ParameterType.PARAMETER_INTEGER and self.lo is not None \
                and self.hi is not None:
            d.integer_range = [IntegerRange(from_value=int(self.lo), to_value=int(self.hi),
                                            step=1)]
        return d


def from_check(name: str, default: Any, description: str, unit: str, check: Check, *,
               within: tuple[float, float] | None = None, **kw: Any) -> Param:
    """The :class:`Param` of a core record's field whose values ``check``
    (:mod:`cbf_filter.core.methods.checks`) declares: its range or choices are the
    core's, not written again.

    Args:
        check: the field's entry of the record's table (e.g. ``FILTER_CHECKS``).
        within: the node's own closed operating range ``[lo, hi]``, narrower
            than the core's (rclpy knows only finite, closed ranges); the
            parameter accepts the intersection of the two.
        kw: the rest of :class:`Param` (``dynamic``, ``stricter``, ...).
    Returns:
        The spec; the core still checks the value again when it builds the record."""
    if isinstance(check, Choice):
        return Param(name, default, description, unit, choices=check.options, **kw)
    assert isinstance(check, Number)
    lo, hi, open_lo, open_hi = check.lo, check.hi, check.lo_open, check.hi_open
    if check.zero and check.integer and lo == 1 and not open_lo:
        lo = 0  # integers: 0 or [1, ...] is [0, ...]
    elif check.zero:
        raise ValueError(f'{name}: a range with a separate 0 has no Param form')
    if within is not None:
        if lo is None or within[0] > lo:
            lo, open_lo = within[0], False
        if hi is None or within[1] < hi:
            hi, open_hi = within[1], False
    return Param(name, default, description, unit, lo, hi, open_lo=open_lo, open_hi=open_hi, **kw)


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e12 else f'{v:g}'


def check(spec: Param, value: Any, strict: bool = False) -> str | None:
    """Why ``value`` is not acceptable for ``spec`` (None if it is).

    ``strict``: an integer is not accepted for a double (as rclpy does)."""
    name = spec.name
    if spec.array is not None:
        if not isinstance(value, (list, tuple)) or not all(
                isinstance(v, spec.array) for v in value):
            return f"parameter '{name}' must be {_TYPE_INFO[spec.type_name][1]}, got {value!r}"
        if spec.array is float and not all(math.isfinite(v) for v in value):
            return f"parameter '{name}' must contain finite numbers, got {list(value)!r}"
        return None
    want = type(spec.default)
    if not strict and want is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, want) or (want is int and isinstance(value, bool)):
        return f"parameter '{name}' must be {_TYPE_INFO[spec.type_name][1]}, got {value!r}"
    if spec.choices and value not in spec.choices:
        return f"parameter '{name}' must be one of {', '.join(spec.choices)}, got {value!r}"
    if want in (int, float):
        if want is float and not math.isfinite(value):
            return f"parameter '{name}' must be finite, got {value!r}"
        bad = ((spec.lo is not None and (value < spec.lo or (spec.open_lo and value == spec.lo)))
               or (spec.hi is not None and (value > spec.hi
                                            or (spec.open_hi and value == spec.hi))))
        if bad:
            unit = f' {spec.unit}' if spec.unit and spec.unit != '1' else ''
            return f"parameter '{name}' must be in {spec.range_text()}{unit}, got {value!r}"
    return None


def declare(node, specs: Sequence[Param]) -> dict[str, Any]:
    """Declare every spec on ``node`` and return the validated start-up values.

    Raises :class:`StartupError` (one line) on a wrong type or value."""
    from rclpy.exceptions import ParameterException

    values: dict[str, Any] = {}
    overrides = getattr(node, '_parameter_overrides', {})
    for spec in specs:
        try:
            if spec.array is not None and not spec.default:
                # An empty list has no inferable type: give the type explicitly.
                from rclpy.parameter import Parameter
                ptype = (Parameter.Type.STRING_ARRAY if spec.array is str
                         else Parameter.Type.DOUBLE_ARRAY)
                p = node.declare_parameter(spec.name, ptype, spec.descriptor())
                values[spec.name] = list(p.value) if p.value is not None else []
            else:
                p = node.declare_parameter(spec.name, spec.default, spec.descriptor())
                values[spec.name] = p.value
        except ParameterException:
            given = overrides.get(spec.name)
            given = given.value if given is not None else None
            raise StartupError(check(spec, given, strict=True) or
                               f"parameter '{spec.name}' has an invalid value {given!r}") from None
        if spec.array is not None:
            values[spec.name] = list(values[spec.name] or [])
        reason = check(spec, values[spec.name])
        if reason:
            raise StartupError(reason)
    return values


def dynamic_changes(specs: Sequence[Param], params) -> tuple[dict[str, Any], str | None]:
    """Validate a batch of runtime changes (``rclpy.Parameter`` list).

    Returns ``(changes, None)`` or ``({}, reason)``. Read-only parameters are
    refused by rclpy itself (their descriptor says so); so are the ones not
    in ``specs`` (``use_sim_time`` would swap the clock under the node)."""
    by_name = {s.name: s for s in specs}
    changes: dict[str, Any] = {}
    for p in params:
        spec = by_name.get(p.name)
        if spec is None:
            return {}, f"parameter '{p.name}' cannot change at run time"
        if not spec.dynamic:
            return {}, f"parameter '{p.name}' is read-only at run time"
        reason = check(spec, p.value)
        if reason:
            return {}, reason
        changes[p.name] = float(p.value) if isinstance(spec.default, float) else p.value
    return changes, None


def loosens(spec: Param, old: Any, new: Any) -> str | None:
    """Why changing ``spec`` from ``old`` to ``new`` loosens the component
    (None: the same or stricter). A change between values of one level of a
    choice order, or of a parameter without a direction, counts as loosening:
    only a change known to tighten is one."""
    if old == new:
        return None
    s, name = spec.stricter, spec.name
    if isinstance(s, tuple):
        level = {v: i for i, lv in enumerate(s) for v in lv.split('|')}
        if level.get(new, -1) > level.get(old, len(s)):
            return None
    elif (s == 'lower' and new < old) or (s == 'higher' and new > old):
        return None
    order = f' ({spec.stricter_text()})' if s else ''
    return f"parameter '{name}': {value_text(old)} -> {value_text(new)} is not stricter{order}"


def value_text(v: Any) -> str:
    """A parameter value for a message: 0.2, 100, passthrough."""
    return _num(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)


def markdown_table(specs: Sequence[Param]) -> str:
    """The README table of a node's parameters."""
    rows = ['| name | type | default | unit | range | runtime | description |',
            '|---|---|---|---|---|---|---|']
    for s in specs:
        t = s.type_name
        default = repr(s.default) if isinstance(s.default, str) else str(s.default)
        if isinstance(s.default, bool):
            default = str(s.default).lower()
        rows.append(f'| `{s.name}` | {t} | `{default}` | {s.unit or "-"} | '
                    f'{s.range_text(", ") or "-"} | {_runtime_text(s)} | '
                    f'{s.description} |')
    return '\n'.join(rows)


def _runtime_text(s: Param) -> str:
    if not s.dynamic:
        return 'no'
    return f'yes; {s.stricter_text()}' if s.stricter else 'yes'
