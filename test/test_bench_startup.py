"""The start-up benchmark (tools/bench/startup.py): a real node process timed to its
"running" line, and the report of both settings."""
import math
import os

import pytest

from cbf_filter.tools.bench import startup

pytestmark = pytest.mark.ros  # it starts a node process


def test_a_start_is_timed_to_the_running_line(tmp_path):
    env = dict(os.environ, CBF_FILTER_CACHE_DIR=str(tmp_path / 'cache'))
    took = startup.start_time('mock_arm', env, tmp_path / 'arm.log')
    # nan: no running line within start_time's timeout (a finite time is within it)
    assert math.isfinite(took), (tmp_path / 'arm.log').read_text()
    assert startup.READY['mock_arm'] in (tmp_path / 'arm.log').read_text()
    assert list((tmp_path / 'cache').glob('urdf-*.json'))  # the start went through the cache


def test_the_report_gives_medians_p99s_and_their_ratio():
    res = {'mock_arm': {'off': [2.0, 1.0, 3.0], 'cached': [0.5, 1.0, 1.5]}}
    lines = startup.report(res).splitlines()
    assert lines[1].split() == ['mock_arm', '2.00', '2.98', '1.00', '1.49', '0.50', '0.50']
    assert lines[-1] == 'mean of the median ratios: 0.50'


def test_startup_bench_refuses_an_unknown_node(capsys):
    with pytest.raises(SystemExit):
        startup.main(['--nodes', 'mock_arm,nobody'])
    assert "'nobody' is not one of" in capsys.readouterr().err


def test_the_markdown_tables_of_start_up_and_discovery():
    res = {'mock_arm': {'off': [2.0, 1.0, 3.0], 'cached': [0.5, 1.0, 1.5]}}
    lines = startup.markdown(res).splitlines()
    assert lines[0] == '| node | facts cache off: median / p99 [s] | cached: median / p99 [s] |'
    assert lines[2] == '| mock_arm | 2.00 / 2.98 | 1.00 / 1.49 |'
    from cbf_filter.tools.bench import discovery
    lines = discovery.markdown({'default': [0.03, 2.9, 0.04], 'local': [0.01, 0.1, 0.02]})
    assert '| Fast DDS default (announcements every 3 s) | 0.040 | 2.843 | 1 of 3 |' in lines
    assert '| `fastdds_local.xml` (every 0.25 s) | 0.020 | 0.098 | 0 of 3 |' in lines
