"""Real-time scheduling of a node process's executor thread, where the system permits it.

Applied by :func:`cbf_filter.nodes.process.run` only, so a node built inside
another program (a test, an embedding) leaves that program's scheduling alone.

Like ros2_control's controller manager (its ``thread_priority``): SCHED_FIFO
removes preemption by ordinary processes; it does not make a slow tick fast,
so it helps the deadline, it does not replace it.
"""
from __future__ import annotations

import os


def set_thread_priority(priority: int, logger) -> bool:
    """Put the calling thread under SCHED_FIFO at ``priority`` (1-99).

    Args:
        priority: 0 = leave the scheduling as it is.
        logger: gets one INFO line on success, one WARN line when refused.

    Returns:
        True when the policy was applied.
    """
    if priority <= 0:
        return False
    try:
        # Reset on fork: a process this one starts does not inherit the policy.
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                              os.sched_param(priority))
    except (OSError, AttributeError) as exc:  # no CAP_SYS_NICE / rtprio limit, or no such call
        logger.warning(f'thread_priority {priority}: SCHED_FIFO refused ({exc}); running with '
                       'normal scheduling (allow it with `ulimit -r` / CAP_SYS_NICE, or set 0)')
        return False
    logger.info(f'thread_priority {priority}: SCHED_FIFO')
    return True
