"""Shared test fixtures: ROS isolation and console-script lookup.

Importing this file (pytest does so before collecting any test) gives the
whole test run its own ROS 2 domain, derived from the pid so that parallel
runs on one machine do not hear each other, with discovery kept on this
host. It is set in ``os.environ`` so that every node created in-process and
every subprocess started by a test inherits it.
"""
import os
import sys
from pathlib import Path

import pytest

# 1..100: never the default domain 0, and well inside the range every RMW
# maps to valid UDP ports.
ROS_DOMAIN_ID = 1 + os.getpid() % 100

os.environ['ROS_DOMAIN_ID'] = str(ROS_DOMAIN_ID)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
# Deprecated in Jazzy in favour of ROS_AUTOMATIC_DISCOVERY_RANGE; a stray
# value only produces warnings (or overrides the range).
os.environ.pop('ROS_LOCALHOST_ONLY', None)
os.environ.pop('ROS_STATIC_PEERS', None)


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    """The ROS_DOMAIN_ID this test run uses."""
    return ROS_DOMAIN_ID


@pytest.fixture(scope='session')
def venv_bin() -> Path:
    """Directory of the running interpreter's scripts (``.venv/bin``).

    The console scripts of cbf_filter (``cbf-filter``, ``filter_node``, ...)
    are installed there by ``make venv``.
    """
    return Path(sys.executable).parent
