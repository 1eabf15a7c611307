"""The checks between consecutive joint states (:class:`JointStateGate`): stamps
that go back, repeats, and jumps, with the last accepted state as baseline."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from cbf_filter.nodes.inputs import InputError


class JointStateGate:
    """Checks between consecutive joint states (the last accepted one is the
    baseline). :meth:`check` returns True for a new measurement, False for one
    whose stamp does not advance (a repeat: no new measurement, so a frozen
    stream goes stale), and raises :class:`InputError` for a refused one:

    - a stamp older than the last accepted one (both non-zero). A new time
      base (a publisher that restarted its clock) is accepted once its own
      stamps have advanced consistently for more than ``timeout`` seconds;
      a stream running backwards never is. Stamps are on this node's clock
      (the node judges their offset first: :func:`cbf_filter.core.stamps.offset_reason`)
      unless ``foreign_clock``: then :meth:`lag` measures them against the
      smallest delay seen (since the first message, and again after a new
      time base), so a constant delay is invisible;
    - a jump: some joint moved more than ``max_jump + 3 · v_j · dt`` (``dt``:
      the larger of the stamp and arrival intervals; continuous joints the
      short way round). Once ``confirm`` consecutive messages agree with
      each other on the new position, it becomes the baseline.
    """

    def __init__(self, names: Sequence[str], vmax, continuous, max_jump: float,
                 timeout: float, confirm: int = 3, foreign_clock: bool = False) -> None:
        self.names, self.vmax = list(names), np.asarray(vmax, dtype=float)
        self.continuous = np.asarray(continuous, dtype=bool)
        self.max_jump, self.timeout, self.confirm = max_jump, timeout, confirm
        self.foreign_clock = foreign_clock
        self.q: np.ndarray | None = None
        self.stamp, self.t = 0, 0.0  # last accepted non-zero stamp [ns], its arrival
        self._rebase: tuple[float, int] | None = None  # (since, last stamp) of a new base
        self._cand: list[tuple[np.ndarray, float]] = []  # a jump being confirmed
        # foreign_clock: the offset (s) of the stamps' clock behind this one,
        # the smallest delay seen since the first message or the new time base.
        self.offset: float | None = None
        self._new_base = False

    def _excess(self, q, q0, dt: float) -> tuple[np.ndarray, np.ndarray]:
        d = np.asarray(q, dtype=float) - q0
        d = np.where(self.continuous, (d + math.pi) % (2 * math.pi) - math.pi, d)
        return d, self.max_jump + 3.0 * self.vmax * max(dt, 0.0)

    def check(self, q: np.ndarray, stamp: int, now: float) -> bool:
        if self.q is None:
            return self._accept(q, stamp, now)
        s0 = self.stamp
        if stamp and s0 and stamp == s0:
            return False
        if stamp and s0 and stamp < s0:
            since, last = self._rebase or (now, stamp)
            since = since if stamp > last else now
            self._rebase = (since, stamp)
            if now - since <= self.timeout:
                raise InputError(f'joint state stamp {stamp * 1e-9:.3f} s is older than the '
                                 f'last accepted one ({s0 * 1e-9:.3f} s, '
                                 f'{(s0 - stamp) * 1e-6:.0f} ms back)')
            s0 = 0  # a new time base: stamp intervals across it mean nothing
            self._new_base = True
        else:
            self._rebase = None
        dt = max(now - self.t, (stamp - s0) * 1e-9 if stamp and s0 else 0.0)
        d, allowed = self._excess(q, self.q, dt)
        over = np.flatnonzero(np.abs(d) > allowed)
        if over.size == 0:
            self._cand = []
            return self._accept(q, stamp, now)
        c = self._cand
        if c:
            dc, ac = self._excess(q, c[-1][0], now - c[-1][1])
            if np.any(np.abs(dc) > ac):
                c.clear()
        c.append((np.asarray(q, dtype=float), now))
        if len(c) >= self.confirm:
            self._cand = []
            return self._accept(q, stamp, now)
        j = over[np.argmax(np.abs(d[over]) - allowed[over])]
        raise InputError(f"joint state jump: '{self.names[j]}' moved {d[j]:+.3f} rad in "
                         f'{dt * 1e3:.0f} ms (allowed {allowed[j]:.3f} rad = max_jump + 3 x '
                         f'velocity limit x elapsed); taken as the new position after '
                         f'{self.confirm} consistent messages ({len(c)} so far)')

    def lag(self, stamp: int, clock_ns: int) -> float:
        """Delivery delay (s, ≥ 0) of the message just accepted with ``stamp``
        (ns), read at ``clock_ns`` on this node's clock: ``clock − stamp``
        (the node refused stamps too far from it), or with ``foreign_clock``
        that less the smallest delay seen on the stamps' time base. Not
        capped: on this clock a state delivered a second late is a second old.

        Args:
            stamp: the accepted message's header stamp [ns], 0 when unstamped.
            clock_ns: this node's clock when it arrived [ns].
        Returns:
            The delay [s]: 0 unstamped, and for a stamp ahead of this clock.
        """
        if not stamp:
            return 0.0
        raw = (clock_ns - stamp) * 1e-9
        if not self.foreign_clock:
            return max(raw, 0.0)
        if self._new_base or self.offset is None:
            self.offset, self._new_base = raw, False
        self.offset = min(self.offset, raw)
        return max(raw - self.offset, 0.0)

    def _accept(self, q, stamp: int, now: float) -> bool:
        self.q, self.t = np.asarray(q, dtype=float).copy(), now
        self.stamp = stamp or self.stamp
        return True
