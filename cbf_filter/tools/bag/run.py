"""What ran: the run_info of a filter node, from the bag (cbf_filter/core/filter/runinfo.py),
and the robot and scene it names."""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Sequence

from .reader import Bag

@dataclass
class Run:
    """The run_infos of one filter node in a bag (by version) and their source."""

    infos: list[dict]
    source: str  # 'metadata' or 'topic <name>'

    @property
    def first(self) -> dict:
        return self.infos[0]

    def topic(self, role: str) -> str | None:
        return self.first["topics"].get(role)

    def configs(self) -> dict[int, dict]:
        return {i["version"]: i["filter_config"] for i in self.infos}


def load_run(bag: Bag, warnings: list[str] | None = None) -> Run | None:
    """The run_infos of the bag's filter node: from the MCAP metadata the
    recorder wrote, else from a recorded ``*/run_info`` topic (a bag of
    ``ros2 bag record``); None if there are none."""
    from cbf_filter.core.filter import runinfo
    infos: list[dict] = []
    md = [m for m in bag.metadata() if m.name == runinfo.METADATA_NAME]
    source = "metadata"
    if md:
        files = {a.name: a.data for a in bag.attachments()}
        infos = [runinfo.from_metadata(m.metadata, files) for m in md]
    else:
        for t, ti in sorted(bag.topics().items()):
            if t.endswith("/run_info") and ti.type == "std_msgs/msg/String" and ti.count:
                dec = bag.decoder(t)
                infos = [i for i in (runinfo.decode(dec(m.data).data)
                                     for m in bag.raw_messages([t])) if i is not None]
                source = f"topic {t}"
                if infos:
                    break
    if not infos:
        return None
    nodes = list(dict.fromkeys(i["node"] for i in infos))
    if len(nodes) > 1 and warnings is not None:
        warnings.append(f"run_info of {len(nodes)} nodes ({', '.join(nodes)}): using {nodes[0]}")
    by_version: dict[int, dict] = {}
    for i in infos:
        if i["node"] == nodes[0]:
            by_version.setdefault(i["version"], i)
    return Run([by_version[v] for v in sorted(by_version)], source)


def robot_from_run(info: dict, package_path: Sequence[str] = ()):
    """The robot the node loaded, from the URDF and SRDF texts in the bag
    (``package_path`` is searched first for its meshes)."""
    from cbf_filter.core.robot.model import Robot
    r = info["robot"]
    extra = {k: r[k] for k in ("base_dir", "collision_geometry") if r.get(k)}
    return Robot(r["urdf"], source=r.get("urdf_source") or "<robot_description>",
                 joints=r.get("joints") or None,
                 package_dirs=list(package_path) + list(r.get("package_dirs", [])),
                 srdf_xml=r.get("srdf") or None, srdf_source=r.get("srdf_source") or "<srdf>",
                 **extra)


def scene_from_run(info: dict):
    """The scene the node loaded (its file's text in the bag); empty if none."""
    import yaml

    from cbf_filter.core.obstacles.scene import Scene, scene_from_dict
    sc = info["scene"]
    if not sc.get("text"):
        return Scene()
    src = sc.get("file") or "<scene from the bag>"
    return scene_from_dict(yaml.safe_load(sc["text"]), source=src,
                           base_dir=os.path.dirname(os.path.abspath(src)))
