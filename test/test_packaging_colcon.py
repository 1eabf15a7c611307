"""A real ``colcon build`` of cbf_filter in a throw-away workspace.

The package is copied into ``<tmp>/ws/src/cbf_filter`` and built with the
colcon and ament_package of the running interpreter's environment, the way a
ROS 2 Jazzy user builds it. The build must not download anything (setup.py
declares no install_requires) and must put the console scripts where
``ros2 run`` looks for them (lib/cbf_filter) and the data files into
share/cbf_filter.
"""
import os
import shutil
import subprocess
import sys
import time
from glob import glob
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# What a source checkout of the package consists of (no .venv, .git, build
# outputs or tests).
PACKAGE_ITEMS = ['package.xml', 'setup.py', 'setup.cfg', 'README.md',
                 'resource', 'cbf_filter', 'config', 'urdf', 'rosdep', 'launch']
SCRIPTS = ['filter_node', 'filter_lifecycle_node', 'mock_arm', 'waypoint_follower',
           'command_watchdog', 'mock_camera', 'cbf-filter']


def _copy_package(dest: Path) -> None:
    dest.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info')
    for item in PACKAGE_ITEMS:
        src = REPO / item
        if src.is_dir():
            shutil.copytree(src, dest / item, ignore=ignore)
        elif src.is_file():
            shutil.copy2(src, dest / item)


def _build_env(venv_bin: Path, ws: Path) -> dict:
    env = dict(os.environ)
    # Nothing from a sourced ROS installation or another workspace.
    for var in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'CMAKE_PREFIX_PATH',
                'PYTHONPATH', 'COLCON_DEFAULTS_FILE'):
        env.pop(var, None)
    env['PATH'] = os.pathsep.join([str(venv_bin), env.get('PATH', '')])
    env['PYTHONNOUSERSITE'] = '1'
    env['COLCON_HOME'] = str(ws / '.colcon')
    env['PIP_NO_INDEX'] = '1'  # belt and braces: nothing may be fetched
    return env


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory, venv_bin):
    colcon = venv_bin / 'colcon'
    if not colcon.exists():
        pytest.fail(f'{colcon} missing: run `make venv` (requirements.txt '
                    'installs colcon-common-extensions)')
    ws = tmp_path_factory.mktemp('colcon_ws')
    _copy_package(ws / 'src' / 'cbf_filter')
    cmd = [str(colcon), 'build', '--packages-select', 'cbf_filter',
           '--event-handlers', 'console_cohesion+', 'desktop_notification-',
           'terminal_title-', 'status-']
    start = time.monotonic()
    proc = subprocess.run(cmd, cwd=ws, env=_build_env(venv_bin, ws),
                          stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=300)
    elapsed = time.monotonic() - start
    print(f'colcon build took {elapsed:.1f} s')
    assert proc.returncode == 0, (
        f'colcon build failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}')
    return ws / 'install' / 'cbf_filter'


def test_console_scripts_in_lib(colcon_install):
    lib = colcon_install / 'lib' / 'cbf_filter'
    for name in SCRIPTS:
        script = lib / name
        assert script.is_file(), f'{script} missing'
        assert os.access(script, os.X_OK), f'{script} not executable'
        first = script.read_text().splitlines()[0]
        assert first.startswith('#!') and 'python' in first, first


def test_share_and_ament_index(colcon_install):
    share = colcon_install / 'share' / 'cbf_filter'
    assert (share / 'package.xml').is_file()
    marker = (colcon_install / 'share' / 'ament_index' / 'resource_index'
              / 'packages' / 'cbf_filter')
    assert marker.is_file()


def test_data_files_installed(colcon_install):
    share = colcon_install / 'share' / 'cbf_filter'
    patterns = ['config/*.yaml', 'config/scenes/*.yaml', 'urdf/**/*', 'rosdep/*',
                'launch/*.launch.py']
    sources = sorted({Path(p).relative_to(REPO)
                      for pat in patterns
                      for p in glob(str(REPO / pat), recursive=True)
                      if os.path.isfile(p)})
    missing = [str(rel) for rel in sources if not (share / rel).is_file()]
    assert not missing, f'not installed into {share}: {missing}'
    if (REPO / 'urdf' / 'gen3.urdf').is_file():
        assert (share / 'urdf' / 'gen3.urdf').is_file()
    # `ros2 launch cbf_filter filter.launch.py` looks in share/cbf_filter (any subfolder).
    assert (share / 'launch' / 'filter.launch.py').is_file()


def test_python_package_installed(colcon_install):
    ver = f'python{sys.version_info.major}.{sys.version_info.minor}'
    site = colcon_install / 'lib' / ver / 'site-packages'
    assert (site / 'cbf_filter' / '__init__.py').is_file()
    assert not (site / 'test').exists()
    # every subpackage of the layout (core, core/obstacles/scene, planner, nodes, tools, ...)
    packages = sorted(p.parent.relative_to(REPO) for p in (REPO / 'cbf_filter').rglob('__init__.py'))
    missing = [str(p) for p in packages if not (site / p / '__init__.py').is_file()]
    assert not missing, f'subpackages not installed: {missing}'
