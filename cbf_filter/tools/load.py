"""``--load K``: K busy processes beside a run, for its whole duration.

A loaded machine is a test condition, not an accident: the filter's timing
guarantees are checked with other processes competing for the cores. Each
busy process spins in a plain Python loop in its own session; they are
killed on every way out of the ``with`` block (and at interpreter exit, if
the block never closed), and each ends by itself once the process that
started it is gone (killed by a signal that skips both).
"""
from __future__ import annotations

import argparse
import atexit
import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import Iterator

# A plain Python loop that ends when its parent is gone (reparented: a
# `kill` of the run, which skips the with block and atexit, must not leave
# the machine loaded); the check costs one system call per 10^5 iterations.
# (The parent's pid is passed in: read at start-up, a parent killed during
# the child's start-up would already be init.)
_SPIN = ('import os, sys\nparent = int(sys.argv[1])\nwhile os.getppid() == parent:\n'
         '    for _ in range(100000):\n        pass\n')


def add_load_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--load', type=int, default=0, metavar='K',
                        help='run K busy processes beside the loop for its whole duration '
                             '(default 0)')


def _kill(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
    for p in procs:
        with contextlib.suppress(Exception):
            p.wait(timeout=5.0)
    procs.clear()


@contextlib.contextmanager
def busy_load(k: int) -> Iterator[list[int]]:
    """Run ``k`` busy processes while the block runs.

    Args:
        k: how many (0: none; negative refused).

    Yields:
        Their process ids.
    """
    if k < 0:
        raise ValueError(f'--load: must be >= 0, got {k}')
    procs: list[subprocess.Popen] = []
    atexit.register(_kill, procs)
    try:
        for _ in range(k):
            procs.append(subprocess.Popen([sys.executable, '-c', _SPIN, str(os.getpid())],
                                          stdin=subprocess.DEVNULL,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          start_new_session=True))
        yield [p.pid for p in procs]
    finally:
        _kill(procs)
        atexit.unregister(_kill)
