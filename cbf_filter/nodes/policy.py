"""The filter node's decisions that need no ROS: which run-time parameter
changes it takes (:class:`RuntimePolicy`), when a tick overran
(:class:`OverrunMonitor`) and which state changes it logs (:class:`StateLog`).

The node (cbf_filter/nodes/filter_node.py) converts the ``rclpy`` parameter
list, the clock and the logger, and calls these; they are tested without
ROS (test/test_policy.py).
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from cbf_filter.core.filter.safety_filter import FilterConfig
from cbf_filter.nodes.params import Param, loosens, value_text
from cbf_filter.nodes.throttle import Throttle

__all__ = ['Decision', 'OverrunMonitor', 'RuntimePolicy', 'StateLog', 'reason_kind']

FILTERING = ('fast', 'constructed')  # the states in which the filter's command is applied


def reason_kind(reason: str) -> str:
    """A reason without its numbers: the log is throttled per kind of reason."""
    return re.sub(r'\d+(\.\d*)?(e[-+]?\d+)?', '#', reason)


@dataclass
class Decision:
    """What :meth:`RuntimePolicy.decide` made of a batch of changes.

    ``refused``: why the whole batch is refused (None: taken); ``config``:
    the FilterConfig fields to change; ``timeout``: the command_timeout from
    now on [s]; ``text``: the accepted changes in words ('' when nothing
    changed); ``kind``: 'stricter' or the looser note."""

    refused: str | None = None
    config: dict[str, Any] = field(default_factory=dict)
    timeout: float = math.nan
    text: str = ''
    kind: str = ''


class RuntimePolicy:
    """Run-time changes: valid, and stricter than the values now (each
    parameter's ``stricter``) unless ``allow_relaxation``; a switch to
    passthrough only with ``allow_passthrough``.

    Keeps, until restart, the accepted changes (``changes``, in words) and
    what keeps the diagnostics at WARN (``integrity``: a relaxation, running
    unfiltered)."""

    def __init__(self, specs: Mapping[str, Param], runtime: Sequence[str], *,
                 allow_passthrough: bool, allow_relaxation: bool, method: str) -> None:
        """Args:
            specs: the node's parameter specs by name.
            runtime: the names of the parameters that may change at run time
                (FilterConfig fields, and ``command_timeout``).
            allow_passthrough, allow_relaxation: the start-up flags.
            method: the method at start-up."""
        self.specs, self.runtime = specs, tuple(runtime)
        self.allow_passthrough, self.allow_relaxation = allow_passthrough, allow_relaxation
        self.changes: list[str] = []
        self.integrity: dict[str, str] = {}
        if method == 'passthrough':
            self.integrity['passthrough'] = 'started unfiltered (method passthrough)'

    def values(self, config: FilterConfig, timeout: float) -> dict[str, Any]:
        """The run-time parameters' values; ``samples`` as the count used
        (0 stands for the count from risk)."""
        values = {k: getattr(config, k) for k in self.runtime if k != 'command_timeout'}
        return dict(values, samples=config.sample_count(), command_timeout=timeout)

    def decide(self, config: FilterConfig, timeout: float, changes: dict[str, Any],
               reason: str | None, elapsed: float) -> Decision:
        """Take or refuse a batch of changes (all or none).

        Args:
            config: the filter's configuration now; timeout: command_timeout now [s].
            changes: the batch, each value already checked against its spec.
            reason: why the batch is already refused (its check), or None.
            elapsed: seconds since the filter started, for the record.
        Returns:
            The :class:`Decision`; an accepted one is recorded in ``changes``
            and ``integrity``."""
        changes = dict(changes)
        new_timeout = changes.pop('command_timeout', timeout)
        old, new, looser = self.values(config, timeout), None, []
        try:
            new_config = dataclasses.replace(config, **changes).validate()
            new = self.values(new_config, new_timeout)
        except ValueError as exc:
            reason = reason or f'parameter {exc}'
        if reason is None:
            assert new is not None
            reason, looser = self._refusal(old, new)
        if reason:
            return Decision(refused=reason)
        assert new is not None
        parts = [f'{k} {value_text(getattr(config, k))} -> {value_text(v)}'
                 for k, v in changes.items() if getattr(config, k) != v]
        if new_timeout != old['command_timeout']:
            parts.append(f'command_timeout {old["command_timeout"]:g} -> {new_timeout:g}')
        if old['samples'] != new['samples'] and new_config.samples == 0:
            parts.append(f'samples (from risk) {old["samples"]} -> {new["samples"]}')
        text = ', '.join(parts)
        kind = 'LOOSER, allowed by allow_runtime_relaxation' if looser else 'stricter'
        if text:
            self._record(text, kind, looser, new['method'], elapsed)
        return Decision(config=changes, timeout=new_timeout, text=text, kind=kind)

    def _refusal(self, old: dict, new: dict) -> tuple[str | None, list[str]]:
        """Why the valid change ``old`` -> ``new`` is refused (None: it is
        not), and the reasons it loosens the filter."""
        looser = [why for k in self.runtime if (why := loosens(self.specs[k], old[k], new[k]))]
        to_passthrough = new['method'] == 'passthrough' and old['method'] != 'passthrough'
        if to_passthrough and not self.allow_passthrough:
            return ("parameter 'method': passthrough does not filter; it needs the "
                    'start-up flag allow_passthrough:=true'), looser
        if looser and not self.allow_relaxation:
            return ('; '.join(looser) + ': a run-time change may only make the filter '
                    'stricter (start-up flag allow_runtime_relaxation:=true allows it)'), looser
        return None, looser

    def _record(self, text: str, kind: str, looser: list[str], method: str,
                elapsed: float) -> None:
        self.changes.append(f'{text} ({kind}, at {elapsed:.1f} s)')
        if looser:
            self.integrity['relaxed'] = (f'loosened at run time ({len(self.changes)} '
                                         f'changes so far): {"; ".join(looser)}')
        if method == 'passthrough':
            self.integrity['passthrough'] = 'switched to passthrough (unfiltered) at run time'


class OverrunMonitor:
    """Counts ticks that took longer than their ``period`` [s], or started
    more than two periods after the previous one (the executor was blocked).

    ``text`` says why the last tick overran ('' if it did not); ``count``
    and ``last_ms`` (the longer of its duration and its lateness [ms]) are
    the totals the diagnostics show."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.count, self.text, self.last_ms = 0, '', math.nan
        self.tick_start: float | None = None  # the previous tick's start [s]

    def resume(self) -> None:
        """After a pause (deactivated): the next tick's lateness is no overrun."""
        self.tick_start = None

    def check(self, start: float, now: float) -> None:
        """The tick that started at ``start`` and ends at ``now`` (one clock, [s])."""
        took = now - start
        prev = self.tick_start if self.tick_start is not None else start
        late, self.tick_start = start - prev, start
        self.text = ''
        if took > self.period:
            self.text = f'tick overran its period: took {took * 1e3:.1f} ms'
        elif late > 2 * self.period:
            self.text = f'tick overran its period: started {late * 1e3:.1f} ms after the last'
        if self.text:
            self.count += 1
            self.last_ms = max(took, late) * 1e3
            self.text += f' (period {self.period * 1e3:g} ms, {self.count} overruns)'


class StateLog:
    """WARN with the reason, throttled per kind of reason: every change
    between filtering (fast/constructed) and the other states, and every
    fallback or stale tick. Entering ``invalid`` is not logged here: the
    refusal itself was."""

    def __init__(self, warn: Throttle) -> None:
        self.warn = warn
        self.group = 'waiting'  # 'filtering' or the state of the last tick

    def reset(self) -> None:
        """Back to waiting (deactivated, released): the next tick's state is a change."""
        self.group = 'waiting'

    def log(self, state: str, reason: str) -> None:
        group = 'filtering' if state in FILTERING else state
        prev, self.group = self.group, group
        if group != prev and group != 'invalid':
            self.warn.warn(f'{prev} -> {group}: {reason_kind(reason)}',
                           f'state {prev} -> {state}: {reason}')
        elif group == prev and group in ('fallback', 'stale'):
            self.warn.warn(f'{group}: {reason_kind(reason)}', f'state {group}: {reason}')
