"""The package's nodes whose parameters are documented: their names, in the
order of the docs, and each one's ``PARAMS``. The ROS interface reference
(:mod:`.reference`) and the params file (:mod:`.params_file`) both render them.
"""
from __future__ import annotations

import importlib
from typing import Any, Sequence

#: The nodes whose parameters are documented, in the order of the docs.
NODES: tuple[str, ...] = ('filter_node', 'mock_arm', 'waypoint_follower', 'command_watchdog',
                          'mock_camera')


def node_params(node: str) -> Sequence[Any]:
    """The ``PARAMS`` of ``cbf_filter.nodes.<node>``.

    Args:
        node: a name of :data:`NODES` (the module under ``cbf_filter.nodes``).

    Returns:
        The node's parameter declarations (:class:`~.params.Param`).
    """
    return importlib.import_module(f'cbf_filter.nodes.{node}').PARAMS
