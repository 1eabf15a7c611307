"""Starting, stopping and isolating the ROS processes the tools and the tests run.

* :func:`claim_domain` / :func:`release_domain`: a ROS domain that nothing on
  this host uses, held by a lock file while this process runs there. The
  tests (test/conftest.py) claim theirs in :data:`TEST_DOMAINS`, the tools
  (the demo, the benchmarks of nodes) in :data:`TOOL_DOMAINS`, each range with
  its own lock files, so that a demo started by a test never takes a test
  worker's domain;
* :func:`stop`: SIGINT every process, then kill what has not exited.

A node stopped with SIGINT runs its own way out: filter_node and
command_watchdog publish zero velocity and wait for its acknowledgement
(``cbf_filter.nodes.process.ZeroOnExit``) before they exit, so a caller of
:func:`stop` needs no wait of its own for the last command.
"""
from __future__ import annotations

import fcntl
import os
import random
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Mapping
from typing import IO

#: The test processes' domains: never the default domain 0, well inside the
#: range every RMW maps to valid UDP ports.
TEST_DOMAINS = range(1, 101)
#: Lock files of :data:`TEST_DOMAINS`: ``<lock dir>/<prefix>_<d>.lock``.
TEST_LOCK_PREFIX = 'cbf_filter_test_domain'
#: The tools' domains (the demo, the benchmarks of nodes): apart from the tests'.
TOOL_DOMAINS = range(101, 233)
#: Lock files of :data:`TOOL_DOMAINS`.
TOOL_LOCK_PREFIX = 'cbf_filter_demo_domain'

#: lock file path -> its open file, locked while this process holds the domain
_HELD: dict[str, IO[str]] = {}
#: The order domains are tried in: a new one each run, whatever a caller seeded
#: ``random`` with (two workers seeded alike would otherwise try the same ones first).
_RNG = random.SystemRandom()


def _lock_path(domain: int, prefix: str, lock_dir: str | None) -> str:
    return os.path.join(lock_dir or tempfile.gettempdir(), f'{prefix}_{domain}.lock')


def _port_free(domain: int) -> bool:
    """Whether the unicast port of Fast DDS's first participant of ``domain``
    (7400 + 250 d + 10) can be bound, i.e. no participant here uses the domain."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(('127.0.0.1', 7400 + 250 * domain + 10))
        except OSError:
            return False
    return True


def claim_domain(domains: range = TOOL_DOMAINS, prefix: str = TOOL_LOCK_PREFIX,
                 lock_dir: str | None = None, avoid: int | None = None) -> int:
    """A ROS domain of ``domains`` that no other process on this host holds
    or uses, kept until :func:`release_domain` or the end of the process.

    The domains are tried in a random order: the first whose lock file this
    process can lock (``flock``) and whose first Fast DDS participant port is
    free. Two processes started at the same moment could both see a port
    free before either binds it; the lock decides between them. The kernel
    drops the lock when the process ends, however it ends.

    Args:
        domains: the candidates (:data:`TEST_DOMAINS`, :data:`TOOL_DOMAINS`).
        prefix: the lock files' name, ``<prefix>_<d>.lock``.
        lock_dir: the lock files' folder (made if missing; None: the temp dir).
        avoid: a domain not to take (the caller's own, say).

    Returns:
        The domain.

    Raises:
        RuntimeError: no domain of ``domains`` is free.
    """
    order = [d for d in domains if d != avoid]
    _RNG.shuffle(order)
    if lock_dir:
        os.makedirs(lock_dir, exist_ok=True)
    for d in order:
        path = _lock_path(d, prefix, lock_dir)
        fh = open(path, 'a')  # noqa: SIM115 (held)
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # another process holds it
            fh.close()
            continue
        if not _port_free(d):  # a participant of another program uses it
            fh.close()
            continue
        _HELD[path] = fh
        return d
    raise RuntimeError(f'no free ROS domain in {domains.start}..{domains.stop - 1}')


def release_domain(domain: int, prefix: str = TOOL_LOCK_PREFIX,
                   lock_dir: str | None = None) -> None:
    """Give back a domain of :func:`claim_domain` (its processes have ended).

    Args:
        domain: the domain.
        prefix: the ``prefix`` it was claimed with.
        lock_dir: the ``lock_dir`` it was claimed with.
    """
    fh = _HELD.pop(_lock_path(domain, prefix, lock_dir), None)
    if fh is not None:
        fh.close()


def stop(procs: Mapping[str, subprocess.Popen], timeout: float = 5.0) -> dict[str, int | None]:
    """SIGINT every process still running (as Ctrl-C on ``ros2 run``), wait up
    to ``timeout`` s for all of them together, then kill those left.

    Args:
        procs: the processes by name.
        timeout: s for all of them to exit after the SIGINT.

    Returns:
        Each one's exit code by name; None for one that had to be killed.
    """
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout
    codes: dict[str, int | None] = {}
    for name, p in procs.items():
        try:
            codes[name] = p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5.0)
            codes[name] = None
    return codes
