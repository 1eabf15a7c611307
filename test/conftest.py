"""Shared test fixtures: ROS isolation, console-script lookup, the ``ros`` marker.

Importing this file (pytest does so before collecting any test) gives the
whole test run its own ROS 2 domain, derived from the pid so that parallel
runs on one machine do not hear each other, with discovery kept on this
host. It is set in ``os.environ`` so that every node created in-process and
every subprocess started by a test inherits it.

The ``ros`` marker (registered in setup.cfg) goes on every test of a module
that imports rclpy (except ``rclpy.serialization``, plain CDR bytes), launch,
the ``rosproc`` helpers that start nodes, or the demo (which starts them), and
on modules that say ``pytestmark = pytest.mark.ros`` because they start ROS
processes from code they hand to a child interpreter. ``pytest -m "not ros"``
runs the others: the core, the in-process closed loops, the docs checks.
"""
import ast
import functools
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


#: Imported modules that make a test module ``ros`` (by name, or a package prefix).
ROS_IMPORTS = ('rclpy', 'launch', 'launch_ros', 'rosproc', 'cbf_filter.tools.demo')
#: ... except these (no context, no process).
ROS_FREE_IMPORTS = ('rclpy.serialization',)


def _is_ros_import(name: str) -> bool:
    if name in ROS_FREE_IMPORTS:
        return False
    return any(name == r or name.startswith(r + '.') for r in ROS_IMPORTS)


@functools.lru_cache(maxsize=None)
def imports_ros(path: Path) -> bool:
    """Whether the module at ``path`` imports anything of :data:`ROS_IMPORTS`
    (at any depth: inside functions too)."""
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        if any(_is_ros_import(n) for n in names):
            return True
    return False


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        path = Path(str(item.fspath))
        if path.suffix == '.py' and imports_ros(path):
            item.add_marker(pytest.mark.ros)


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
