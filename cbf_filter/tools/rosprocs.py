"""Starting, stopping and isolating the ROS processes the tools run.

* :func:`free_domain_id` / :func:`release_domain`: a ROS domain that nothing
  on this host uses, held by a lock file while this process runs there (the
  demo, the benchmarks of nodes, the tests);
* :func:`stop`: SIGINT every process, then kill what has not exited.
"""
from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import time


#: domain -> its lock file, held while this process's demo runs there
_DOMAIN_LOCKS: dict[int, object] = {}


def free_domain_id(avoid: int | None = None) -> int:
    """A ROS domain (101..232) with no participant on this host, held until
    :func:`release_domain` (or the end of the process).

    Fast DDS's first participant of domain d takes the unicast port
    7400 + 250 d + 10; if it can be bound, nobody here uses the domain. Two
    demos started at the same moment (two test workers) could both see it
    free before either binds it, so the domain is also taken with a lock file,
    ``<tmp>/cbf_filter_demo_domain_<d>.lock`` (``flock``; the kernel drops it
    when the process ends, however it ends)."""
    import fcntl
    import tempfile

    ids = list(range(101, 233))
    random.shuffle(ids)
    for d in ids:
        if d == avoid:
            continue
        fh = open(os.path.join(tempfile.gettempdir(), f'cbf_filter_demo_domain_{d}.lock'), 'a')  # noqa: SIM115 (held)
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # another demo holds it
            fh.close()
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(('127.0.0.1', 7400 + 250 * d + 10))
            except OSError:
                fh.close()
                continue
        _DOMAIN_LOCKS[d] = fh
        return d
    raise RuntimeError('no free ROS_DOMAIN_ID in 101..232')


def release_domain(domain: int) -> None:
    """Give back a domain of :func:`free_domain_id` (its processes have ended)."""
    fh = _DOMAIN_LOCKS.pop(domain, None)
    if fh is not None:
        fh.close()


def stop(procs: dict, timeout: float = 5.0) -> dict:
    """SIGINT every process, wait up to ``timeout`` s, then kill; exit codes."""
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout
    codes = {}
    for name, p in procs.items():
        try:
            codes[name] = p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = p.wait(5.0)
    return codes
