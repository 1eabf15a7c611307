"""The start-up benchmark (tools/bench/startup.py): real node processes, timed to their
"running" line with the URDF facts cache off and warm."""
import math

import pytest

from cbf_filter.tools.bench import startup

pytestmark = pytest.mark.ros  # it starts node processes


def test_startup_bench_times_both_settings_and_reports_the_ratio():
    res = startup.measure(1, ('mock_arm',), progress=False)
    times = res['mock_arm']
    assert len(times['off']) == len(times['cached']) == 1
    assert all(0.0 < t < 60.0 and math.isfinite(t) for v in times.values() for t in v)
    text = startup.report(res)
    assert text.splitlines()[1].startswith('mock_arm') and 'mean of the median ratios' in text


def test_startup_bench_refuses_an_unknown_node(capsys):
    with pytest.raises(SystemExit):
        startup.main(['--nodes', 'mock_arm,nobody'])
    assert "'nobody' is not one of" in capsys.readouterr().err
