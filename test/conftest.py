"""Shared test fixtures: ROS isolation, console-script lookup, the ``ros`` marker.

Importing this file (pytest does so before collecting any test) gives the
test process its own ROS 2 domain, with discovery kept on this host: a plain
run has one, and under pytest-xdist (``make test`` runs ``-n 2``) every worker
claims its own, so that workers and parallel runs on one machine do not hear
each other (``claim_domain`` of ``cbf_filter.tools.rosprocs``). It is set in
``os.environ`` so that every node created in-process and every subprocess
started by a test inherits it.

The ``ros`` marker (registered in setup.cfg) goes on every test of a module
that imports rclpy (except ``rclpy.serialization``, plain CDR bytes), launch,
the ``rosproc`` helpers that start nodes, or the demo (which starts them), and
on modules that say ``pytestmark = pytest.mark.ros`` because they start ROS
processes from code they hand to a child interpreter. ``pytest -m "not ros"``
runs the others: the core, the in-process closed loops, the docs checks.
"""
import ast
import atexit
import functools
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

from cbf_filter.core.paths import local_discovery_profile
from cbf_filter.tools.rosprocs import TEST_DOMAINS, TEST_LOCK_PREFIX, claim_domain

# The run's domain: one of rosprocs.TEST_DOMAINS (1..100, apart from the tools' own), held
# by a lock file (rosprocs.TEST_LOCK_PREFIX) until this process ends, so that two workers of
# one run, or two runs side by side, never share a domain (a pid-derived id, 1 + pid % 100,
# could) and a domain another program uses is skipped.
ROS_DOMAIN_ID = claim_domain(TEST_DOMAINS, TEST_LOCK_PREFIX)

os.environ['ROS_DOMAIN_ID'] = str(ROS_DOMAIN_ID)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
# Deprecated in Jazzy in favour of ROS_AUTOMATIC_DISCOVERY_RANGE; a stray
# value only produces warnings (or overrides the range).
os.environ.pop('ROS_LOCALHOST_ONLY', None)
os.environ.pop('ROS_STATIC_PEERS', None)
# Participants announce themselves every 0.25 s, not 3 s: a node started after another
# is sometimes heard only at the other's next announcement (config/fastdds_local.xml).
os.environ.update(local_discovery_profile(os.environ))

# The URDF facts cache (cbf_filter.core.robot.urdf_facts) of this run: one new folder for
# the run, its workers and the nodes they start (they inherit it), removed at the end
# by the process that made it, so that no test reads what an earlier run stored.
# test_urdf_facts.py tests the cache itself, each test with a folder of its own.
if 'CBF_FILTER_CACHE_DIR' not in os.environ:
    os.environ['CBF_FILTER_CACHE_DIR'] = _cache = tempfile.mkdtemp(prefix='cbf_filter_cache_')
    atexit.register(shutil.rmtree, _cache, True)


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


#: Under pytest-xdist, these modules (the longest: ~15-60 s each on a worker of
#: `make test` on the 2-core VM, docs/development.md) are handed out first, longest first, so that
#: the workers finish together instead of one running a long module at the end
#: alone. Only the order changes (a plain run keeps pytest's); a module not
#: listed keeps its place after them.
LONG_MODULES = ('test_nodes', 'test_cloud_node', 'test_cloud_loop', 'test_scenes', 'test_sweep',
                'test_soak', 'test_faults', 'test_integrity', 'test_command_routes',
                'test_bag_run', 'test_lifecycle', 'test_bag', 'test_arm_nodes', 'test_properties',
                'test_sim_time', 'test_cloud_bag', 'test_sweep_tune', 'test_validity_nodes')


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        path = Path(str(item.fspath))
        if path.suffix == '.py' and imports_ros(path):
            item.add_marker(pytest.mark.ros)
    if os.environ.get('PYTEST_XDIST_WORKER'):
        rank = {name: k for k, name in enumerate(LONG_MODULES)}
        # (sorted() is stable: the tests of a module, and the other modules, keep their order)
        items[:] = sorted(items, key=lambda it: rank.get(Path(str(it.fspath)).stem,
                                                          len(LONG_MODULES)))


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
