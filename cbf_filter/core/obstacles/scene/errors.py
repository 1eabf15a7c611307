"""Scene errors: :class:`SceneError` and the one-line message builder
``<source>: <entry>: field '<f>' ...`` that every scene check uses."""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np


class SceneError(ValueError):
    """A scene file, dictionary or marker is invalid. The message is one line."""


class ErrorContext:
    """Builds one-line error messages ``<source>: <entry>: field '<f>' ...``."""

    def __init__(self, source: str | None, entry: str | None = None) -> None:
        self.source = source
        self.entry = entry

    def sub(self, entry: str) -> "ErrorContext":
        return ErrorContext(self.source, entry)

    def prefix(self) -> str:
        parts = [p for p in (self.source, self.entry) if p]
        return ": ".join(parts) + ": " if parts else ""

    def error(self, msg: str) -> SceneError:
        return SceneError(self.prefix() + msg)

    def field_error(self, fld: str, msg: str, got: Any = None, show: bool = True) -> SceneError:
        text = f"field '{fld}' {msg}"
        if show:
            text += f", got {short_repr(got)}"
        return self.error(text)

    # -- scalar / vector checks ------------------------------------------- #
    def number(self, value: Any, fld: str, *, positive: bool = False,
               nonnegative: bool = False) -> float:
        if positive:
            want = "must be a positive finite number"
        elif nonnegative:
            want = "must be a non-negative finite number"
        else:
            want = "must be a finite number"
        if isinstance(value, (bool, np.bool_)) or not isinstance(
                value, (int, float, np.integer, np.floating)):
            raise self.field_error(fld, want, value)
        v = float(value)
        if not math.isfinite(v) or (positive and v <= 0.0) or (nonnegative and v < 0.0):
            raise self.field_error(fld, want, value)
        return v

    def vector(self, value: Any, fld: str, length: int | None = None, *,
               positive: bool = False) -> np.ndarray:
        what = "positive finite numbers" if positive else "finite numbers"
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            n = f"{length} " if length is not None else ""
            raise self.field_error(fld, f"must be a list of {n}{what}", value)
        if length is not None and len(value) != length:
            raise self.field_error(
                fld, f"must be a list of {length} {what} (has {len(value)} entries)", value)
        out = np.empty(len(value))
        for i, v in enumerate(value):
            if isinstance(v, (bool, np.bool_)) or not isinstance(
                    v, (int, float, np.integer, np.floating)) or not math.isfinite(float(v)) \
                    or (positive and float(v) <= 0.0):
                raise self.field_error(f"{fld}[{i}]", f"must be a {what[:-1]}", v)
            out[i] = float(v)
        return out

    def string(self, value: Any, fld: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.field_error(fld, "must be a non-empty string", value)
        return value

    def mapping(self, value: Any, fld: str | None) -> dict:
        if not isinstance(value, dict):
            if fld is None:
                raise self.error(f"must be a mapping, got {short_repr(value)}")
            raise self.field_error(fld, "must be a mapping", value)
        return value

    def known_keys(self, d: dict, allowed: Iterable[str], where: str = "") -> None:
        allowed = set(allowed)
        for k in d:
            if k not in allowed:
                raise self.error(
                    f"unknown field '{where}{k}' (allowed: {', '.join(sorted(allowed))})")


def short_repr(value: Any) -> str:
    """repr() of a value, on one line and cut to a sane length."""
    text = repr(value).replace("\n", " ")
    return text if len(text) <= 80 else text[:77] + "..."
