"""The ROS domain of a test process (test/conftest.py, ``claim_domain``).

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

from conftest import DOMAINS, ROS_DOMAIN_ID, claim_domain

HERE = Path(__file__).resolve().parent


def _claim_in_child(domains: range, lock_dir: Path) -> subprocess.CompletedProcess:
    """claim_domain(domains, lock_dir) in a fresh interpreter (its own locks)."""
    code = ('import sys; sys.path.insert(0, sys.argv[1]); from conftest import claim_domain; '
            f'print(claim_domain(range({domains.start}, {domains.stop}), sys.argv[2]))')
    return subprocess.run([sys.executable, '-c', code, str(HERE), str(lock_dir)],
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
    """The tools' own domain (tools/rosprocs.py, 101..232) is held with a lock too:
    with the candidates in a fixed order both demos would otherwise probe the
    same free port and take the same domain."""
    from cbf_filter.tools import rosprocs as demo
    monkeypatch.setattr(demo.random, 'shuffle', lambda ids: None)  # 101, 102, ... in order
    a = demo.free_domain_id()
    try:
        b = demo.free_domain_id()
        demo.release_domain(b)
        assert a != b and 101 <= min(a, b) and max(a, b) <= 232
    finally:
        demo.release_domain(a)
    c = demo.free_domain_id()  # given back: the first free one again
    demo.release_domain(c)
    assert c == a
