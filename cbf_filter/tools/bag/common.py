"""What the bag modules share: :class:`BagError` (one line, exit status 2),
the default topics and channel metadata keys, and the text formatting of
topic tables and times."""
from __future__ import annotations

import os
import signal
import time
from contextlib import contextmanager
from typing import Iterator, Sequence

#: Topics ``record`` subscribes to when ``--topics`` is not given.
DEFAULT_TOPICS: tuple[str, ...] = (
    "/joint_states",
    "/filter_node/nominal_command",
    "/filter_node/nominal_trajectory",
    "/filter_node/filtered_command",
    "/filter_node/filtered_trajectory",
    "/obstacles",
    "/diagnostics",
    "/filter_node/status",
    "/forward_velocity_controller/commands",
    "/joint_trajectory_controller/joint_trajectory",
    "/filter_node/run_info",
    "/filter_node/tick_input",
)
REFILTERED_TOPIC_SUFFIX = "_refiltered"
CHUNK_SIZE = 64 * 1024
FLUSH_PERIOD = 1.0  # s; bound on what a SIGKILL can lose
PROGRESS_THRESHOLD = 2000  # messages; longer bags get a progress bar
MCAP_MAGIC = b"\x89MCAP0\r\n"
# Metadata keys on each channel: the QoS the recorded publishers offered, so
# replay can offer the same (transient-local topics stay latched).
QOS_RELIABILITY_KEY = "cbf_filter.reliability"
QOS_DURABILITY_KEY = "cbf_filter.durability"


class BagError(Exception):
    """A problem the user must fix; ``str()`` is one line."""


def error_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def fmt_time(ns: int | None) -> str:
    if ns is None:
        return "-"
    t = ns / 1e9
    lt = time.localtime(t)
    return time.strftime("%Y-%m-%d %H:%M:%S", lt) + f".{int(ns % 1_000_000_000) // 1_000_000:03d}" \
        + f" ({t:.3f})"


def fmt_size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def topic_table(rows: Sequence[tuple[str, str, int, str]]) -> list[str]:
    if not rows:
        return ["  (none)"]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    w2 = max(len(str(r[2])) for r in rows)
    return [f"  {t:<{w0}}  {ty:<{w1}}  {c:>{w2}}{('  ' + extra) if extra else ''}"
            for t, ty, c, extra in rows]


def resolve_topic(name: str) -> str:
    name = name.strip()
    return name if name.startswith("/") else "/" + name


@contextmanager
def private_node(role: str) -> Iterator[tuple]:
    """``(node, executor, stop)``: a node ``cbf_filter_<role>_<pid>`` on an rclpy
    context of its own, for a command-line tool. SIGINT and SIGTERM set
    ``stop["why"]`` (the signal's name) instead of tearing the context down
    under the tool's feet; on exit the node and context are shut down and
    the previous signal handlers restored."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop: dict = {"why": None}

    def on_signal(signum, _frame) -> None:
        stop["why"] = signal.Signals(signum).name

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    try:
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(f"cbf_filter_{role}_{os.getpid()}", context=context,
                                 start_parameter_services=False)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            yield node, executor, stop
        finally:
            executor.shutdown(timeout_sec=0.5)
            node.destroy_node()
    finally:
        if context.ok():
            rclpy.shutdown(context=context)
        for s, h in old.items():
            signal.signal(s, h)
