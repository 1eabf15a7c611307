"""The robot: its model (URDF, SRDF, joints, bodies), description files, kinematics, limits."""

from .description import (DescriptionError, PackageResolver, locate, read_xml, resolve_collision_meshes,
                          resolve_uri)
from .kinematics import ChainKinematics, pair_columns
from .limits import (AccelerationLimits, lagged_travel, lagged_velocity, limits_from_values,
                     load_joint_limits, parse_joint_limits)
from .model import Robot, RobotLoadError
from .srdf import compute_matrix

__all__ = [
    "DescriptionError",
    "PackageResolver",
    "locate",
    "read_xml",
    "resolve_collision_meshes",
    "resolve_uri",
    "ChainKinematics",
    "pair_columns",
    "AccelerationLimits",
    "lagged_travel",
    "lagged_velocity",
    "limits_from_values",
    "load_joint_limits",
    "parse_joint_limits",
    "Robot",
    "RobotLoadError",
    "compute_matrix",
]
