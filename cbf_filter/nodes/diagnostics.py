"""``/diagnostics`` messages: one status with its key/value pairs."""
from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue


def diagnostics(stamp, name: str, level: int, message: str, values: dict) -> DiagnosticArray:
    """One ``DiagnosticStatus`` in a ``DiagnosticArray``."""
    st = DiagnosticStatus(level=bytes([level]), name=name, message=message,
                          hardware_id='cbf_filter')
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = [st]
    return arr


def _fmt(v) -> str:
    if isinstance(v, float):
        return 'nan' if math.isnan(v) else f'{v:.6g}'
    return str(v)
