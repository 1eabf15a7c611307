"""The robot options every command takes: ``--urdf``, ``--srdf``, ``--package-path``.

:func:`add_robot_args` adds them to an argparse parser;
:meth:`RobotFiles.from_args` reads them back. A :class:`RobotFiles` loads
the robot in this process (:meth:`RobotFiles.load`) and names it to the
nodes (:meth:`RobotFiles.node_params`), so that a tool and the nodes it
starts always run the same robot. Without ``--urdf`` it is the package's
Gen3 (``urdf/gen3.urdf``).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence


def add_robot_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("robot")
    g.add_argument("--urdf", default=None, metavar="FILE",
                   help="robot URDF, a file or package:// URI (default: the package's Gen3)")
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

    def paths(self) -> tuple[Path, Path | None]:
        """The URDF and SRDF files (package:// URIs resolved)."""
        from .paths import default_urdf, resolve_uri

        urdf = resolve_uri(self.urdf, self.package_path) if self.urdf else default_urdf()
        srdf = resolve_uri(self.srdf, self.package_path) if self.srdf else None
        return urdf, srdf

    def load(self, joints: Sequence[str] | None = None, collision_geometry: str = "hull"):
        from .robot import Robot

        urdf, srdf = self.paths()
        return Robot.from_file(urdf, joints=list(joints) if joints else None,
                               package_dirs=list(self.package_path), srdf_path=srdf,
                               collision_geometry=collision_geometry)

    def node_params(self, joints: Sequence[str]) -> dict:
        """The node parameters (``-p name:=value``) that name this robot."""
        urdf, srdf = self.paths()
        out = {"urdf_path": str(urdf), "joints": "[" + ",".join(joints) + "]"}
        if srdf is not None:
            out["srdf_path"] = str(srdf)
        if self.package_path:
            out["package_path"] = "[" + ",".join(f"'{d}'" for d in self.package_path) + "]"
        return out
