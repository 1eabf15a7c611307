"""The labelled ``Float64MultiArray`` outputs: :func:`float_array` (one layout
dim per field, so a generic tool reads it) and the ``~/status`` fields
(:data:`STATUS_FIELDS`; the state codes are :data:`cbf_filter.core.filter.states.STATE_CODES`)."""
from __future__ import annotations

from typing import Sequence

from std_msgs.msg import Float64MultiArray, MultiArrayDimension


def float_array(values: Sequence[float], labels: Sequence[str] | None = None) -> Float64MultiArray:
    """A ``Float64MultiArray``; with ``labels``, one layout dim per field
    (``dim[i].label`` names ``data[i]``), so a generic tool can read it."""
    msg = Float64MultiArray()
    msg.data = [float(v) for v in values]
    if labels is not None:
        msg.layout.dim = [MultiArrayDimension(label=str(lab), size=1, stride=1)
                          for lab in labels]
    return msg


#: ``~/status`` fields, in order (the layout dims carry these labels).
STATUS_FIELDS: tuple[str, ...] = (
    'state',            # STATE_CODES
    'time',             # s since the node started
    'h',                # true clearance at the current q [m]
    'barrier_value',    # b(q) [m], nan when no barrier was built
    'min_sample_h',     # smallest sampled clearance [m]
    'samples',          # N
    'support',          # support constraints c*
    'risk_bound',       # a-posteriori violation-probability bound
    'tick_ms',          # total filter time this tick [ms]
    'sampling_ms',
    'construction_ms',
    'qp_ms',
    'fallbacks',        # running count
    'correction',       # |u - u_nom| [rad/s]
    'end_h',            # sampled_cbf: checked clearance at q + u*T, less moving-obstacle offsets [m]
    'q_age',            # s: age of the joint state the filter predicted over
    'horizon',          # s: how long this command may act (the filter's T)
    'deadlines',        # running count of ticks answered with the deadline command
    'kept',             # running count of constructed ticks that kept the previous barrier
)
