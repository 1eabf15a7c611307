"""The robot options every command takes: ``--urdf``, ``--srdf``, ``--package-path``.

:func:`add_robot_args` adds them to an argparse parser;
:meth:`RobotFiles.from_args` reads them back. A :class:`RobotFiles` loads
the robot in this process (:meth:`RobotFiles.load`) and names it to the
nodes (:meth:`RobotFiles.node_params`), so that a tool and the nodes it
starts always run the same robot. Without ``--urdf`` it is the scene's
``robot:`` (when the tool has a scene that names one), else the package's
Gen3 (``urdf/gen3.urdf``).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path


def add_robot_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("robot")
    g.add_argument("--urdf", default=None, metavar="FILE",
                   help="robot URDF, a file or package:// URI (default: the scene's robot: "
                        "field, else the package's Gen3)")
    g.add_argument("--srdf", default=None, metavar="FILE",
                   help="SRDF whose disable_collisions pairs are not checked (default: "
                        "<urdf>.srdf beside the URDF or in ../srdf/; none: links joined by a "
                        "joint and links touching at the default pose are not checked)")
    g.add_argument("--package-path", action="append", default=[], metavar="DIR",
                   help="folder holding package:// packages, searched before the ament index "
                        "(AMENT_PREFIX_PATH) (repeatable)")


@dataclass(frozen=True)
class RobotFiles:
    """Where a robot's description is: URDF (None = the Gen3), SRDF (None =
    found beside the URDF), package folders."""

    urdf: str | None = None
    srdf: str | None = None
    package_path: tuple[str, ...] = ()

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "RobotFiles":
        return cls(args.urdf or None, args.srdf or None, tuple(args.package_path or ()))

    def paths(self, scene=None) -> tuple[Path, Path | None]:
        """The URDF and SRDF files: the options, else the ``robot``/``srdf``
        fields of ``scene`` (a :class:`scene.Scene`), else the Gen3."""
        from .bench.runner import robot_files
        from cbf_filter.core.robot.description import resolve_uri
        from cbf_filter.core.obstacles.scene import Scene

        dirs = self.package_path
        urdf = str(resolve_uri(self.urdf, dirs, "URDF")) if self.urdf else None
        srdf = str(resolve_uri(self.srdf, dirs, "SRDF")) if self.srdf else None
        return robot_files(scene if scene is not None else Scene(), urdf, dirs, srdf)

    def load(self, scene=None, collision_geometry: str = "hull"):
        """The robot, joints from ``scene`` (default: the URDF's movable joints)."""
        from cbf_filter.core.robot.model import Robot

        urdf, srdf = self.paths(scene)
        joints = scene.joints if scene is not None and scene.joints else None
        return Robot.from_file(urdf, joints=joints, package_dirs=list(self.package_path),
                               srdf_path=srdf, collision_geometry=collision_geometry)

    def node_params(self, robot) -> dict:
        """The node parameters (``-p name:=value``) that name ``robot`` (what
        :meth:`load` gave) to a node."""
        out = {"urdf_path": robot.source, "joints": "[" + ",".join(robot.joint_names) + "]"}
        if robot.srdf_source:
            out["srdf_path"] = robot.srdf_source
        if self.package_path:
            out["package_path"] = "[" + ",".join(f"'{d}'" for d in self.package_path) + "]"
        return out
