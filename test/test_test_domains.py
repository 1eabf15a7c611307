"""The ROS domain of a test process (test/conftest.py) and of a tool
(``cbf_filter.tools.rosprocs.claim_domain``, which both use).

Workers of one ``pytest -n 2`` run and runs side by side on one machine each
hold a domain of their own: a domain is taken with a lock file that the
kernel releases when its process ends, and never one whose first Fast DDS
port is bound by a program outside the tests.
"""
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROS_DOMAIN_ID

from cbf_filter.tools import rosprocs
from cbf_filter.tools.rosprocs import TEST_DOMAINS as DOMAINS, TEST_LOCK_PREFIX


def claim_domain(domains: range = DOMAINS, lock_dir: str | None = None) -> int:
    """A domain claimed as conftest.py claims the run's (its range, its lock files)."""
    return rosprocs.claim_domain(domains, TEST_LOCK_PREFIX, lock_dir)


def _claim_in_child(domains: range, lock_dir: Path) -> subprocess.CompletedProcess:
    """claim_domain(domains, lock_dir) in a fresh interpreter (its own locks)."""
    code = ('import sys; from cbf_filter.tools.rosprocs import claim_domain, TEST_LOCK_PREFIX; '
            f'print(claim_domain(range({domains.start}, {domains.stop}), TEST_LOCK_PREFIX, '
            'sys.argv[1]))')
    return subprocess.run([sys.executable, '-c', code, str(lock_dir)],
                          capture_output=True, text=True, timeout=120)


def test_this_process_holds_its_domain():
    assert os.environ['ROS_DOMAIN_ID'] == str(ROS_DOMAIN_ID) and ROS_DOMAIN_ID in DOMAINS


def test_claims_differ_while_held_and_return_when_released(tmp_path):
    a = claim_domain(lock_dir=str(tmp_path))
    b = claim_domain(lock_dir=str(tmp_path))  # the same process: a second lock
    assert a != b and {a, b} <= set(DOMAINS)
    held = _claim_in_child(range(a, a + 1), tmp_path)
    assert held.returncode != 0 and 'no free ROS domain' in held.stderr, held
    free = _claim_in_child(range(a, a + 1), tmp_path / 'other')  # nobody holds those locks
    assert free.returncode == 0 and free.stdout.split() == [str(a)], free
    # The child has ended: its lock on a in tmp_path/other is gone with it.
    again = _claim_in_child(range(a, a + 1), tmp_path / 'other')
    assert again.returncode == 0 and again.stdout.split() == [str(a)], again


def test_a_domain_in_use_outside_the_tests_is_skipped(tmp_path):
    # A socket on the first participant port of some free domain d stands for
    # a participant of another program there.
    d = claim_domain(lock_dir=str(tmp_path / 'probe'))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(('127.0.0.1', 7400 + 250 * d + 10))
        except OSError:
            pytest.fail(f'domain {d} was claimed although its port is bound')
        with pytest.raises(RuntimeError, match='no free ROS domain'):
            claim_domain(range(d, d + 1), str(tmp_path))


def test_two_demos_started_at_once_get_two_domains(monkeypatch):
    """The tools' own domain (rosprocs.TOOL_DOMAINS, 101..232) is held with a lock too:
    with the candidates in a fixed order both demos would otherwise probe the
    same free port and take the same domain."""
    monkeypatch.setattr(rosprocs._RNG, 'shuffle', lambda ids: None)  # 101, 102, ... in order
    a = rosprocs.claim_domain()
    try:
        b = rosprocs.claim_domain()
        rosprocs.release_domain(b)
        assert a != b and {a, b} <= set(rosprocs.TOOL_DOMAINS)
    finally:
        rosprocs.release_domain(a)
    c = rosprocs.claim_domain()  # given back: the first free one again
    rosprocs.release_domain(c)
    assert c == a
    assert not set(rosprocs.TOOL_DOMAINS) & set(DOMAINS)  # a demo never takes a test's domain


def test_avoid_is_never_taken(tmp_path):
    """``avoid`` (the demo passes its caller's ROS_DOMAIN_ID) is not taken even
    when it is free: the only candidate, avoided, leaves none."""
    d = claim_domain(lock_dir=str(tmp_path / 'probe'))  # one whose port is free
    with pytest.raises(RuntimeError, match='no free ROS domain'):
        rosprocs.claim_domain(range(d, d + 1), TEST_LOCK_PREFIX, str(tmp_path), avoid=d)
    assert rosprocs.claim_domain(range(d, d + 1), TEST_LOCK_PREFIX, str(tmp_path)) == d
