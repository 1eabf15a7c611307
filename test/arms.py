"""The public arm models the tests use: example-robot-data (pip, cmeel), which
installs its share folder under ``<site-packages>/cmeel.prefix`` and registers
it in an ament index there (``package://example-robot-data/...``)."""
import site
from pathlib import Path

import pytest


def cmeel_prefix() -> Path:
    for sp in site.getsitepackages():
        p = Path(sp) / 'cmeel.prefix'
        if (p / 'share' / 'example-robot-data' / 'robots').is_dir():
            return p
    pytest.fail('example-robot-data is not installed (requirements.txt, test section)')


def robots() -> Path:
    return cmeel_prefix() / 'share' / 'example-robot-data' / 'robots'


def panda_urdf() -> Path:
    return robots() / 'panda_description' / 'urdf' / 'panda.urdf'


def ur5_urdf() -> Path:
    return robots() / 'ur_description' / 'urdf' / 'ur5_robot.urdf'


PANDA_JOINTS = [f'panda_joint{i}' for i in range(1, 8)]
UR5_JOINTS = ['shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
              'wrist_2_joint', 'wrist_3_joint']
