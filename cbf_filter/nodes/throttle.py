"""Throttled warnings: one message per problem kind and period (no ROS; any
logger with a ``warning`` method)."""
from __future__ import annotations

import math
import time

__all__ = ['Throttle']


class Throttle:
    """Log a warning at most once per ``period`` seconds per problem kind; the
    next one logged says how many were left out since the last."""

    def __init__(self, logger, period: float = 1.0) -> None:
        self._now = time.monotonic
        self.logger, self.period = logger, period
        self._last: dict[str, tuple[float, int]] = {}  # kind -> (logged at, left out since)

    def warn(self, kind: str, message: str) -> None:
        now = self._now()
        last, skipped = self._last.get(kind, (-math.inf, 0))
        if now - last < self.period:
            self._last[kind] = (last, skipped + 1)
            return
        self._last[kind] = (now, 0)
        if skipped:
            message += f' [repeated {skipped} more times in the last {now - last:.1f} s]'
        self.logger.warning(message)
