"""``cbf-filter demo --obstacles cloud --record`` and ``refilter --check`` on
that bag: the filter saw only mock_camera's cloud of one_ball's ball (the true
clearance, from the exact ball, stays >= 0), the default recording holds the
cloud topic (the run_info's ``cloud`` role), and every tick re-runs exactly
from the recorded clouds and tick records; without the clouds the replay
differs (the cloud decided ticks).
"""
import numpy as np
import pytest

from cbf_filter.tools import bag as bagmod
from bagtable import refilter_figures
from test_bag_replay import TICK_INPUT, _series


@pytest.fixture(scope='module')
def cloud_bag(tmp_path_factory):
    from cbf_filter.tools.demo import DemoSetup, run
    d = tmp_path_factory.mktemp('cloud_demo')
    res = run('one_ball', 'sampled_cbf', duration=12.0, out_dir=d, progress=False,
              record=str(d / 'run.mcap'), setup=DemoSetup(obstacles='cloud'))
    logs = {n: open(p).read()[-2000:] for n, p in res.logs.items()}
    assert not res.error, (res.error, logs)
    assert res.ticks > 300, res
    return d / 'run.mcap', res


def test_the_demo_with_only_the_cloud_does_not_collide(cloud_bag):
    _, res = cloud_bag
    print(f'\n--obstacles cloud: min true clearance {res.min_clearance_mm:.1f} mm, goal '
          f'{res.goal_reached}, tick median/p99 {res.tick_median_ms:.2f}/{res.tick_p99_ms:.2f} ms')
    assert res.min_clearance_mm >= 0.0, res


def test_refilter_is_exact_with_the_clouds_and_differs_without(cloud_bag, capsys, monkeypatch):
    path, _ = cloud_bag
    from cbf_filter.core.filter import runinfo
    from cbf_filter.tools.bag.reader import Bag
    assert Bag(path).topics()['/points'].count > 20  # recorded by default (its role)
    _, rows = _series(path, TICK_INPUT)
    col = len(runinfo.TICK_SCALARS) + 5 * 7  # cloud_stamp, after the scalars and 5 vectors
    used = np.isfinite(rows[:, col])
    assert used.mean() > 0.5, used.mean()
    assert bagmod.main('refilter', [str(path), '--check', '--tolerance', '1e-9']) == 0
    out = capsys.readouterr().out
    same = refilter_figures(out)
    assert same['max'] <= 1e-9 and same['beyond'] == 0, out
    assert 'clouds named by the tick records, read from /points' in out, out
    # The same replay with the clouds withheld: ticks come out otherwise.
    from cbf_filter.tools.bag import refilter_cloud
    monkeypatch.setattr(refilter_cloud.CloudReplay, 'apply', lambda self, filt, r: True)
    assert bagmod.main('refilter', [str(path), '--check', '--tolerance', '1e-9']) == 1
    blind = refilter_figures(capsys.readouterr().out)
    print(f'\nrefilter with the clouds: {same}; without: {blind}')
    assert blind['beyond'] > 10, blind
