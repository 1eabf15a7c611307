"""MCAP bags: ``record``, ``replay``, ``refilter`` and ``bag-info``.

The files are ordinary ROS 2 bags (MCAP profile ``ros2``, schema encoding
``ros2msg``, message encoding ``cdr``), so ``ros2 bag info``/``play`` and
Foxglove open them. Message definitions are read from the installed interface
packages (``share/<pkg>/msg/*.msg``) and written in the concatenated form that
rosbag2 and mcap-ros2-support use (the type's text, then one
``MSG: pkg/Type`` section per nested type).

Values are exact: the recorder subscribes with ``raw=True`` and writes the
serialized CDR bytes it received; replay publishes those bytes unchanged.

* ``record`` writes 64 KiB zstd chunks and flushes at least once a second, so a
  recorder killed with SIGKILL leaves a file whose complete chunks are still
  readable (it then has no summary section: see below). SIGINT/SIGTERM stop it
  cleanly; the per-topic counts it prints are the counts in the file.
* ``record`` also turns a filter node's ``~/run_info`` (cbf_filter/core/filter/runinfo.py)
  into MCAP metadata and attachments (robot description, SRDF, scene file)
  and parameter changes on ``/parameter_events`` into metadata; ``bag-info``
  prints them.
* ``refilter`` runs :class:`~cbf_filter.core.filter.safety_filter.SafetyFilter` offline
  (no DDS) and compares with the recorded commands. With the node's tick
  records (``~/tick_input``) it re-runs every tick in order from what the
  node had (:func:`refilter_run`: configuration and obstacle-set versions,
  the previous command, the step's arguments): exact, with robot, scene,
  parameters and topics from the run_info. Without them (older bags) it runs
  once per recorded filtered command with the latest recorded joint state
  and nominal command (:func:`refilter`); with a recorded
  ``/filter_node/status`` (paired with the commands by order) it uses the
  node's own tick time, both as ``step``'s ``t`` and to pick the inputs, and
  reproduces the ticks the node held at zero for stale/invalid input; the
  inputs are then paired by log time and some ticks differ.
* A file without a summary section (a killed or still running recorder) is
  *truncated*: ``bag-info`` prints what its complete chunks hold and exits 2;
  ``replay``/``refilter`` refuse it (exit 2) unless ``--allow-truncated``.

Every user-facing problem is a :class:`BagError`: one line, exit status 2.
"""

from .cli import COMMANDS, main
from .common import (CHUNK_SIZE, DEFAULT_TOPICS, FLUSH_PERIOD, MCAP_MAGIC, PROGRESS_THRESHOLD,
                     QOS_DURABILITY_KEY, QOS_RELIABILITY_KEY, REFILTERED_TOPIC_SUFFIX, BagError)
from .info import info
from .reader import Bag, RawMessage, TopicInfo
from .recorder import Recorder, RecordOptions, record
from .refilter import RefilterResult, refilter
from .refilter_bag import TOPIC_ROLES, RefilterOptions, refilter_bag
from .refilter_run import refilter_run
from .plots import plot_report
from .replay import ReplayOptions, replay
from .run import Run, load_run, robot_from_run, scene_from_run
from .schema import has_header, header_stamp_ns, message_class, message_definition, split_type
from .writer import BagWriter

__all__ = [
    "BagError", "BagWriter", "Bag", "Recorder", "message_definition", "message_class",
    "DEFAULT_TOPICS", "main",
]

__all__ += [
    "CHUNK_SIZE", "FLUSH_PERIOD", "MCAP_MAGIC", "PROGRESS_THRESHOLD", "QOS_DURABILITY_KEY",
    "QOS_RELIABILITY_KEY", "REFILTERED_TOPIC_SUFFIX", "COMMANDS", "TOPIC_ROLES", "RawMessage",
    "TopicInfo", "RecordOptions", "record", "ReplayOptions", "replay", "RefilterOptions",
    "refilter_bag", "RefilterResult", "refilter", "refilter_run", "plot_report", "Run",
    "load_run", "robot_from_run", "scene_from_run", "has_header", "header_stamp_ns",
    "split_type", "info",
]
