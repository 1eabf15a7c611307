"""cbf_filter.tools.rosprocs.stop: SIGINT to all, one shared wait, then kill.

Plain Python children stand in for nodes (no ROS needed): one that exits on
SIGINT with a code of its own, one that ignores SIGINT, one already gone.
"""
import signal
import subprocess
import sys
import time

from cbf_filter.tools.rosprocs import stop

#: Says 'ready' once its SIGINT handler is in place, then waits; on SIGINT exits 3.
_POLITE = ('import signal, sys, time\n'
           'signal.signal(signal.SIGINT, lambda *_: sys.exit(3))\n'
           'print("ready", flush=True)\n'
           'time.sleep(60)\n')
#: Says 'ready' once SIGINT is ignored, then waits: only a kill ends it.
_DEAF = ('import signal, time\n'
         'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
         'print("ready", flush=True)\n'
         'time.sleep(60)\n')


def _ready(code: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, '-c', code], stdin=subprocess.DEVNULL,
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == 'ready'
    return p


def test_stop_gives_exit_codes_and_none_for_a_killed_process():
    polite, deaf = _ready(_POLITE), _ready(_DEAF)
    gone = subprocess.Popen([sys.executable, '-c', 'raise SystemExit(5)'])
    gone.wait(30)
    try:
        t0 = time.monotonic()
        codes = stop({'polite': polite, 'deaf': deaf, 'gone': gone}, timeout=1.0)
        waited = time.monotonic() - t0
    finally:
        for p in (polite, deaf):
            if p.poll() is None:
                p.kill()
            p.communicate(timeout=10)
    assert codes == {'polite': 3, 'deaf': None, 'gone': 5}
    assert deaf.returncode == -signal.SIGKILL  # killed, not left running
    assert waited >= 1.0, waited  # ... and only once the timeout had passed
