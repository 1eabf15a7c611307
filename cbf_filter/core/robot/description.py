"""Robot descriptions as ROS users have them: URDF and SRDF files or strings,
meshes behind ``package://`` URIs, SRDFs in the vendor's ``../srdf/`` folder.

Everything here is plain text and file-system work, no kinematics:

- :func:`read_xml` reads a file as bytes and decodes it by its XML
  declaration (``<?xml version="1.0" encoding="utf-8"?>`` is what xacro
  writes), so that the text handed on carries no declaration that would make
  a ``str`` parser refuse it.
- :class:`PackageResolver` maps ``package://pkg/rest`` the way ROS 2 does:
  ``pkg`` is the share folder of ``pkg`` in an ament index
  (``<prefix>/share/ament_index/resource_index/packages/<pkg>`` marks it,
  ``<prefix>/share/<pkg>`` holds it; prefixes from ``AMENT_PREFIX_PATH``),
  then the prefixes of this Python's pip install (:func:`pip_prefixes`),
  then ``ROS_PACKAGE_PATH`` (ROS 1 style folders holding packages), then the
  folders given explicitly (``package_path``), which win over both.
  ``file://`` URIs and relative paths are taken against the URDF's folder.
- :func:`resolve_collision_meshes` rewrites the collision mesh file names of
  a URDF to absolute paths, so that every later reader (yourdfpy, pinocchio)
  sees the same, already resolved files.
- :func:`find_srdf` finds the SRDF that belongs to a URDF file.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

from ..paths import share_dir

_DECL = re.compile(rb'^\s*<\?xml[^>]*?encoding\s*=\s*["\']([A-Za-z0-9._-]+)["\'][^>]*\?>')
_DECL_ANY = re.compile(r'^\s*<\?xml[^>]*\?>')


class DescriptionError(ValueError):
    """A description that cannot be read or resolved; one line naming it."""


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def decode_xml(data: bytes, source: str) -> str:
    """Bytes of an XML document -> text without its XML declaration.

    The declaration's encoding is used when there is one (else UTF-8, with
    a byte-order mark allowed); the declaration itself is dropped because
    ``ElementTree.fromstring`` and lxml refuse a ``str`` that still
    declares an encoding."""
    m = _DECL.match(data)
    enc = m.group(1).decode() if m else "utf-8-sig"
    try:
        text = data.decode(enc)
    except (LookupError, UnicodeDecodeError) as exc:
        raise DescriptionError(f"{source}: cannot decode as {enc}: {one_line(exc)}") from None
    return strip_declaration(text)


def strip_declaration(text: str) -> str:
    """Drop a leading ``<?xml ...?>`` (and a byte-order mark) from XML text."""
    return _DECL_ANY.sub("", text.lstrip("\ufeff"), count=1)


def read_xml(path: str | os.PathLike, what: str = "URDF") -> str:
    """Read an XML file (``what`` names it in errors) as text without its declaration."""
    p = Path(path)
    if not p.is_file():
        raise DescriptionError(f"{p}: {what} file not found")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise DescriptionError(f"{p}: cannot read {what}: {one_line(exc)}") from None
    return decode_xml(data, str(p))


def _split_env(value: str | None) -> list[str]:
    return [s for s in (value or "").split(os.pathsep) if s]


def pip_prefixes() -> list[str]:
    """Ament prefixes of a pip install, searched after ``AMENT_PREFIX_PATH``:
    ``sys.prefix`` (where the ros-jazzy-* wheels register their packages) and
    ``<site-packages>/cmeel.prefix`` (where cmeel wheels such as
    example-robot-data register theirs)."""
    import site
    import sys

    out = [sys.prefix]
    for sp in site.getsitepackages() + [site.getusersitepackages()]:
        cand = Path(sp) / "cmeel.prefix"
        if cand.is_dir():
            out.append(str(cand))
    return out


@dataclass
class PackageResolver:
    """Resolve ``package://`` URIs (see the module docstring for the order).

    ``package_dirs`` are folders that either *are* a package's folder (their
    name is the package name) or hold package folders; ``base_dir`` is where
    relative paths and ``file://`` URIs without a leading slash start."""

    package_dirs: Sequence[str] = ()
    base_dir: str | None = None
    env: Mapping[str, str] = field(default_factory=lambda: dict(os.environ))

    def package_root(self, pkg: str) -> Path | None:
        """The folder of package ``pkg``, or None."""
        for d in self.package_dirs:
            base = Path(d)
            if base.name == pkg and base.is_dir():
                return base
            if (base / pkg).is_dir():
                return base / pkg
        for prefix in _split_env(self.env.get("AMENT_PREFIX_PATH")) + pip_prefixes():
            marker = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / pkg
            if marker.is_file():
                return Path(prefix) / "share" / pkg
        for d in _split_env(self.env.get("ROS_PACKAGE_PATH")):
            base = Path(d)
            if base.name == pkg and base.is_dir():
                return base
            if (base / pkg).is_dir():
                return base / pkg
        if pkg == "cbf_filter":  # this package's own data, even from a source tree
            return share_dir()
        return None

    def resolve(self, uri: str) -> Path | None:
        """An existing file for ``uri``, or None."""
        if uri.startswith("package://"):
            pkg, _, rest = uri[len("package://"):].partition("/")
            root = self.package_root(pkg)
            cand = root / rest if root is not None else None
            if cand is None or not cand.is_file():
                # Some URDFs name a folder above the package (package://robots/x.stl
                # with package_dirs pointing at it): also try rest under each dir.
                for d in self.package_dirs:
                    c2 = Path(d) / rest
                    if c2.is_file():
                        return c2.resolve()
            return cand.resolve() if cand is not None and cand.is_file() else None
        path = uri[len("file://"):] if uri.startswith("file://") else uri
        p = Path(path)
        if not p.is_absolute() and self.base_dir:
            p = Path(self.base_dir) / p
        return p.resolve() if p.is_file() else None

    def where(self) -> str:
        """Where packages were looked for, for an error message."""
        parts = []
        if self.package_dirs:
            parts.append("package_path " + ":".join(self.package_dirs))
        unset = "" if self.env.get("AMENT_PREFIX_PATH") else ", unset"
        parts.append(f"the ament index (AMENT_PREFIX_PATH{unset}, and this Python's prefixes)")
        if self.env.get("ROS_PACKAGE_PATH"):
            parts.append("ROS_PACKAGE_PATH")
        return ", ".join(parts)


def locate(uri: str, what: str, package_dirs: Sequence[str] = (),
           base_dir: str | None = None) -> Path:
    """An existing file for a path, ``file://`` or ``package://`` URI
    (``what`` names it in the error)."""
    resolver = PackageResolver(list(package_dirs), base_dir)
    path = resolver.resolve(uri)
    if path is None:
        raise DescriptionError(f"{what} '{uri}' not found (looked in {resolver.where()})")
    return path


def resolve_uri(uri: str, package_dirs: Sequence[str] = (), what: str = "file") -> Path:
    """A robot file named by a path, a ``file://`` or a ``package://`` URI.

    Args:
        uri: the path or URI as the user gave it.
        package_dirs: folders searched first for ``package://`` packages.
        what: the file's kind, named in the error (``URDF``, ``SRDF``).

    Returns:
        The file (:func:`locate`) for a URI; a plain path as it is (its
        reader reports a missing file).
    """
    return locate(uri, what, package_dirs) if "://" in uri else Path(uri)


def resolve_collision_meshes(urdf_xml: str, resolver: PackageResolver, source: str) -> str:
    """The URDF with every ``<collision>`` mesh file name made an absolute path.

    Raises :class:`DescriptionError` naming the link and URI of the first
    mesh that cannot be found. Visual meshes are left alone (the filter never
    loads them)."""
    try:
        root = ET.fromstring(urdf_xml)
    except ET.ParseError as exc:
        raise DescriptionError(f"{source}: malformed URDF XML: {one_line(exc)}") from None
    changed = False
    for link in root.iter("link"):
        for coll in link.findall("collision"):
            for mesh in coll.iter("mesh"):
                uri = mesh.get("filename")
                if not uri:
                    raise DescriptionError(
                        f"{source}: link '{link.get('name')}': collision mesh without filename")
                path = resolver.resolve(uri)
                if path is None:
                    raise DescriptionError(
                        f"{source}: link '{link.get('name')}': collision mesh '{uri}' not found "
                        f"(looked in {resolver.where()})")
                if str(path) != uri:
                    mesh.set("filename", str(path))
                    changed = True
    return ET.tostring(root, encoding="unicode") if changed else urdf_xml


JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


def check_structure(urdf_xml: str, source: str) -> None:
    """The elements a URDF parser needs, each checked with a message naming
    it (a parser's own error seldom says which element it choked on): every
    link and joint named, joint types known, parent and child links that
    exist, numeric origins and limits. Raises :class:`DescriptionError`."""
    root = ET.fromstring(urdf_xml)
    links = set()
    # Top level only: <transmission> holds <joint> elements of another kind.
    for link in root.findall("link"):
        if not link.get("name"):
            raise DescriptionError(f"{source}: a <link> without a name")
        links.add(link.get("name"))
    for j in root.findall("joint"):
        name = j.get("name")
        if not name:
            raise DescriptionError(f"{source}: a <joint> without a name")
        where = f"{source}: joint '{name}'"
        if j.get("type") not in JOINT_TYPES:
            raise DescriptionError(f"{where}: type {j.get('type')!r} is not one of "
                                   f"{', '.join(JOINT_TYPES)}")
        for tag in ("parent", "child"):
            el = j.find(tag)
            if el is None or not el.get("link"):
                raise DescriptionError(f"{where}: no <{tag} link=...>")
            if el.get("link") not in links:
                raise DescriptionError(f"{where}: {tag} link '{el.get('link')}' is not a "
                                       "link of the URDF")
        for tag, attrs in (("origin", ("xyz", "rpy")), ("axis", ("xyz",)),
                           ("limit", ("lower", "upper", "velocity", "effort"))):
            el = j.find(tag)
            if el is None:
                continue
            for a in attrs:
                text = el.get(a)
                try:
                    if text is not None:
                        [float(v) for v in text.split()]
                except ValueError:
                    raise DescriptionError(f"{where}: <{tag} {a}={text!r}> is not "
                                           "numeric") from None


def robot_name(urdf_xml: str) -> str:
    """The ``<robot name=...>`` of a URDF or SRDF ('' when missing/unparsable)."""
    try:
        return ET.fromstring(urdf_xml).get("name") or ""
    except ET.ParseError:
        return ""


def find_srdf(urdf_path: str | os.PathLike, urdf_xml: str | None = None) -> Path | None:
    """The SRDF of a URDF file: ``<stem>.srdf`` beside it, then in ``../srdf/``,
    then ``<robot name>.srdf`` in the same two places (UR ships
    ``urdf/ur5_robot.urdf`` with ``srdf/ur5.srdf``). None if there is none."""
    p = Path(urdf_path)
    names = [p.stem]
    name = robot_name(urdf_xml) if urdf_xml else ""
    if name and name not in names:
        names.append(name)
    for stem in names:
        for folder in (p.parent, p.parent.parent / "srdf"):
            cand = folder / f"{stem}.srdf"
            if cand.is_file():
                return cand
    return None
