"""Which robot and scene a node runs, from its parameters (no ROS):
:func:`robot_params` declares where the URDF and SRDF come from,
:func:`load_robot` builds the robot they name, :func:`limit_params` and
:func:`load_limits` its joint acceleration limits, :func:`load_scene_param` the
scene of a ``scene_file`` parameter. The robot from the ROS graph (the
``robot_description`` topic) is :mod:`cbf_filter.nodes.robot_source`'s.
"""
from __future__ import annotations

from typing import Sequence

from cbf_filter.nodes.params import Param, StartupError

__all__ = ['limit_params', 'load_limits', 'load_robot', 'load_scene_param', 'robot_params']


def robot_params(joints_doc: str) -> tuple[Param, ...]:
    """The parameters that say which robot a node runs (the same in every node).

    Where the URDF comes from: ``robot_description``, else ``urdf_path``,
    else the ``robot_description`` topic. The SRDF: ``robot_description_semantic``,
    else ``srdf_path``, else beside the URDF file / in its ``../srdf/``, or
    (topic route) the ``robot_description_semantic`` topic."""
    return (
        Param('joints', [], joints_doc, array=str),
        Param('robot_description', '', 'URDF XML (ROS convention); empty = urdf_path, or the '
              'robot_description topic when both are empty'),
        Param('robot_description_semantic', '', 'SRDF XML (disabled self-collision pairs); '
              'empty = srdf_path, the SRDF beside the URDF or the robot_description_semantic '
              'topic'),
        Param('urdf_path', '', 'URDF file or package:// URI (an SRDF beside it or in ../srdf/ '
              'is used); empty = robot_description'),
        Param('srdf_path', '', 'SRDF file or package:// URI; empty = robot_description_semantic, '
              'found beside the URDF, or the topic'),
        Param('package_path', [], 'Folders holding package:// packages (a package folder or '
              'its parent), searched before the ament index (AMENT_PREFIX_PATH)', array=str),
        Param('collision_geometry', 'hull', 'Collision meshes as their convex hulls '
              '(conservative, fast) or exact', choices=('hull', 'mesh')),
        Param('semantic_timeout', 2.0, 'Topic route: how long to wait for '
              'robot_description_semantic after the URDF, then go on without an SRDF', 's',
              0.0, 600.0),
    )


#: The limit parameters' descriptions, one text per fact (every node that
#: declares them means the same: the params file's ``/**`` block sets them).
_LIMITS_FILE_DOC = ("MoveIt joint_limits.yaml (file or package:// URI): each joint's "
                    "max_acceleration (and max_jerk); empty = acceleration_limits, or none")
_LIMITS_DOC = ("Joint acceleration limits: one value for every joint or one per joint (robot "
               "order); replaces the file's accelerations; empty = from joint_limits_file, or "
               "none (the guarantee then assumes instant velocity changes)")
_CONTROLLER_RATE_DOC = ("Update rate of the controller that executes the commands (the "
                        "controller manager's update_rate): a joint_trajectory_controller "
                        "samples a trajectory once per period and holds it; 0 = continuous")


def limit_params() -> tuple[Param, ...]:
    """The parameters that give the robot's joint acceleration limits and the
    rate of the controller behind the filter (the same in every node)."""
    return (
        Param('joint_limits_file', '', _LIMITS_FILE_DOC),
        Param('acceleration_limits', [], _LIMITS_DOC, 'rad/s^2', array=float),
        Param('controller_rate_hz', 0.0, _CONTROLLER_RATE_DOC, 'Hz', 0.0, 10000.0),
    )


def load_limits(p: dict, joints: Sequence[str]):
    """The :class:`~cbf_filter.core.robot.limits.AccelerationLimits` of ``joints``
    the parameters ``p`` (:func:`limit_params`) name: the file's, with
    ``acceleration_limits`` (when given) in place of its accelerations; no
    limits when neither is given. Raises :class:`StartupError`, one line
    naming the parameter or the file, the joint and the field."""
    import math

    import numpy as np

    from cbf_filter.core.robot.limits import AccelerationLimits, limits_from_values, load_joint_limits
    from cbf_filter.core.robot.description import resolve_uri

    uri, values = p['joint_limits_file'].strip(), list(p['acceleration_limits'])
    try:
        given = limits_from_values(values, joints, "parameter 'acceleration_limits'")
        if not uri:
            return given
        path = resolve_uri(uri, list(p.get('package_path', [])),
                           "parameter 'joint_limits_file': joint limits file")
        limits = load_joint_limits(str(path), joints)
    except ValueError as exc:
        raise StartupError(str(exc)) from None
    if not values:
        return limits
    jerk = limits.jerk if limits.has_jerk else np.full(len(joints), math.inf)
    return AccelerationLimits(given.acceleration, jerk,
                              f"parameter 'acceleration_limits' (jerk: {limits.source})")


def load_robot(p: dict, urdf_xml: str = '', srdf_xml: str = '',
               topics: tuple[str, str] = ('robot_description', 'robot_description_semantic')):
    """The robot the parameters ``p`` (see :func:`robot_params`) name, or None
    when they name none: the topic route, where the caller passes what the
    ``topics`` gave as ``urdf_xml`` / ``srdf_xml``. Raises :class:`StartupError`."""
    from cbf_filter.core.robot.description import read_xml
    from cbf_filter.core.robot.description import resolve_uri
    from cbf_filter.core.robot.model import Robot, RobotLoadError

    dirs = list(p['package_path'])
    kw = dict(joints=list(p['joints']) or None, package_dirs=dirs,
              collision_geometry=p['collision_geometry'])
    try:
        if p['robot_description_semantic'].strip():
            kw.update(srdf_xml=p['robot_description_semantic'],
                      srdf_source='<robot_description_semantic>')
        elif p['srdf_path'].strip():
            path = resolve_uri(p['srdf_path'], dirs, 'SRDF')
            kw.update(srdf_xml=read_xml(path, 'SRDF'), srdf_source=str(path))
        elif srdf_xml.strip():  # (topic route: no urdf_path)
            kw.update(srdf_xml=srdf_xml, srdf_source=f'topic {topics[1]}')
        if p['robot_description'].strip():
            return Robot(p['robot_description'], source='<robot_description>', **kw)
        if p['urdf_path'].strip():
            return Robot.from_file(resolve_uri(p['urdf_path'], dirs, 'URDF'), **kw)
        if urdf_xml.strip():
            return Robot(urdf_xml, source=f'topic {topics[0]}', **kw)
        return None
    except (RobotLoadError, ValueError, OSError) as exc:
        raise StartupError(str(exc)) from None


def load_scene_param(scene_file: str):
    """The scene named by a ``scene_file`` parameter ('' = an empty scene)."""
    from cbf_filter.core.paths import scene_path
    from cbf_filter.core.obstacles.scene import Scene, SceneError, load_scene

    if not scene_file.strip():
        return Scene()
    try:
        return load_scene(scene_path(scene_file))
    except SceneError as exc:
        raise StartupError(f"parameter 'scene_file': {exc}") from None
