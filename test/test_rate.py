"""200 Hz as a configuration: ``cbf-filter demo --rate``, the node's validity and deadline
scaled by the period, and the closed loop at ``rate_hz: 200``."""
import numpy as np
import pytest

from cbf_filter.core.paths import scene_path
from cbf_filter.core.filter.safety_filter import FilterConfig
from cbf_filter.core.obstacles.scene import load_scene
from cbf_filter.nodes.filter_params import SPECS, validity
from cbf_filter.tools import cli, demo
from cbf_filter.tools.bench import SCENE_FILTER_DEFAULTS
from cbf_filter.tools.bench.runner import TrialOptions, load_robot_for, run_trial


def _param(cmd: list[str], name: str) -> str | None:
    """The value of ``-p name:=value`` on a node's command line (None: not set)."""
    vals = [cmd[i + 1].split(':=', 1)[1] for i, a in enumerate(cmd[:-1])
            if a == '-p' and cmd[i + 1].startswith(name + ':=')]
    return vals[-1] if vals else None


def test_demo_rate_sets_the_filters_and_the_arms_rate(tmp_path):
    """``--rate 200``: filter_node and mock_arm tick at 200 Hz, the follower keeps
    its own rate; without it no node's rate is overridden."""
    spath = scene_path('window')
    cmds = demo._commands(spath, tmp_path, {}, 'sampled_cbf', 'trajectory', 'scene', None, None,
                          200.0)
    assert _param(cmds['filter_node'], 'rate_hz') == '200.0'
    assert _param(cmds['mock_arm'], 'rate_hz') == '200.0'
    assert _param(cmds['waypoint_follower'], 'rate_hz') is None
    plain = demo._commands(spath, tmp_path, {}, 'sampled_cbf', 'trajectory', 'scene', None, None)
    assert all(_param(c, 'rate_hz') is None for c in plain.values())


def test_cli_demo_passes_the_rate_and_refuses_one_out_of_range(monkeypatch, capsys):
    """``cbf-filter demo --rate`` reaches run_demo; a rate outside filter_node's
    ``rate_hz`` range is one error line naming the option (exit 2)."""
    seen = {}
    monkeypatch.setattr(demo, 'run_demo', lambda **kw: seen.update(kw) or 0)
    assert cli.main(['demo', '--rate', '200', '--duration', '1']) == 0
    assert seen['setup'].rate_hz == 200.0
    hi = SPECS['rate_hz'].hi
    with pytest.raises(SystemExit) as exc:
        cli.main(['demo', '--rate', str(2 * hi)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and '--rate' in err[0] and f'{hi:g}' in err[0]


@pytest.mark.parametrize('rate', [100.0, 200.0])
def test_validity_and_budget_follow_the_period(rate):
    """The node's default validity is 1.5 periods and its deadline a fraction of
    the period, so at 200 Hz both halve (7.5 ms and 0.6 x 5 ms)."""
    p = {'command_validity': 0.0, 'rate_hz': rate}
    assert validity(p) == pytest.approx(1.5 / rate)
    cfg = FilterConfig(rate_hz=rate, command_validity=validity(p)).validate()
    assert cfg.horizon == pytest.approx(1.5 / rate)
    assert SPECS['tick_budget'].default * cfg.dt == pytest.approx(SPECS['tick_budget'].default / rate)


def test_window_closed_loop_at_200_hz_reaches_the_goal_without_contact():
    """The bench's window trial at ``rate_hz: 200`` (twice the ticks, each ball
    half the radius) reaches the goal, never touches, and builds barriers."""
    sc = load_scene(scene_path('window'))
    robot = load_robot_for(sc)
    cfg = FilterConfig(**{**SCENE_FILTER_DEFAULTS['window'], 'rate_hz': 200.0}).validate()
    res, ticks = run_trial(robot, sc, cfg, 0, options=TrialOptions(keep_trace=False))
    assert res.success and not res.collided, (res.success, res.min_clearance_m)
    assert len(ticks) > 2000  # (about 15 s of 5 ms ticks)
    assert len(res.constructed_ms) > 0 and np.all(np.isfinite(res.constructed_ms))
