"""The results file of a sweep: JSON Lines, one row per finished trial.

Each row is appended and flushed (and fsync'ed) the moment its trial
finishes, so a sweep stopped in any way (Ctrl-C, SIGKILL, power loss)
leaves every finished trial on disk; the worst case is one torn last line,
which :func:`read_rows` skips (and :class:`ResultsFile` cuts off before it
appends, so the file stays valid JSON Lines). A resumed sweep reads the ids
already present and runs only the others.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path


def _clean(o):
    """JSON has no NaN/Infinity: write them as null (rows stay standard JSON)."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def read_rows(path: str | Path) -> list[dict]:
    """Every complete row of a results file (a torn last line is skipped; a
    bad line elsewhere is an error naming the file and line)."""
    p = Path(path)
    if not p.exists():
        return []
    lines = p.read_text().split("\n")
    rows = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines):  # the unterminated last line of an interrupted write
                break
            raise ValueError(f"{p}:{i}: not a JSON row") from None
    return rows


def latest(rows: list[dict]) -> dict[str, dict]:
    """Rows by trial id (a re-run trial's later row wins)."""
    return {r["id"]: r for r in rows}


class ResultsFile:
    """Append-only writer; ``add(row)`` writes one line and flushes it to disk."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._cut_torn_tail()
        self.f = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 (closed by close())

    def _cut_torn_tail(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end != len(data):  # a last line without its newline: an interrupted write
            with open(self.path, "r+b") as f:
                f.truncate(end)

    def add(self, row: dict) -> None:
        self.f.write(json.dumps(_clean(row), separators=(",", ":")) + "\n")
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()

    def __enter__(self) -> "ResultsFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

