"""Build script for cbf_filter (ament_python; also installs with plain pip).

Nothing here is downloaded at build time: ``install_requires`` is left empty
on purpose so that ``colcon build`` never reaches for a package index. The
runtime dependencies are declared in package.xml (for rosdep) and pinned in
requirements.txt (for a virtual environment).
"""
from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'cbf_filter'


def _files(pattern):
    """Files (not directories) matching ``pattern``, sorted, relative paths."""
    return sorted(p for p in glob(pattern) if os.path.isfile(p))


share = os.path.join('share', package_name)

# Relative destinations: colcon puts them under install/<pkg>/, pip under
# sys.prefix (so a venv gets <venv>/share/cbf_filter/...).
data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    (share, ['package.xml']),
    (os.path.join(share, 'config'), _files('config/*.yaml') + _files('config/*.xml')),
    (os.path.join(share, 'config', 'scenes'), _files('config/scenes/*.yaml')),
    (os.path.join(share, 'config', 'sweeps'), _files('config/sweeps/*.yaml')),
    (os.path.join(share, 'rosdep'), _files('rosdep/*')),
    (os.path.join(share, 'launch'), _files('launch/*.launch.py')),
]
# urdf/ may hold meshes in subfolders: keep the tree as it is.
for root, _dirs, _names in sorted(os.walk('urdf')):
    data_files.append((os.path.join(share, root), _files(os.path.join(root, '*'))))

data_files = [(dest, files) for dest, files in data_files if files]

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=data_files,
    install_requires=[],
    # `pip install .[ray]`: the Ray engine of `cbf-filter sweep` (the same pin
    # as requirements-ray.txt).
    extras_require={'ray': ['ray==2.60.0']},
    zip_safe=False,
    python_requires='>=3.10,<3.14',
    maintainer='cbf_filter maintainers',
    maintainer_email='cbf-filter@example.com',
    description='Sampled control-barrier-function safety filter for robot arm '
                'joint-velocity commands (ROS 2 Jazzy).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'filter_node = cbf_filter.nodes.filter_node:main',
            'filter_lifecycle_node = cbf_filter.nodes.filter_lifecycle_node:main',
            'mock_arm = cbf_filter.nodes.mock_arm:main',
            'waypoint_follower = cbf_filter.nodes.waypoint_follower:main',
            'command_watchdog = cbf_filter.nodes.command_watchdog:main',
            'mock_camera = cbf_filter.nodes.mock_camera:main',
            'cbf-filter = cbf_filter.tools.cli:main',
        ],
    },
)
