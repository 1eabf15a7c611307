"""filter_node's FilterConfig parameters take their ranges and choices from
the core's table (FILTER_CHECKS): the node never accepts a value the core
refuses, and where it narrows the range (rclpy needs finite, closed ranges)
it says so with ``within``."""
from __future__ import annotations

import pytest

from cbf_filter.core.methods.checks import Choice, Number
from cbf_filter.core.filter.safety_filter import FILTER_CHECKS
from cbf_filter.nodes.filter_params import SPECS
from cbf_filter.nodes.params import check, from_check

CONFIG_PARAMS = [name for name in SPECS if name in FILTER_CHECKS]


def probes(spec) -> list:
    """Values at and around the spec's bounds (and its choices, and one more)."""
    if spec.choices:
        return [*spec.choices, 'no_such_choice']
    out = [0, 1, -1, 1e9, -1e9]
    for b in (spec.lo, spec.hi):
        if b is not None:
            eps = 1 if isinstance(spec.default, int) else 1e-9
            out += [b, b - eps, b + eps]
    return [type(spec.default)(v) if not isinstance(v, str) else v for v in out]


def test_the_filter_parameters_are_the_core_fields():
    assert len(CONFIG_PARAMS) >= 20


@pytest.mark.parametrize('name', CONFIG_PARAMS)
def test_the_node_accepts_nothing_the_core_refuses(name):
    spec, core = SPECS[name], FILTER_CHECKS[name]
    for v in probes(spec):
        if check(spec, v) is None:
            assert core.accepts(v), (name, v)


@pytest.mark.parametrize('name', CONFIG_PARAMS)
def test_choices_are_the_cores(name):
    core = FILTER_CHECKS[name]
    if isinstance(core, Choice):
        assert SPECS[name].choices == core.options


def test_within_narrows_and_keeps_open_ends():
    spec = from_check('k', 1.0, 'gain', '1/s', Number(lo=0.0, lo_open=True), within=(0.0, 1e6))
    assert (spec.lo, spec.hi, spec.open_lo, spec.open_hi) == (0.0, 1e6, True, False)
    spec = from_check('r', 10.0, 'rate', 'Hz', Number(lo=0.0, lo_open=True), within=(1.0, 1e3))
    assert (spec.lo, spec.open_lo) == (1.0, False)
    assert check(spec, 0.5) is not None and check(spec, 1.0) is None


def test_integer_zero_or_range_is_one_closed_range():
    spec = from_check('n', 0, 'count', '', Number(lo=1, hi=10, integer=True, zero=True))
    assert (spec.lo, spec.hi) == (0, 10)
    with pytest.raises(ValueError, match='x: a range with a separate 0'):
        from_check('x', 0.0, 'x', '', Number(lo=1.0, zero=True))

