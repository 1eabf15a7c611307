"""cbf_filter.tools.bench.compare: the figures it prints from a worker's result."""
import math

import numpy as np
import pytest

from cbf_filter.tools.bench.compare import figures, format_rows, median_figures


def _result(built, tick_median=0.3, tick_p99=9.0):
    return {"tree": "/x/cbf_filter/__init__.py", "built": built, "success": 3, "collided": 0,
            "trials": 3, "summary": {"tick_ms_median": tick_median, "tick_ms_p99": tick_p99,
                                     "min_clearance_m": 0.00135}}


def test_figures_are_the_constructed_tick_statistics():
    built = list(np.linspace(1.0, 10.0, 200))
    f = figures(_result(built))
    assert f["built_median"] == pytest.approx(np.median(built))
    assert f["built_p99"] == pytest.approx(np.percentile(built, 99))
    assert f["built_n"] == 200 and f["ok"] == "3/3" and f["coll"] == "0/3"
    assert f["min_mm"] == pytest.approx(1.35)
    empty = figures(_result([]))
    assert math.isnan(empty["built_median"]) and empty["built_n"] == 0


def test_rounds_report_the_median_of_each_figure():
    runs = [figures(_result([1.0, 2.0, 3.0], 0.3, 9.0)),
            figures(_result([5.0, 6.0, 7.0], 0.5, 20.0)),
            figures(_result([2.0, 3.0, 4.0], 0.4, 10.0))]
    m = median_figures(runs)
    assert m["built_median"] == 3.0 and m["tick_median"] == 0.4 and m["tick_p99"] == 10.0
    assert m["rounds"] == 3
    table = format_rows([("window", "current", m)])
    assert "| window | current | 3.00 |" in table and "3/3" in table


def test_cpu_time_figures_when_the_worker_measured_them():
    res = _result([9.0, 9.0, 9.0])
    res["cpu_built"] = [1.0, 2.0, 3.0]
    res["cpu_all"] = [0.1] * 99 + [3.0]
    f = figures(res)
    assert f["cpu_built_median"] == 2.0 and f["built_median"] == 9.0
    assert f["cpu_tick_median"] == pytest.approx(0.1)
    assert f["cpu_tick_p99"] == pytest.approx(np.percentile(res["cpu_all"], 99))
    assert "| window | current | 2.00 |" in format_rows([("window", "current", f)], "cpu")
    assert "| window | current | 9.00 |" in format_rows([("window", "current", f)])
    # A worker of an older tree without CPU figures: NaN, not an error.
    assert math.isnan(figures(_result([1.0]))["cpu_built_p99"])
