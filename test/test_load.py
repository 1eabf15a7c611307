"""``--load K`` (tools/load.py): the busy processes end with the run, on
every way out, including a kill that skips the ``with`` block and atexit."""
import os
import signal
import subprocess
import sys
import time

from cbf_filter.tools.load import busy_load

PARENT = """
import sys, time
from cbf_filter.tools.load import busy_load
with busy_load(2) as pids:
    print(' '.join(map(str, pids)), flush=True)
    time.sleep(60)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().split()[2] != 'Z'  # (a zombie has ended)
    except FileNotFoundError:
        return False


def _gone(pids, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def test_the_busy_processes_end_with_the_block():
    with busy_load(2) as pids:
        assert len(pids) == 2 and all(_alive(p) for p in pids)
    assert _gone(pids, 5.0)


def test_the_busy_processes_end_when_the_run_is_killed():
    """SIGKILL of the process that started them (no finally, no atexit): each
    notices it was reparented and exits (before this, `pkill -f "cbf-filter
    demo"` left them spinning and the machine at load 12)."""
    parent = subprocess.Popen([sys.executable, '-c', PARENT], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10.0)
        assert _gone(pids, 10.0), [p for p in pids if _alive(p)]
    finally:
        for p in locals().get('pids', []):
            if _alive(p):
                os.kill(p, signal.SIGKILL)
