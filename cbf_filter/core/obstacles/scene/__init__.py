"""Obstacle scenes: YAML files and marker fields -> coal shapes and poses.

Pure Python (numpy, coal, pinocchio, pyyaml, trimesh); no ROS import. The ROS
node converts ``visualization_msgs/Marker`` messages with
:func:`obstacle_from_marker_fields` (inside the plain values of
:mod:`.updates`) and applies a whole array with :class:`.updates.SceneUpdater`.

Conventions
-----------
* Poses are expressed in the scene frame (``Scene.frame``, default
  ``base_link``). Quaternions are ``(x, y, z, w)`` and are normalised on
  construction; ``rpy`` is the URDF convention ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
* Sizes are full lengths: box ``size`` = edge lengths along local x, y, z;
  cylinder / capsule ``length`` = full length of the cylindrical part along
  local z (a capsule's total extent along z is ``length + 2 radius``). This is
  the convention of ``coal.Cylinder(radius, lz)`` / ``coal.Capsule(radius, lz)``
  (coal stores ``halfLength = lz / 2``); ellipsoid ``radii`` are semi-axes.
* Moving obstacles translate only (the orientation stays fixed); the motion
  offset is expressed in the scene frame and added to the nominal position.

Every error about a scene is a :class:`SceneError` (a ``ValueError``) with a
single line that names the file, the entry and the field.
"""

from .errors import SceneError
from .markers import MARKER_TYPES, obstacle_from_marker_fields
from .model import SHAPES, Obstacle, Pose, Scene, ShapeName
from .motion import CircularMotion, LinearOscillation, Motion, Sinusoid
from .parse import load_scene, motion_from_dict, obstacle_from_dict, scene_from_dict

__all__ = [
    "SceneError",
    "Pose",
    "Motion",
    "Sinusoid",
    "LinearOscillation",
    "CircularMotion",
    "Obstacle",
    "Scene",
    "ShapeName",
    "SHAPES",
    "load_scene",
    "scene_from_dict",
    "obstacle_from_dict",
    "motion_from_dict",
    "obstacle_from_marker_fields",
    "MARKER_TYPES",
]
