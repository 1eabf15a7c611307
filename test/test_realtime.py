"""thread_priority: SCHED_FIFO for the node process's thread, not inherited.

Run in a child interpreter: the test process itself must keep its scheduling.
"""
import subprocess
import sys

CHILD = r'''
import os, subprocess, sys
from cbf_filter.nodes.realtime import set_thread_priority
class Log:
    def warning(self, m): print('WARN', m)
    def info(self, m): print('INFO', m)
ok = set_thread_priority(int(sys.argv[1]), Log())
grandchild = subprocess.run([sys.executable, '-c', 'import os; print(os.sched_getscheduler(0))'],
                            capture_output=True, text=True).stdout.strip()
print('applied', ok, 'self', os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK,
      'child', grandchild)
'''


def _run(priority: int) -> str:
    return subprocess.run([sys.executable, '-c', CHILD, str(priority)], capture_output=True,
                          text=True, timeout=60).stdout


def test_fifo_when_permitted_and_children_do_not_inherit_it():
    import os
    out = _run(10)
    if 'applied True' in out:
        assert f'self {os.SCHED_FIFO} child {os.SCHED_OTHER}' in out, out
        assert 'INFO thread_priority 10: SCHED_FIFO' in out
    else:  # not permitted here: one WARN line, normal scheduling
        assert out.count('WARN') == 1 and f'self {os.SCHED_OTHER}' in out, out


def test_zero_leaves_the_scheduling_alone():
    import os
    out = _run(0)
    assert 'applied False' in out and f'self {os.SCHED_OTHER}' in out and 'WARN' not in out, out
