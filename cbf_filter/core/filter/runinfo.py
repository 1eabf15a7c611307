"""What a filter run was, and what every tick decided on.

``filter_node`` publishes two things that make a recording explain itself
(README, "Bags"):

* ``~/run_info`` (``std_msgs/String``, transient local, reliable, depth 16):
  one JSON document (:data:`FORMAT`) at start-up and again whenever the
  filter's configuration changes, each with a ``version`` one higher. It
  holds what the node loaded and resolved, read from the node itself: every
  parameter, the full ``FilterConfig``, the robot description (URDF text) and
  SRDF text with their sources, the scene file and its text, and the topic
  of each role after remapping (:data:`ROLES`).
* ``~/tick_input`` (``std_msgs/Float64MultiArray``): one message per
  published command, fields :func:`tick_layout` (the layout dims carry the
  labels and sizes): everything ``SafetyFilter.step`` was given, the
  command the state prediction started from, the state after the
  prediction, the obstacle set and configuration versions, and the command
  published. With it a tick is re-run exactly, whenever the recorder
  received the inputs.

``cbf-filter record`` writes each run_info also as MCAP metadata
(:data:`METADATA_NAME`, :func:`to_metadata`) and the URDF, SRDF and scene
text as attachments (:func:`attachments`), which any MCAP tool lists;
:func:`from_metadata` rebuilds the run_info from them. No ROS import here.
"""
from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

FORMAT = "cbf_filter.run_info/1"
METADATA_NAME = "cbf_filter.run_info"
PARAMETER_CHANGE_METADATA = "cbf_filter.parameter_change"

#: Roles of the filter node's topics (run_info ``topics``), with a title.
ROLES: dict[str, str] = {
    "state": "joint state (input)",
    "nominal": "nominal command (input)",
    "obstacles": "obstacle markers (input)",
    "cloud": "point cloud (input; cloud_topic)",
    "filtered_command": "filtered command (output)",
    "status": "status",
    "tick_input": "tick records",
    "run_info": "run info",
    "diagnostics": "diagnostics",
    "markers": "RViz markers",
}
#: run_info fields stored as attachments: (section, key) -> (name, media type).
ATTACHMENTS: dict[tuple[str, str], tuple[str, str]] = {
    ("robot", "urdf"): ("robot_description.urdf", "application/xml"),
    ("robot", "srdf"): ("robot_description_semantic.srdf", "application/xml"),
    ("scene", "text"): ("scene.yaml", "application/yaml"),
}

#: ``~/tick_input`` scalar fields, then the per-joint vectors (n values each).
TICK_SCALARS: tuple[str, ...] = (
    "tick",            # index of the published command since the node started (0, 1, ...)
    "state",           # ~/status state code (states.STATE_CODES); HELD_STATES: zero sent, step not run
    "t",               # s: step's t (the tick time that keys the sampler and moving obstacles)
    "q_age",           # s: step's q_age (age of the joint state; nan when step did not run)
    "horizon",         # s: step's horizon (nan when step did not run)
    "scene_version",   # obstacle set version the filter used (+1 per applied MarkerArray)
    "config_version",  # run_info version in force (+1 per accepted configuration change)
)
TICK_VECTORS: tuple[str, ...] = (
    "q",               # joint state given to step (measured, in the node's joint order)
    "u_nom",           # nominal command given to step
    "u_prev",          # the command the state prediction started from (last one sent)
    "q_used",          # the state step filtered: q after the prediction (nan: step did not run)
    "u",               # the command published on ~/filtered_command this tick
)


#: The cloud a tick filtered with (all nan: none; docs/perception.md, "filter_node with a cloud"):
#: the snapshot's stamp as the monitor had it (s, the cloud header's clock),
#: the stamp given to ``set_cloud`` (s, the filter clock of ``t``), and the
#: joint state the cloud was self-filtered at. Optional in older bags.
TICK_CLOUD_SCALARS: tuple[str, ...] = ("cloud_stamp", "cloud_t")
TICK_CLOUD_VECTORS: tuple[str, ...] = ("cloud_q",)
#: The trajectory's first point (trajectory route: the command joins the
#: filter's plan, ``SafetyFilter.record_command``; nan: velocity route). Optional in older bags.
TICK_PLAN_VECTORS: tuple[str, ...] = ("q_cmd",)
#: The arm's measured velocity given to step as ``v_arm`` (nan: none, the last
#: command stands for it). Optional in older bags.
TICK_ARM_VECTORS: tuple[str, ...] = ("v_arm",)
#: The barrier a constructed tick kept (``reuse_barrier``: the previous one, as
#: offered, before its ``d`` was refitted; ``QuadraticBarrier.to_vector``'s
#: ``n² + 2n + 3`` values; nan: the tick kept none). A replay offers it to
#: that tick and no other, so it keeps where the node kept and builds where the
#: node built, in a bag that begins late too. Optional in older bags.
TICK_BARRIER_VECTORS: tuple[str, ...] = ("kept_from",)


def barrier_size(n: int) -> int:
    """``kept_from``'s size for ``n`` joints (``QuadraticBarrier.to_vector``)."""
    return n * n + 2 * n + 3


def tick_layout(n: int) -> list[tuple[str, int]]:
    """(label, size) of every ``~/tick_input`` field for ``n`` joints."""
    return ([(k, 1) for k in TICK_SCALARS] + [(k, n) for k in TICK_VECTORS]
            + [(k, 1) for k in TICK_CLOUD_SCALARS] + [(k, n) for k in TICK_CLOUD_VECTORS]
            + [(k, n) for k in TICK_PLAN_VECTORS] + [(k, n) for k in TICK_ARM_VECTORS]
            + [(k, barrier_size(n)) for k in TICK_BARRIER_VECTORS])


def decode_tick(layout: Sequence[tuple[str, int]], data: Sequence[float]) -> dict[str, Any]:
    """A tick record as a dict (scalars as floats, vectors as lists); the
    layout comes from the message's dims, so older or newer field sets read."""
    out: dict[str, Any] = {}
    i = 0
    for label, size in layout:
        vals = list(data[i: i + size])
        if len(vals) < size:  # a record shorter than its layout: the rest is missing
            break
        out[label] = (vals[0] if size == 1 and label in TICK_SCALARS + TICK_CLOUD_SCALARS
                      else vals)
        i += size
    return out


def robot_name(urdf: str) -> str:
    try:
        return ET.fromstring(urdf).get("name", "") or "?"
    except ET.ParseError:
        return "?"


def json_plain(v: Any) -> Any:
    """JSON-able: arrays and tuples to lists."""
    if isinstance(v, (list, tuple)) or type(v).__name__ == "array":
        return [json_plain(x) for x in v]
    return v


@dataclass(frozen=True)
class RunStamp:
    """Which run_info document this is: the node's fully qualified name, the
    configuration version (+1 per accepted change), the tick count at
    publication, and the node clock's time then."""

    node: str
    version: int
    tick: int
    stamp_ns: int


def make_run_info(stamp: RunStamp, parameters: Mapping[str, Any],
                  filter_config: Mapping[str, Any], robot, scene, scene_text: str | None,
                  topics: Mapping[str, str]) -> dict[str, Any]:
    """The run_info document of a node.

    Args:
        stamp: the document's node, version, tick and time.
        parameters: every parameter of the node by name.
        filter_config: the ``FilterConfig`` in force, as a dict.
        robot: the loaded Robot.
        scene: the loaded Scene (its ``source`` is the file recorded).
        scene_text: that file's text (None or '' when it could not be read).
        topics: the topic of each role (:data:`ROLES`) after remapping.

    Returns:
        The JSON-able document (:func:`encode`).
    """
    node, version, tick, stamp_ns = stamp.node, stamp.version, stamp.tick, stamp.stamp_ns
    scene_file = scene.source
    return {
        "format": FORMAT, "node": node, "version": int(version), "tick": int(tick),
        "stamp_ns": int(stamp_ns),
        "parameters": {k: json_plain(v) for k, v in sorted(parameters.items())},
        "filter_config": {k: json_plain(v) for k, v in filter_config.items()},
        "robot": {"name": robot_name(robot.urdf_xml), "joints": list(robot.joint_names),
                  "urdf_source": robot.source, "urdf": robot.urdf_xml,
                  "srdf_source": robot.srdf_source or "", "srdf": robot.srdf_xml or "",
                  "package_dirs": list(robot.package_dirs),
                  "base_dir": getattr(robot, "base_dir", None) or (
                      os.path.dirname(robot.source) if os.path.isfile(robot.source) else ""),
                  "collision_geometry": getattr(robot, "collision_geometry", "")},
        "scene": {"file": scene_file, "name": scene.name, "frame": scene.frame,
                  "obstacles": len(scene.obstacles), "text": scene_text or ""},
        "topics": dict(topics),
    }


def encode(info: Mapping[str, Any]) -> str:
    return json.dumps(info, sort_keys=True)


def decode(text: str) -> dict[str, Any] | None:
    """A run_info document, or None when ``text`` is not one."""
    try:
        info = json.loads(text)
    except (ValueError, TypeError):
        return None
    return info if isinstance(info, dict) and info.get("format") == FORMAT else None


def to_metadata(info: Mapping[str, Any]) -> dict[str, str]:
    """The MCAP metadata record of a run_info (a flat string map; values
    other than names and paths are JSON): everything except the texts,
    which go in :func:`attachments`."""
    md = {"format": FORMAT, "node": info["node"], "version": str(info["version"]),
          "tick": str(info["tick"]), "stamp_ns": str(info["stamp_ns"])}
    for section in ("robot", "scene"):
        for k, v in info[section].items():
            if (section, k) not in ATTACHMENTS:
                md[f"{section}.{k}"] = v if isinstance(v, str) else json.dumps(v)
    for role, topic in info["topics"].items():
        md[f"topic.{role}"] = topic
    for k, v in info["parameters"].items():
        md[f"param.{k}"] = json.dumps(v)
    for k, v in info["filter_config"].items():
        md[f"filter.{k}"] = json.dumps(v)
    return md


def attachments(info: Mapping[str, Any]) -> list[tuple[str, str, bytes]]:
    """(name, media type, data) of the non-empty texts of a run_info."""
    out = []
    for (section, key), (name, media) in ATTACHMENTS.items():
        text = info[section].get(key) or ""
        if text:
            out.append((name, media, text.encode()))
    return out


def from_metadata(md: Mapping[str, str], files: Mapping[str, bytes]) -> dict[str, Any]:
    """The run_info that :func:`to_metadata` and :func:`attachments` came from
    (``files``: attachment name -> data; the latest of each name)."""
    info: dict[str, Any] = {"format": FORMAT, "node": md.get("node", ""),
                            "version": int(md.get("version", 0)), "tick": int(md.get("tick", 0)),
                            "stamp_ns": int(md.get("stamp_ns", 0)), "robot": {}, "scene": {},
                            "topics": {}, "parameters": {}, "filter_config": {}}
    plain = {"robot.name", "robot.urdf_source", "robot.srdf_source", "robot.base_dir",
             "robot.collision_geometry", "scene.file", "scene.name", "scene.frame"}
    for k, v in md.items():
        head, _, rest = k.partition(".")
        if head in ("robot", "scene"):
            info[head][rest] = v if k in plain else json.loads(v)
        elif head == "topic":
            info["topics"][rest] = v
        elif head == "param":
            info["parameters"][rest] = json.loads(v)
        elif head == "filter":
            info["filter_config"][rest] = json.loads(v)
    for (section, key), (name, _) in ATTACHMENTS.items():
        info[section][key] = files[name].decode() if name in files else ""
    return info


def changes(old: Mapping[str, Any], new: Mapping[str, Any]) -> dict[str, tuple[Any, Any]]:
    """Parameters whose value differs between two run_infos: name -> (old, new)."""
    a, b = old.get("parameters", {}), new.get("parameters", {})
    out = {}
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        same = va == vb or (isinstance(va, float) and isinstance(vb, float)
                            and math.isnan(va) and math.isnan(vb))
        if not same:
            out[k] = (va, vb)
    return out
