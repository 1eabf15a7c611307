"""core.robot.limits: the joint_limits.yaml reader and the braking formulas."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from cbf_filter.core.robot.limits import (AccelerationLimits, lagged_velocity, limits_from_values,
                                    load_joint_limits, parse_joint_limits)

ROOT = Path(__file__).resolve().parents[1]
GEN3 = [f"joint_{i}" for i in range(1, 8)]


def test_shipped_gen3_file_reads():
    lim = load_joint_limits(str(ROOT / "config" / "gen3_joint_limits.yaml"), GEN3)
    assert lim.limited and not lim.has_jerk
    assert np.allclose(lim.acceleration, 8.6)


def _doc(**entry):
    return {"joint_limits": {"a": {"has_acceleration_limits": True, "max_acceleration": 2.0},
                             "b": entry}}


@pytest.mark.parametrize("entry, field", [
    ({"has_acceleration_limits": True, "max_acceleration": -1.0}, "joint_limits.b.max_acceleration"),
    ({"has_acceleration_limits": True, "max_acceleration": 0}, "joint_limits.b.max_acceleration"),
    ({"has_acceleration_limits": True}, "joint_limits.b.max_acceleration: missing"),
    ({"max_acceleraton": 3.0}, "joint_limits.b.max_acceleraton: unknown key"),
    ({"has_jerk_limits": "yes", "max_jerk": 10.0}, "joint_limits.b.has_jerk_limits"),
])
def test_bad_entries_name_file_joint_and_field(entry, field):
    with pytest.raises(ValueError) as err:
        parse_joint_limits(_doc(**entry), ["a", "b"], "my_limits.yaml")
    msg = str(err.value)
    assert msg.startswith("my_limits.yaml: ") and field in msg and "\n" not in msg


def test_missing_joint_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match=r"x\.yaml: joint_limits\.c: missing"):
        parse_joint_limits(_doc(has_acceleration_limits=False), ["a", "b", "c"], "x.yaml")
    with pytest.raises(ValueError, match="cannot read"):
        load_joint_limits(str(tmp_path / "nope.yaml"), ["a"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("joint_limits: [unclosed")
    with pytest.raises(ValueError, match="bad.yaml: not valid YAML"):
        load_joint_limits(str(bad), ["a"])


def test_unlimited_joint_and_jerk():
    doc = _doc(has_acceleration_limits=False, has_jerk_limits=True, max_jerk=500.0)
    lim = parse_joint_limits(yaml.safe_load(yaml.safe_dump(doc)), ["a", "b"], "f")
    assert lim.acceleration.tolist() == [2.0, math.inf]
    assert lim.jerk.tolist() == [math.inf, 500.0]


def test_values_parameter():
    assert not limits_from_values([], GEN3).limited
    assert np.allclose(limits_from_values([3.0], GEN3).acceleration, 3.0)
    with pytest.raises(ValueError, match="acceleration_limits: need 1 value or 7"):
        limits_from_values([1.0, 2.0], GEN3)
    with pytest.raises(ValueError, match=r"acceleration_limits\[joint_3\]"):
        limits_from_values([1, 1, -1, 1, 1, 1, 1], GEN3)


def test_synchronised_stop_keeps_direction_and_rate():
    lim = AccelerationLimits(np.array([1.0, 4.0]), np.full(2, math.inf))
    u = np.array([0.5, 1.0])
    tau = lim.braking_time(u)
    assert tau == pytest.approx(0.5)  # joint 0 decides: 0.5 / 1
    assert lim.stop_travel(u, 0.015) == pytest.approx(0.015 + 0.25)
    dt, v, path = 0.001, u.copy(), np.zeros(2)
    while np.any(v):
        nxt = lim.brake_step(v, dt)
        assert np.all(np.abs(nxt - v) <= lim.acceleration * dt + 1e-12)
        assert abs(nxt[0] * u[1] - nxt[1] * u[0]) < 1e-12  # on the command's line
        path += 0.5 * (v + nxt) * dt
        v = nxt
    assert np.allclose(path, u * tau / 2, rtol=0.01)


def test_limit_speed_and_plant():
    lim = AccelerationLimits(np.array([2.0, math.inf]), np.full(2, math.inf))
    s = lim.limit_speed(np.array([0.25, 0.0]))
    assert s[0] == pytest.approx(1.0) and s[1] == math.inf
    assert lim.limit_speed(np.array([-0.1, 1.0]))[0] == 0.0
    v = lagged_velocity(np.zeros(2), np.array([1.0, 1.0]), lim.acceleration, 0.01)
    assert v.tolist() == [pytest.approx(0.02), 1.0]
    lo, hi = lim.rate_box(np.array([0.1, 0.1]), 0.01)
    assert lo[0] == pytest.approx(0.08) and hi[0] == pytest.approx(0.12) and hi[1] == math.inf
