"""What the bag modules share: :class:`BagError` (one line, exit status 2),
the default topics and channel metadata keys, and the text formatting of
topic tables and times."""
from __future__ import annotations

import time
from typing import Sequence

#: Topics ``record`` subscribes to when ``--topics`` is not given.
DEFAULT_TOPICS: tuple[str, ...] = (
    "/joint_states",
    "/filter_node/nominal_command",
    "/filter_node/filtered_command",
    "/obstacles",
    "/diagnostics",
    "/filter_node/status",
    "/forward_velocity_controller/commands",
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


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _fmt_time(ns: int | None) -> str:
    if ns is None:
        return "-"
    t = ns / 1e9
    lt = time.localtime(t)
    return time.strftime("%Y-%m-%d %H:%M:%S", lt) + f".{int(ns % 1_000_000_000) // 1_000_000:03d}" \
        + f" ({t:.3f})"


def _fmt_size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def _topic_table(rows: Sequence[tuple[str, str, int, str]]) -> list[str]:
    if not rows:
        return ["  (none)"]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    w2 = max(len(str(r[2])) for r in rows)
    return [f"  {t:<{w0}}  {ty:<{w1}}  {c:>{w2}}{('  ' + extra) if extra else ''}"
            for t, ty, c, extra in rows]


def _resolve_topic(name: str) -> str:
    name = name.strip()
    return name if name.startswith("/") else "/" + name
