"""Where the package's data (config/, urdf/) lives: a colcon install
(ament index), a pip/venv install (<prefix>/share/cbf_filter) or the source tree."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Mapping


def share_dir() -> Path:
    """The folder holding package.xml, config/ and urdf/."""
    src = Path(__file__).resolve().parents[2]  # cbf_filter/core/paths.py -> the source tree
    if (src / "package.xml").is_file() and (src / "urdf").is_dir():
        return src
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("cbf_filter"))
    except Exception:  # not in a colcon workspace / no ament index
        pass
    cand = Path(sys.prefix) / "share" / "cbf_filter"
    if (cand / "package.xml").is_file():
        return cand
    return src


def default_urdf() -> Path:
    return share_dir() / "urdf" / "gen3.urdf"


def scene_path(name_or_file: str) -> Path:
    """A scene given by file path, or by name (``window`` → config/scenes/window.yaml)."""
    p = Path(name_or_file)
    if p.suffix in (".yaml", ".yml") or p.is_file():
        return p
    return share_dir() / "config" / "scenes" / f"{name_or_file}.yaml"


#: The variable Fast DDS 2.x (Jazzy's) reads its default XML profiles from, and 3.x's name.
FASTDDS_PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def local_discovery_profile(env: Mapping[str, str]) -> dict[str, str]:
    """What the demo and the test suite add to their processes' environment:
    ``config/fastdds_local.xml`` (a Fast DDS 2.x file) as the default profile
    (participant announcements every 0.25 s instead of 3 s; the file says why),
    unless ``env`` names a profile under either name (then nothing: the user's wins)."""
    if any(env.get(v) for v in FASTDDS_PROFILE_VARIABLES):
        return {}
    return {FASTDDS_PROFILE_VARIABLES[0]: str(share_dir() / "config" / "fastdds_local.xml")}
