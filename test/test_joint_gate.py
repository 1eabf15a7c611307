"""JointStateGate, without ROS: repeats, stamps running backwards, jumps and
their confirmation (the node tests see only what a loaded machine lets them)."""
import re

import numpy as np
import pytest

from cbf_filter.nodes.inputs import InputError
from cbf_filter.nodes.joint_gate import JointStateGate

MS = 1_000_000  # ns


def gate(confirm: int = 3) -> JointStateGate:
    return JointStateGate(['a', 'b'], [1.0, 1.0], [False, False], max_jump=0.2, timeout=0.1,
                          confirm=confirm)


def test_small_steps_accepted_repeats_are_not_new():
    g = gate()
    assert g.check(np.zeros(2), 10 * MS, 0.0)
    assert g.check(np.array([0.01, 0.0]), 20 * MS, 0.01)
    assert not g.check(np.array([0.01, 0.0]), 20 * MS, 0.02)  # same stamp: a repeat
    assert np.allclose(g.q, [0.01, 0.0])


def test_a_jump_is_refused_until_confirm_consistent_messages():
    g = gate()
    g.check(np.zeros(2), 10 * MS, 0.0)
    jumped = np.array([1.0, 0.0])
    for k, t in enumerate((0.01, 0.02), start=1):
        with pytest.raises(InputError, match=rf"'a' moved \+1.000 rad .* \({k} so far\)"):
            g.check(jumped, int((t + 0.01) * 1e9), t)
        assert np.allclose(g.q, 0.0)  # the baseline stays
    assert g.check(jumped, 40 * MS, 0.03)  # the third agrees: the new baseline
    assert np.allclose(g.q, jumped)
    assert g.check(np.array([1.01, 0.0]), 50 * MS, 0.04)


def test_alternating_jumps_are_never_confirmed():
    g = gate()
    g.check(np.zeros(2), 10 * MS, 0.0)
    for k in range(10):
        q = np.array([1.0 if k % 2 else -1.0, 0.0])
        with pytest.raises(InputError, match=r"\(1 so far\)"):
            g.check(q, (20 + 10 * k) * MS, 0.01 * (k + 1))
    assert np.allclose(g.q, 0.0)


def test_a_stamp_running_backwards_is_refused():
    g = gate()
    g.check(np.zeros(2), 100 * MS, 0.0)
    with pytest.raises(InputError, match='older than the last accepted one'):
        g.check(np.zeros(2), 50 * MS, 0.01)


def test_lag_is_the_delivery_delay_on_this_clock_even_after_a_new_time_base():
    g = gate()
    assert g.check(np.zeros(2), 1000 * MS, 1.0)
    assert g.lag(1000 * MS, 1002 * MS) == pytest.approx(0.002)  # on this clock
    assert g.lag(1000 * MS, 1300 * MS) == pytest.approx(0.3)  # 300 ms late: not capped
    assert g.lag(0, 1300 * MS) == 0.0  # unstamped
    assert g.lag(1400 * MS, 1300 * MS) == 0.0  # ahead of this clock
    stamp, t = _new_time_base(g)
    clock = int(t * 1e9) + 2 * MS
    # still this clock's view: 5 s behind it (the node refuses it for that: offset_reason)
    assert g.lag(stamp, clock) == pytest.approx(5.002)


def _new_time_base(g: JointStateGate) -> tuple[int, float]:
    """The publisher restarts its clock 5 s back: refused, then a new time base."""
    t, stamp = 1.01, 1010 * MS - 5000 * MS
    with pytest.raises(InputError, match='older than the last accepted one'):
        g.check(np.zeros(2), stamp, t)
    while True:
        t, stamp = t + 0.01, stamp + 10 * MS
        try:
            assert g.check(np.zeros(2), stamp, t)
            return stamp, t
        except InputError:
            assert t < 1.2


def test_a_foreign_clock_is_measured_against_its_smallest_delay():
    """accept_foreign_clock: delays on the stamps' own time base (a constant one is invisible)."""
    g = JointStateGate(['a', 'b'], [1.0, 1.0], [False, False], max_jump=0.2, timeout=0.1,
                       foreign_clock=True)
    past = 1000 * MS
    clock = past + 300_000 * MS  # five minutes later
    assert g.check(np.zeros(2), past, 300.0)
    assert g.lag(past, clock) == 0.0
    assert g.check(np.zeros(2), past + 10 * MS, 300.01)
    assert g.lag(past + 10 * MS, clock + 10 * MS + 60 * MS) == pytest.approx(0.06)
    assert g.lag(past + 20 * MS, clock + 20 * MS - 1 * MS) == 0.0  # 1 ms faster: new offset
    assert g.lag(past + 30 * MS, clock + 30 * MS) == pytest.approx(0.001)


def test_on_this_clock_a_stream_that_starts_late_is_as_old_as_its_stamps():
    """The default: no first-message re-basing; 100 ms behind from the start is 100 ms old."""
    g = gate()
    clock = 300_000 * MS
    assert g.check(np.zeros(2), clock - 100 * MS, 300.0)
    assert g.lag(clock - 100 * MS, clock) == pytest.approx(0.1)
    assert g.check(np.zeros(2), clock - 90 * MS, 300.01)
    assert g.lag(clock - 90 * MS, clock + 10 * MS) == pytest.approx(0.1)


@pytest.mark.parametrize('offset, expect', [
    (0.100, r'joint_states stamped 0\.100 s behind this clock \(max_state_age 0\.05 s\): '
            r'delivered late, or unsynchronised clocks\? see docs/safety\.md#clocks'),
    (-0.100, r'joint_states stamped 0\.100 s ahead of this clock \(clock_tolerance 0\.05 s\)'),
    (0.5, r'0\.500 s behind'), (-0.5, r'0\.500 s ahead'), (0.04, None), (-0.04, None)])
def test_offset_reason_names_the_offset_and_the_limit(offset, expect):
    from cbf_filter.core.stamps import offset_reason
    why = offset_reason('joint_states', offset, 0.05, 'max_state_age', 0.05)
    assert (why is None) if expect is None else re.search(expect, why), why


def test_trajectory_reason_a_late_end_and_a_far_stamp():
    from cbf_filter.core.stamps import trajectory_reason
    assert trajectory_reason('t', 0.5, 1.0, 0.05, 1.0) is None  # running
    assert trajectory_reason('t', -0.5, 1.0, 0.05, 1.0) is None  # waits for its stamp
    assert 'past its last point (1.000 s after' in trajectory_reason('t', 1.2, 1.0, 0.05, 1.0)
    assert '3600.000 s ahead' in trajectory_reason('t', -3600.0, 1.0, 0.05, 1.0)
