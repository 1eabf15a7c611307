"""Message definitions and classes from the installed interface packages
(``share/<pkg>/msg/*.msg``), in the concatenated ``ros2msg`` form that rosbag2
and mcap-ros2-support write."""
from __future__ import annotations

import importlib
import os
import re
import struct
import sys
from pathlib import Path

from .common import BagError

_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
_SEPARATOR = "=" * 80
_CONSTANT = re.compile(r"^\S+\s+[A-Za-z_][A-Za-z0-9_]*\s*=")


def split_type(type_name: str) -> tuple[str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> ``(pkg, Type)``."""
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg" and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise BagError(f"'{type_name}' is not a message type name (pkg/msg/Type)")


def _share_dirs(pkg: str) -> list[Path]:
    """Candidate ``share`` folders for ``pkg``: the ament index, the folder
    above the Python package (a wheel or colcon install), ``sys.prefix``."""
    out: list[Path] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            out.append(Path(prefix) / "share")
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        out.extend(p / "share" for p in Path(spec.origin).resolve().parents)
    out.append(Path(sys.prefix) / "share")
    return out


def _msg_file(pkg: str, name: str) -> Path:
    for share in _share_dirs(pkg):
        f = share / pkg / "msg" / f"{name}.msg"
        if f.is_file():
            return f
    raise BagError(f"message type '{pkg}/msg/{name}' is not installed "
                   f"(no share/{pkg}/msg/{name}.msg found)")


def _field_types(pkg: str, text: str) -> list[tuple[str, str]]:
    """The (type, name) of every field of a .msg text (constants excluded);
    nested types as ``pkg/Type``."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2 or _CONSTANT.match(line):
            continue  # a constant ('int8 FOO=1') or junk
        t = re.sub(r"\[[^\]]*\]$", "", parts[0])
        t = re.sub(r"<=\d+$", "", t)
        if t in _PRIMITIVES:
            out.append((t, parts[1]))
            continue
        if "/" in t:
            tp, tn = split_type(t)
        elif t == "Header":
            tp, tn = "std_msgs", "Header"
        else:
            tp, tn = pkg, t
        out.append((f"{tp}/{tn}", parts[1]))
    return out


_DEFINITIONS: dict[str, str] = {}


def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` definition of ``type_name`` (with every nested type)."""
    pkg, name = split_type(type_name)
    key = f"{pkg}/{name}"
    if key in _DEFINITIONS:
        return _DEFINITIONS[key]
    main_text = _msg_file(pkg, name).read_text()
    sections: list[str] = [main_text.rstrip("\n")]
    seen = {key}
    stack = [t for t, _ in reversed(_field_types(pkg, main_text)) if "/" in t]
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        dpkg, dname = dep.split("/")
        text = _msg_file(dpkg, dname).read_text()
        sections.append(f"{_SEPARATOR}\nMSG: {dep}\n{text.rstrip(chr(10))}")
        stack.extend(t for t, _ in reversed(_field_types(dpkg, text)) if "/" in t)
    _DEFINITIONS[key] = "\n".join(sections) + "\n"
    return _DEFINITIONS[key]


def has_header(type_name: str) -> bool:
    """True if the type's first field is a ``std_msgs/Header`` (its stamp is
    the first 8 CDR bytes after the encapsulation)."""
    pkg, name = split_type(type_name)
    ft = _field_types(pkg, _msg_file(pkg, name).read_text())
    return bool(ft) and ft[0][0] == "std_msgs/Header"


def header_stamp_ns(data: bytes) -> int:
    """The header stamp (ns) of a CDR message whose first field is a Header; 0 if unreadable."""
    if len(data) < 12:
        return 0
    endian = "<" if data[1] & 1 else ">"
    sec, nsec = struct.unpack_from(endian + "iI", data, 4)
    return sec * 1_000_000_000 + nsec if sec >= 0 and nsec < 1_000_000_000 else 0


def message_class(type_name: str) -> type:
    """The installed Python class of ``pkg/msg/Type``."""
    pkg, name = split_type(type_name)
    try:
        cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError):
        raise BagError(f"message type '{pkg}/msg/{name}' is not installed "
                       f"(cannot import {pkg}.msg.{name})") from None
    return cls
