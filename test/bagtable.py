"""Helper for the bag tests: read the topic table that ``cbf-filter record``,
``replay`` and ``bag-info`` print."""
import re

_ROW = re.compile(r'^\s+(/\S+)\s+(\(not published\)|\S+)\s+(\d+)(?:\s+\S+ Hz)?\s*$')


def topic_counts(stdout: str) -> dict[str, int]:
    """topic -> message count from a printed topic table."""
    out = {}
    for ln in stdout.splitlines():
        m = _ROW.match(ln)
        if m:
            out[m.group(1)] = int(m.group(3))
    return out
